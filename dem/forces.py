"""Gravity and contact forces at the current positions, summed in one fixed order.

One thread (:func:`dem.kernel._compute_forces`): gravity (:func:`_init_range`), then the pair
list in order, each pair adding its force to both particles (:func:`_pair_loop`), then each
particle's walls in wall order (:func:`_wall_range`).

Threads (:mod:`dem.parallel`) cut the particles into ranges and give the same bits. The pair
list is grouped by its first particle in increasing order, so for a particle p of a range
[p0, p1) the one-thread order is: its pairs with particles before p0, then its pairs with
earlier particles of its own range, then its own pairs (p, j). Hence

1. pairs reaching into a later range (j >= p1) are computed first, by the range of i, into
   the pair buffer (:func:`_pair_loop` with ``boundary``);
2. each range then starts its particles with gravity and their buffered pairs with earlier
   ranges (:func:`_init_range`; they come first in the list), runs its own part of the pair
   list in order - computing and scattering the pairs inside it, adding the buffered ones to
   i - and its walls.

The force *on* each wall is a sum over particles, in particle order (:func:`_wall_add`).
Finding a particle's pairs with earlier ranges uses the lists of crossing pairs built with the
pair list (:func:`_incidence`). With particles numbered in space (a packing built tile by tile, a
bed inserted layer by layer) few pairs cross a range, so threads add little work.

The contact law is :func:`dem.contact._contact_force` (scalars in and out: a call with many
array arguments costs reference counting per contact). Pairs run it a block of contacts at a
time, vectorised (:mod:`dem.contact_block`), walls one contact at a time (a block of wall
contacts gained nothing: 11-12 against 11 ns per sphere on the compressed bed). Pair buffer
(``pbuf``, (P, 7)): ``fn``, the unit normal e (towards i), the tangential force on i;
``proll`` (P, 3): the rolling torque on i (j gets minus it). ``pcode`` (P,): 0 apart,
1 touching, 2 overlapping siblings (no force).
"""

from __future__ import annotations

import numpy as np

from dem._jit import njit
from dem.contact import _contact_force, _rolling_torque
from dem.contact_block import (
    _BLOCK_U,
    _D0,
    _D1,
    _D2,
    _RSUM,
    BLOCK,
    N_BLOCK_ROWS,
    ROW,
    _block_contacts,
    _buffered_force,
    _gather,
    _scatter,
)
from dem.walls import _wall_gap

#: Unsigned offsets into flat views: an unsigned index needs no wraparound test in numba
#: (:func:`_pair_loop`).
U1, U2, U3 = (np.uint64(c) for c in range(1, 4))

#: Columns of the pair buffer (module docstring).
N_PAIR_BUFFER = 7


@njit
def _scratch(n, n_pair_capacity, n_walls, rolling, n_ranges):
    """Work arrays of one kernel call: (pcode, pbuf, proll, rev_start, rev_k, wbuf, wany,
    wall_n, wall_list, cross, blk_n, blk, bounds, claimed). The pair buffers are only
    needed by threads: (1, ...) for one; each of ``n_ranges`` ranges has its own contact block
    (blk_n, blk: (n_ranges, 2 BLOCK) int64 and (n_ranges, N_BLOCK_ROWS ROW),
    :func:`_pair_loop`). bounds (n_ranges + 1,): where the ranges start (:func:`_range_bounds`;
    here the even cuts n c // n_ranges); claimed (2 n_ranges + 1,): which ranges a thread has
    taken, which are done and whether a thread sums the walls (:mod:`dem.parallel`)."""
    nw = max(n_walls, 1)
    np_buf = n_pair_capacity if n_pair_capacity > 0 else 1
    bounds = np.empty(n_ranges + 1, dtype=np.int64)
    _even_cuts(n, bounds)
    return (np.zeros(np_buf, dtype=np.int8),
            np.empty((np_buf, N_PAIR_BUFFER)),
            np.empty((np_buf if rolling else 1, 3)),
            np.zeros(n + 1, dtype=np.int64),
            np.zeros(np_buf, dtype=np.int64),
            np.empty((n * nw, 3)),
            np.zeros(n, dtype=np.int64),
            np.zeros(n, dtype=np.int8),
            np.zeros((n, nw), dtype=np.int8),
            np.full(n, -1, dtype=np.int64),
            np.zeros((n_ranges, 2 * BLOCK), dtype=np.int64),
            np.zeros((n_ranges, N_BLOCK_ROWS * ROW)),
            bounds,
            np.zeros(2 * n_ranges + 1, dtype=np.int64))


@njit
def _flat_state(x, v, w, f, tq):
    """Flat views of the (n, 3) particle arrays x, v, w, f, tq (C-contiguous): index 3 i + a
    at an unsigned offset (:func:`_pair_loop`)."""
    return (x.reshape(x.size), v.reshape(v.size), w.reshape(w.size), f.reshape(f.size),
            tq.reshape(tq.size))


@njit
def _near_walls(n, x, radius, wall_kind, wall_geom, margin, wall_h, wall_n, wall_list):
    """The walls each particle may touch before the lists are built again: those closer than
    ``margin`` now (:func:`dem.kernel._advance` builds them with every pair list and when a
    wall has moved skin/2, with margin 1.5 skin: a particle moves at most a skin, a wall skin/2
    in between). In wall order, so skipping the others adds nothing and changes no bit. Their
    shear histories are zeroed here, as evaluating an open contact zeroes it (in a run they are
    zero already). wall_n (n,), wall_list (n, W); wall_h (W cap, 3), wall-major (row
    kw cap + p, :func:`_wall_range`)."""
    nw = wall_kind.shape[0]
    cap = wall_h.shape[0] // max(nw, 1)
    for p in range(n):
        reach = radius[p] + margin  # near: the sphere grown by the margin overlaps the wall
        c = 0
        for kw in range(nw):
            delta = _wall_gap(wall_kind[kw], wall_geom[kw, 0], wall_geom[kw, 1],
                              wall_geom[kw, 2], wall_geom[kw, 3], wall_geom[kw, 4],
                              wall_geom[kw, 5], wall_geom[kw, 6], x[p, 0], x[p, 1], x[p, 2],
                              reach)[0]
            if not delta <= 0.0:  # NaN positions keep every wall
                wall_list[p, c] = kw
                c += 1
            else:
                row = kw * cap + p
                wall_h[row, 0] = 0.0
                wall_h[row, 1] = 0.0
                wall_h[row, 2] = 0.0
        wall_n[p] = c


@njit
def _even_cuts(n, bounds):
    """bounds[c] = n c // C for the C = ``bounds.size - 1`` ranges of n particles."""
    n_ranges = bounds.shape[0] - 1
    for c in range(n_ranges + 1):
        bounds[c] = n * c // n_ranges


@njit
def _range_bounds(n, pair_j, pair_start, bounds, crossing):
    """Where the C = ``bounds.size - 1`` ranges of the threaded step start: bounds[0] = 0,
    bounds[C] = n, and each cut n c // C moved, by at most a quarter of a range, to the particle
    p where the fewest pairs cross it (i < p <= j; the nearest of those, the earlier on a tie).
    Where the numbering has gaps in space (tiles, separate heaps) the cuts find them, and the
    pairs buffered between ranges (:func:`_incidence`) are few. No bit of the step depends on
    the cuts. bounds (C + 1,) int64, out; crossing (n + 1,) int64, work space."""
    n_ranges = bounds.shape[0] - 1
    reach = n // (4 * n_ranges)
    _even_cuts(n, bounds)
    if reach == 0:
        return
    for p in range(n + 1):
        crossing[p] = 0
    for i in range(n):  # +1 where a pair starts to cross, -1 past its second particle
        crossing[i + 1] += pair_start[i + 1] - pair_start[i]
        for k in range(pair_start[i], pair_start[i + 1]):
            crossing[pair_j[k] + 1] -= 1
    for p in range(1, n + 1):
        crossing[p] += crossing[p - 1]
    for c in range(1, n_ranges):
        q = bounds[c]
        best = q
        for d in range(1, reach + 1):
            if crossing[q - d] < crossing[best]:
                best = q - d
            if crossing[q + d] < crossing[best]:
                best = q + d
        bounds[c] = best


@njit
def _incidence(n, bounds, pair_j, pair_start, rev_start, rev_k, cross):
    """The ranges' bounds (:func:`_range_bounds`; range c holds the particles
    bounds[c] <= p < bounds[c + 1], :mod:`dem.parallel`), then the pairs that cross from one
    range into a later one, by their second particle: ``rev_k[rev_start[p]:rev_start[p + 1]]``
    in increasing pair index (a stable counting sort over pair_j); and each range's particles
    with such a pair, in order, from ``cross[bounds[c]]`` on, ended by -1 if they do not fill
    the range. bounds (C + 1,), (n + 1,), (P,), (n,).

    Only crossing pairs are listed: with particles numbered in space there are few, and a
    range's start (:func:`_init_range`) and its boundary pass (:func:`_pair_loop`) visit only
    them (at 30 000 spheres in tiles, two ranges: none, where a test of every particle's
    pairs cost ~3.5 ns per sphere and step)."""
    _range_bounds(n, pair_j, pair_start, bounds, rev_start)
    n_ranges = bounds.shape[0] - 1
    for p in range(n + 1):
        rev_start[p] = 0
    for c in range(n_ranges):
        p0 = bounds[c]
        p1 = bounds[c + 1]
        m = p0
        for i in range(p0, p1):
            crosses = False
            for k in range(pair_start[i], pair_start[i + 1]):
                if pair_j[k] >= p1:
                    rev_start[pair_j[k] + 1] += 1
                    crosses = True
            if crosses:
                cross[m] = i
                m += 1
        if m < p1:
            cross[m] = -1
    for p in range(n):
        rev_start[p + 1] += rev_start[p]
    for c in range(n_ranges):  # in pair order, as the pair list is grouped by i
        p1 = bounds[c + 1]
        for k in range(pair_start[bounds[c]], pair_start[p1]):
            j = pair_j[k]
            if j >= p1:
                rev_k[rev_start[j]] = k
                rev_start[j] += 1
    for p in range(n, 0, -1):
        rev_start[p] = rev_start[p - 1]
    rev_start[0] = 0


@njit
def _init_range(p0, p1, f, tq, radius, mass, sib, max_fn, sum_fn, n_fn, want_mean, rev_start,
                rev_k, mu_roll, pcode, pbuf, proll, gx, gy, gz):
    """Gravity, zero torque and contact statistics of particles p0 <= p < p1, then (for
    p0 > 0) their buffered pairs with particles of earlier ranges (:func:`_incidence`),
    which come first in the pair list."""
    buffered = p0 > 0 and rev_start[p1] > rev_start[p0]  # any such pairs
    for p in range(p0, p1):
        m = mass[p]
        f[p, 0] = m * gx
        f[p, 1] = m * gy
        f[p, 2] = m * gz
        tq[p, 0] = 0.0
        tq[p, 1] = 0.0
        tq[p, 2] = 0.0
        max_fn[p] = 0.0
        sum_fn[p] = 0.0
        n_fn[p] = 0
        sib[p] = 0
        if not buffered:
            continue
        for q in range(rev_start[p], rev_start[p + 1]):  # pairs (i < p0, p), increasing i
            k = rev_k[q]
            code = pcode[k]
            if code == 0:
                continue
            if code == 2:
                sib[p] = 1
                continue
            fn = pbuf[k, 0]
            fx, fy, fz, c0, c1, c2 = _buffered_force(fn, pbuf[k, 1], pbuf[k, 2], pbuf[k, 3],
                                                     pbuf[k, 4], pbuf[k, 5], pbuf[k, 6], radius[p])
            f[p, 0] -= fx
            f[p, 1] -= fy
            f[p, 2] -= fz
            tq[p, 0] -= c0
            tq[p, 1] -= c1
            tq[p, 2] -= c2
            if mu_roll > 0.0:
                tq[p, 0] -= proll[k, 0]
                tq[p, 1] -= proll[k, 1]
                tq[p, 2] -= proll[k, 2]
            if fn > 0.0:
                max_fn[p] = max(max_fn[p], fn)
                if want_mean:
                    sum_fn[p] += fn
                    n_fn[p] += 1


@njit
def _pair_loop(p0, p1, n, boundary, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn,
               n_fn, want_mean, pair_j, pair_h, pair_start, use_family, pp_consts, dt,
               overlap_frac, hist_dt, pcode, pbuf, proll, cross, blk_n, blk):
    """The pairs (i, j) of particles p0 <= i < p1 (of n), in pair order; updates shear
    histories.

    ``boundary``: only the pairs with j >= p1 (j in a later range), their contacts written to
    the pair buffer; only the range's particles listed in ``cross`` (:func:`_incidence`) have
    such pairs (one thread never reads ``cross``). Otherwise the others, each adding its force,
    torques and statistics to both particles, and the buffered ones adding theirs to i (j's
    range adds them to j).

    This loop sorts the pairs: apart (history zeroed, without a branch), overlapping siblings
    (no force), touching or buffered. The touching and buffered ones go, in pair order, into
    a block (``blk_n`` (2 BLOCK,) int64, ``blk`` (N_BLOCK_ROWS ROW,)), which is computed
    in SIMD lanes and scattered in pair order when full (:mod:`dem.contact_block`).

    The pair's constants are computed from the particles, as the pair list has them
    (:func:`dem.contact._pair_constants`; ``pp_consts`` the particle-particle row of the
    kernel's constants, ``dt`` the time step, ``overlap_frac`` the overlap bound). Returns the
    last k with an overlap too large for a stable step (:func:`dem.contact._too_deep`), or -1.

    The (n, 3) particle arrays and the (P, 3) histories are read through flat views at
    unsigned offsets (3 i + a, 3 k + c): numba then emits no negative-index test and no
    row-stride multiply per access.
    """
    # n - n, not the literals 0 and -1: _flush(c, ..., last) would also compile for
    # Literal[int](0) and Literal[int](-1) (cold start)
    c = n - n
    last = c - 1
    xf, vf, wf, ff, tf = _flat_state(x, v, w, f, tq)
    hf = pair_h.reshape(pair_h.size)
    # pairs may reach past p1 (one thread never tests j, nor a range without such pairs)
    crossing = boundary or (p1 < n and cross[p0] >= 0)
    for q in range(p0, p1):  # the pair list is grouped by i: pairs of i are one slice
        i = q
        if boundary:
            i = cross[q]
            if i < 0:
                break
        bi = U3 * np.uint64(i)
        xi0 = xf[bi]
        xi1 = xf[bi + U1]
        xi2 = xf[bi + U2]
        ri = radius[i]
        fam_i = family[i]
        for k in range(pair_start[i], pair_start[i + 1]):
            j = pair_j[k]
            ju = np.uint64(j)
            outside = crossing and j >= p1
            if outside != boundary:
                if not outside:
                    continue
                code = pcode[k]  # a buffered pair: add it to i in its place
                if code == 2:
                    sib[i] = 1
                if code != 1:
                    continue
                blk_n[c] = -1 - k
                touch = True
            else:
                bj = U3 * ju
                d0 = xi0 - xf[bj]
                d1 = xi1 - xf[bj + U1]
                d2 = xi2 - xf[bj + U2]
                rsum = ri + radius[ju]
                touch = not d0 * d0 + d1 * d1 + d2 * d2 >= rsum * rsum  # NaN: touching
                cu = np.uint64(c)
                blk[_D0 + cu] = d0
                blk[_D1 + cu] = d1
                blk[_D2 + cu] = d2
                blk[_RSUM + cu] = rsum
                if use_family and touch and fam_i >= 0 and fam_i == family[ju]:
                    touch = False  # overlapping siblings: no force
                    if boundary:
                        pcode[k] = 2
                    else:
                        sib[i] = 1
                        sib[ju] = 1
                elif boundary and not touch:
                    pcode[k] = 0
                hk = U3 * np.uint64(k)
                hf[hk] = hf[hk] if touch else 0.0
                hf[hk + U1] = hf[hk + U1] if touch else 0.0
                hf[hk + U2] = hf[hk + U2] if touch else 0.0
                blk_n[c] = k
            blk_n[_BLOCK_U + np.uint64(c)] = i
            c += touch
            if c == BLOCK:
                last = _flush(c, blk_n, boundary, pair_j, xf, vf, wf, ff, tf, radius, mass,
                              max_fn, sum_fn, n_fn, want_mean, hf, hist_dt, pp_consts, dt,
                              overlap_frac, pcode, pbuf, proll, blk, last)
                c = n - n
    return _flush(c, blk_n, boundary, pair_j, xf, vf, wf, ff, tf, radius, mass, max_fn, sum_fn,
                  n_fn, want_mean, hf, hist_dt, pp_consts, dt, overlap_frac, pcode, pbuf,
                  proll, blk, last)


@njit
def _flush(c, blk_n, boundary, pair_j, xf, vf, wf, ff, tf, radius, mass, max_fn, sum_fn, n_fn,
           want_mean, hf, hist_dt, pp_consts, dt, overlap_frac, pcode, pbuf, proll, blk, last):
    """Compute and scatter the ``c`` contacts of a block (:mod:`dem.contact_block`)."""
    _gather(c, blk_n, pair_j, vf, wf, radius, mass, hf, blk)
    _block_contacts(c, blk, hist_dt, pp_consts, dt, overlap_frac)
    return _scatter(c, blk_n, boundary, pair_j, wf, ff, tf, radius, max_fn, sum_fn, n_fn,
                    want_mean, hf, pp_consts[5], pcode, pbuf, proll, blk, last)


@njit
def _wall_range(p0, p1, direct, x, v, w, f, tq, radius, family, sib, max_fn, sum_fn, n_fn,
                pw_c, wall_kind, wall_geom, wall_vel, wall_h, wall_force, mu_wall, mu_roll_wall,
                hist_dt, overlap_frac, use_family, wbuf, wany, wall_n, wall_list):
    """Wall contacts of particles p0 <= p < p1 with their near walls (:func:`_near_walls`),
    added to their forces, torques and statistics
    in wall order, and the sibling rule's family reset (after all pairs). With ``direct``
    (one thread, all particles in order) the force on each wall is summed here; without,
    the walls of each particle with a wall contact are listed in particle order from
    ``wany[p0]`` on (bit k: wall k), and each contact's force is kept in the next row of
    ``wbuf`` from row p0 W on, in that order, for :func:`_wall_add`. Rows p W + k, one per
    particle and wall, scattered the writes over n W rows (at 30 000 spheres the threaded
    forces took ~3 ns per sphere more than with ``direct``); a flag ``wany[p]`` for every
    particle, with a list of the touching ones, wrote 240 KB more per step (the threaded
    step took ~3.5 % longer, on one thread and on two: ABBA rounds in one process).

    The shear histories (``wall_h``, (W cap, 3), cap the particle capacity) are wall-major:
    row kw cap + p. The particles on one wall then read one stream of rows; with rows
    p W + kw (particle-major) each contact read a line of its own, and the one-thread step
    at 30 000 spheres on a floor took 4.6 % longer (ABBA rounds in one process, ratio
    0.954, IQR 0.925-0.977).

    Returns (first particle escaped through a wall or -1, last particle with a wall overlap
    above ``overlap_frac`` r or -1, number of particles still in a family, number listed in
    ``wany``).
    """
    nw = wall_kind.shape[0]
    cap = wall_h.shape[0] // max(nw, 1)
    escaped = -1
    wall_over = -1
    n_family = 0
    n_touch = 0
    row_out = p0 * nw
    if direct:
        _wall_zero(wall_force)
    for p in range(p0, p1):
        rp = radius[p]
        touching = 0
        for q in range(wall_n[p]):
            kw = wall_list[p, q]
            row = kw * cap + p
            delta, e0, e1, e2 = _wall_gap(wall_kind[kw], wall_geom[kw, 0], wall_geom[kw, 1],
                                          wall_geom[kw, 2], wall_geom[kw, 3], wall_geom[kw, 4],
                                          wall_geom[kw, 5], wall_geom[kw, 6], x[p, 0], x[p, 1],
                                          x[p, 2], rp)
            if delta <= 0.0:
                wall_h[row, 0] = 0.0
                wall_h[row, 1] = 0.0
                wall_h[row, 2] = 0.0
                continue
            if delta > rp:
                if escaped < 0:
                    escaped = p
                break
            if delta > overlap_frac * rp:
                wall_over = p
            fn, ft0, ft1, ft2, s0, s1, s2 = _contact_force(
                delta, e0, e1, e2, v[p, 0] - wall_vel[kw, 0], v[p, 1] - wall_vel[kw, 1],
                v[p, 2] - wall_vel[kw, 2], rp * w[p, 0], rp * w[p, 1], rp * w[p, 2],
                pw_c[p, 0], pw_c[p, 1], pw_c[p, 2], pw_c[p, 3], mu_wall, wall_h[row, 0],
                wall_h[row, 1], wall_h[row, 2], hist_dt)
            wall_h[row, 0] = s0
            wall_h[row, 1] = s1
            wall_h[row, 2] = s2
            fx = fn * e0 + ft0
            fy = fn * e1 + ft1
            fz = fn * e2 + ft2
            f[p, 0] += fx
            f[p, 1] += fy
            f[p, 2] += fz
            tq[p, 0] -= rp * (e1 * ft2 - e2 * ft1)
            tq[p, 1] -= rp * (e2 * ft0 - e0 * ft2)
            tq[p, 2] -= rp * (e0 * ft1 - e1 * ft0)
            if mu_roll_wall > 0.0:
                m0, m1, m2 = _rolling_torque(w[p, 0], w[p, 1], w[p, 2], fn, rp, mu_roll_wall)
                tq[p, 0] += m0
                tq[p, 1] += m1
                tq[p, 2] += m2
            if direct:
                wall_force[kw, 0] -= fx
                wall_force[kw, 1] -= fy
                wall_force[kw, 2] -= fz
            else:
                wbuf[row_out, 0] = fx
                wbuf[row_out, 1] = fy
                wbuf[row_out, 2] = fz
                row_out += 1
                touching |= 1 << kw
            if fn > 0.0:
                max_fn[p] = max(max_fn[p], fn)
                sum_fn[p] += fn
                n_fn[p] += 1
        if not direct:
            wany[p0 + n_touch] = touching  # kept only if touching: the next one overwrites
            n_touch += touching != 0
        if use_family and family[p] >= 0:
            if sib[p] == 0:
                family[p] = -1
            else:
                n_family += 1
    return escaped, wall_over, n_family, n_touch


@njit
def _wall_zero(wall_force):
    """wall_force (W, 3) set to zero: the start of the walls' sums (:func:`_wall_range`
    with ``direct``, :func:`_wall_add`)."""
    for kw in range(wall_force.shape[0]):
        wall_force[kw, 0] = 0.0
        wall_force[kw, 1] = 0.0
        wall_force[kw, 2] = 0.0


@njit
def _wall_add(wall_force, wbuf, wany, p0, n_touch):
    """The force on each wall from the kept wall contacts of one range (:func:`_wall_range`
    without ``direct``, the range from p0 on, ``n_touch`` particles listed in ``wany``),
    added in particle order as one thread adds it: ranges added in order from
    :func:`_wall_zero` on give one thread's sums. (A list in place of a test of every
    particle: 10 in place of 28 us for 3000 of 30 000 spheres on five walls.)"""
    nw = wall_force.shape[0]
    row = p0 * nw
    for q in range(p0, p0 + n_touch):
        touching = wany[q]
        for kw in range(nw):
            if (touching >> kw) & 1:
                wall_force[kw, 0] -= wbuf[row, 0]
                wall_force[kw, 1] -= wbuf[row, 1]
                wall_force[kw, 2] -= wbuf[row, 2]
                row += 1


@njit
def _force_status(pair_i, last_pair_over, escaped, wall_over, err):
    """Status of a force evaluation: 3 (escaped, err[0] the first such particle), 4 (overlap:
    err[0] the last particle with a wall overlap, else the first particle of the last such
    pair) or 0 - what one thread finds in its order."""
    if escaped >= 0:
        err[0] = escaped
        return 3
    if wall_over >= 0:
        err[0] = wall_over
        return 4
    if last_pair_over >= 0:
        err[0] = pair_i[last_pair_over]
        return 4
    return 0
