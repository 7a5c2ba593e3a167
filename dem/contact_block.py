"""Pair contacts a block at a time: gathered into columns, computed in SIMD lanes, scattered
in pair order.

:func:`dem.forces._pair_loop` selects the touching pairs of a range in pair order and hands
them over :data:`BLOCK` at a time. A block then takes three loops:

1. :func:`_gather` copies each contact's inputs - the relative velocity, r_i w_i + r_j w_j,
   both radii and masses and the shear history - into rows of one flat buffer (row ``r`` holds
   contact ``a`` at ``r * ROW + a``), beside the centre distance vector and r_i + r_j that
   the selection wrote;
2. :func:`_block_contacts` computes the pair constants from the two spheres' radii and
   masses and runs the contact law (:func:`dem.contact._contact_force`) down the columns.
   It reads and writes only that buffer at constant row offsets, so LLVM vectorises it
   (8 contacts per instruction with AVX-512, 4 with AVX2) with no run-time alias checks;
3. :func:`_scatter` adds each contact's force and torques to its two particles, in pair
   order, and writes the new shear history.

Each lane does the scalar law's IEEE operations, and every sum is still taken in pair order,
so the bits are those of one contact at a time (``tests/test_dem_kernel.py``,
``tests/test_dem_threads.py``). Evaluated one pair at a time, the law is a chain of three
square roots and a division some 100 cycles long, which the processor barely overlapped
with the next pair's: on the compressed 300-sphere bed (2.4 touching pairs per sphere) the
pair loop took 61-63 ns per sphere that way and 46-47 ns in blocks, of which the law itself
is ~6 ns (2.7 ns per contact); the rest is sorting, gathering and scattering.

Entries of the block's index rows (``blk_n``, (2 * BLOCK,) int64): ``blk_n[a]`` the pair k,
or ``-1 - k`` for a pair computed by an earlier boundary pass whose force on i is read back
from the pair buffer (:mod:`dem.forces`); ``blk_n[BLOCK + a]`` its first particle i.
"""

from __future__ import annotations

import math

import numpy as np

from dem._jit import njit
from dem.contact import _contact_force, _pair_constants, _rolling_torque, _too_deep

#: Contacts per block: the float buffer (:data:`N_BLOCK_ROWS` rows of :data:`ROW`) is 32 KB at
#: 128.
BLOCK = 128

#: Rows of the block buffer: inputs of the contact law, then its outputs. A row is
#: :data:`ROW` values long, a cache line more than a block: rows 4 KB apart would all fall
#: into the same cache sets (at BLOCK = 512 the pair loop ran 3x slower).
N_BLOCK_ROWS = 29
ROW = BLOCK + 8
(_D0, _D1, _D2, _RSUM, _V0, _V1, _V2, _W0, _W1, _W2, _RI, _RJ, _MI, _MJ, _H0, _H1, _H2,
 _FN, _E0, _E1, _E2, _F0, _F1, _F2, _S0, _S1, _S2, _DEEP, _RSTAR) = (
    np.uint64(r * ROW) for r in range(N_BLOCK_ROWS))
_U1, _U2, _U3 = (np.uint64(c) for c in range(1, 4))
_BLOCK_U = np.uint64(BLOCK)


@njit
def _buffered_force(fn, e0, e1, e2, ft0, ft1, ft2, rp):
    """Force on i and tangential torque basis ``r_p (e x F_t)`` (subtracted from p's torque)
    of a buffered contact, as the one-thread scatter forms them. Scalars only: a helper with
    array arguments called per pair costs reference counting."""
    return (fn * e0 + ft0, fn * e1 + ft1, fn * e2 + ft2, rp * (e1 * ft2 - e2 * ft1),
            rp * (e2 * ft0 - e0 * ft2), rp * (e0 * ft1 - e1 * ft0))


@njit
def _gather(c, blk_n, pair_j, vf, wf, radius, mass, hf, blk):
    """Inputs of the block's ``c`` contacts into the rows of ``blk`` (module docstring), but
    the centre distance vector and r_i + r_j, which the selection wrote. vf, wf: flat (3 n,)
    particle arrays; hf (3 P,) flat shear histories."""
    for a in range(c):
        au = np.uint64(a)
        k = blk_n[a]
        k = k if k >= 0 else -1 - k  # a buffered pair: its inputs are unused
        iu = np.uint64(blk_n[_BLOCK_U + au])
        ju = np.uint64(pair_j[k])
        bi = _U3 * iu
        bj = _U3 * ju
        hk = _U3 * np.uint64(k)
        ri = radius[iu]
        rj = radius[ju]
        blk[_RI + au] = ri
        blk[_RJ + au] = rj
        blk[_MI + au] = mass[iu]
        blk[_MJ + au] = mass[ju]
        blk[_V0 + au] = vf[bi] - vf[bj]
        blk[_V1 + au] = vf[bi + _U1] - vf[bj + _U1]
        blk[_V2 + au] = vf[bi + _U2] - vf[bj + _U2]
        blk[_W0 + au] = ri * wf[bi] + rj * wf[bj]
        blk[_W1 + au] = ri * wf[bi + _U1] + rj * wf[bj + _U1]
        blk[_W2 + au] = ri * wf[bi + _U2] + rj * wf[bj + _U2]
        blk[_H0 + au] = hf[hk]
        blk[_H1 + au] = hf[hk + _U1]
        blk[_H2 + au] = hf[hk + _U2]


@njit
def _block_contacts(c, blk, hist_dt, pp_consts, dt, overlap_frac):
    """The contact law for the block's ``c`` contacts, column by column (vectorised):
    overlap, unit normal, the pair's constants (:func:`dem.contact._pair_constants`, from
    the particle-particle row ``pp_consts`` of the kernel's constants), normal and tangential
    force, new shear history and whether the overlap is too large (:func:`dem.contact._too_deep`
    with the time step ``dt`` and ``overlap_frac``), as they were evaluated one pair at a
    time. Computing the constants costs less than reading them from
    the pair list, which 30 000 spheres do not keep in cache."""
    e_star = pp_consts[0]
    g_star = pp_consts[1]
    alpha_n = pp_consts[2]
    alpha_t = pp_consts[3]
    mu = pp_consts[4]
    for a in range(c):
        au = np.uint64(a)
        d0 = blk[_D0 + au]
        d1 = blk[_D1 + au]
        d2 = blk[_D2 + au]
        d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        delta = blk[_RSUM + au] - d
        inv = 1.0 / d
        e0 = d0 * inv
        e1 = d1 * inv
        e2 = d2 * inv
        ri = blk[_RI + au]
        rj = blk[_RJ + au]
        kn_c, cn_c, kt_c, ct_c, r_star, m_star = _pair_constants(
            ri, rj, blk[_MI + au], blk[_MJ + au], e_star, g_star, alpha_n, alpha_t)
        fn, ft0, ft1, ft2, s0, s1, s2 = _contact_force(
            delta, e0, e1, e2, blk[_V0 + au], blk[_V1 + au], blk[_V2 + au], blk[_W0 + au],
            blk[_W1 + au], blk[_W2 + au], kn_c, cn_c, kt_c, ct_c, mu, blk[_H0 + au],
            blk[_H1 + au], blk[_H2 + au], hist_dt)
        blk[_FN + au] = fn
        blk[_E0 + au] = e0
        blk[_E1 + au] = e1
        blk[_E2 + au] = e2
        blk[_F0 + au] = ft0
        blk[_F1 + au] = ft1
        blk[_F2 + au] = ft2
        blk[_S0 + au] = s0
        blk[_S1 + au] = s1
        blk[_S2 + au] = s2
        blk[_DEEP + au] = np.float64(_too_deep(delta, ri, rj, kn_c, m_star, dt, overlap_frac))
        blk[_RSTAR + au] = r_star


@njit
def _scatter(c, blk_n, boundary, pair_j, wf, ff, tf, radius, max_fn, sum_fn, n_fn, want_mean,
             hf, mu_roll, pcode, pbuf, proll, blk, last):
    """The block's contacts in pair order: new shear history, overlap check, and either their
    forces, torques and statistics added to both particles or (``boundary``) written to the
    pair buffer; a buffered pair (``blk_n[a] < 0``) adds its force to i only. Returns the last
    pair k with an overlap too large for a stable step (:func:`dem.contact._too_deep`;
    ``last`` if none)."""
    for a in range(c):
        au = np.uint64(a)
        k = blk_n[a]
        i = blk_n[_BLOCK_U + au]
        iu = np.uint64(i)
        bi = _U3 * iu
        if k < 0:
            k = -1 - k
            fn = pbuf[k, 0]
            fx, fy, fz, c0, c1, c2 = _buffered_force(fn, pbuf[k, 1], pbuf[k, 2], pbuf[k, 3],
                                                     pbuf[k, 4], pbuf[k, 5], pbuf[k, 6],
                                                     radius[iu])
            ff[bi] += fx
            ff[bi + _U1] += fy
            ff[bi + _U2] += fz
            tf[bi] -= c0
            tf[bi + _U1] -= c1
            tf[bi + _U2] -= c2
            if mu_roll > 0.0:
                tf[bi] += proll[k, 0]
                tf[bi + _U1] += proll[k, 1]
                tf[bi + _U2] += proll[k, 2]
            if fn > 0.0:
                max_fn[iu] = max(max_fn[iu], fn)
                if want_mean:
                    sum_fn[iu] += fn
                    n_fn[iu] += 1
            continue
        ku = np.uint64(k)
        ju = np.uint64(pair_j[k])
        bj = _U3 * ju
        hk = _U3 * ku
        hf[hk] = blk[_S0 + au]
        hf[hk + _U1] = blk[_S1 + au]
        hf[hk + _U2] = blk[_S2 + au]
        if blk[_DEEP + au] != 0.0:
            last = k
        fn = blk[_FN + au]
        e0 = blk[_E0 + au]
        e1 = blk[_E1 + au]
        e2 = blk[_E2 + au]
        ft0 = blk[_F0 + au]
        ft1 = blk[_F1 + au]
        ft2 = blk[_F2 + au]
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        if mu_roll > 0.0:
            m0, m1, m2 = _rolling_torque(wf[bi] - wf[bj], wf[bi + _U1] - wf[bj + _U1],
                                         wf[bi + _U2] - wf[bj + _U2], fn, blk[_RSTAR + au],
                                         mu_roll)
        if boundary:
            pcode[k] = 1
            pbuf[k, 0] = fn
            pbuf[k, 1] = e0
            pbuf[k, 2] = e1
            pbuf[k, 3] = e2
            pbuf[k, 4] = ft0
            pbuf[k, 5] = ft1
            pbuf[k, 6] = ft2
            if mu_roll > 0.0:
                proll[k, 0] = m0
                proll[k, 1] = m1
                proll[k, 2] = m2
            continue
        ri = radius[iu]
        rj = radius[ju]
        fx = fn * e0 + ft0
        fy = fn * e1 + ft1
        fz = fn * e2 + ft2
        ff[bi] += fx
        ff[bi + _U1] += fy
        ff[bi + _U2] += fz
        ff[bj] -= fx
        ff[bj + _U1] -= fy
        ff[bj + _U2] -= fz
        t0 = e1 * ft2 - e2 * ft1
        t1 = e2 * ft0 - e0 * ft2
        t2 = e0 * ft1 - e1 * ft0
        tf[bi] -= ri * t0
        tf[bi + _U1] -= ri * t1
        tf[bi + _U2] -= ri * t2
        tf[bj] -= rj * t0
        tf[bj + _U1] -= rj * t1
        tf[bj + _U2] -= rj * t2
        if mu_roll > 0.0:
            tf[bi] += m0
            tf[bi + _U1] += m1
            tf[bi + _U2] += m2
            tf[bj] -= m0
            tf[bj + _U1] -= m1
            tf[bj + _U2] -= m2
        if fn > 0.0:
            max_fn[iu] = max(max_fn[iu], fn)
            max_fn[ju] = max(max_fn[ju], fn)
            if want_mean:
                sum_fn[iu] += fn
                sum_fn[ju] += fn
                n_fn[iu] += 1
                n_fn[ju] += 1
    return last
