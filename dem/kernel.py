"""The time-stepping kernel: many velocity-Verlet steps per call, returning a status code.

Order of operations in one step (the only order; HOOMD-style pseudocode)::

    v += dt/2 F/m ;  w += dt/2 T/I                 # first half kick (F, T of previous step)
    x += dt v                                       # drift; track max |x - x_ref|
    p_wall += dt v_wall                             # walls move (platen)
    if max |x - x_ref| > skin/2: rebuild pairs      # cell list, histories carried over
    F = m g ; T = 0 ; pair contacts ; wall contacts # forces at new x, half-step velocities
    v += dt/2 F/m ;  w += dt/2 T/I                 # second half kick
    step += 1 ; wall-force sums ; family reset      # bookkeeping
    checks: non-finite velocity (6), speed limit (2), break criterion (1)

Status codes returned by :func:`_advance` (see :data:`STATUS_NAMES`):
0 reached the requested number of steps, 1 BREAK (indices in ``break_idx[:iparams[N_BREAK]]``),
2 energy blow-up (a particle exceeded the speed limit; index in ``err[0]``), 3 particle
escaped the container / search box (``err[0]``), 4 overlap too large for a stable step
(``err[0]``), 5 pair arrays too small (``err[1]`` pairs needed; Python grows them and calls
again - nothing was advanced in that step), 6 a non-finite velocity (NaN/Inf from a NaN
position, force or mass; ``err[0]``).

Break criterion (per particle, after each step): ``criterion >= strength * (1 - damage)`` with
criterion = the largest compressive normal contact force on the particle in that step
(``break_mode`` 1, the paper's) or the mean of its compressive normal contact forces
(``break_mode`` 2); 0 disables the test. Wall contacts count as contacts.

Sibling rule: a pair of overlapping particles with the same ``family >= 0`` exerts no force;
after every step a particle with family >= 0 that overlaps none of its siblings gets family -1.
"""

from __future__ import annotations

import math

import numpy as np

from dem._jit import njit
from dem.contact import _normal_force, _rolling_torque, _tangential_force
from dem.grid import _build_pairs, _wall_constants
from dem.walls import _wall_forces

OK, BREAK, BLOWUP, ESCAPED, UNSTABLE, PAIR_OVERFLOW, NONFINITE = 0, 1, 2, 3, 4, 5, 6
STATUS_NAMES = {0: "ok", 1: "break", 2: "energy blow-up", 3: "particle escaped",
                4: "overlap too large", 5: "pair overflow", 6: "non-finite state"}

# indices into fparams (float64) and iparams (int64)
F_DT, F_GX, F_GY, F_GZ, F_SKIN, F_CELL, F_VLIM, F_OVERLAP = range(8)
N_FPARAMS = 8
(I_N, I_NPAIRS, I_REBUILD, I_BREAK_MODE, I_STEP, I_NREBUILD, I_NBREAK, I_NAVG, I_NFAMILY,
 I_FORCES_VALID, I_NBUILT) = range(11)
N_IPARAMS = 11


@njit
def _pair_forces(n, x, v, w, f, tq, radius, family, sib, max_fn, sum_fn, n_fn, want_mean,
                 pair_i, pair_j, pair_c, pair_h, n_pairs, mu_roll, use_family, hist_dt, err):
    """Particle-particle contact forces over the flat pair list. Returns 0 or 4 (overlap).

    Per particle: max_fn = largest compressive normal force; if ``want_mean`` also the sum
    and count of compressive normal forces (for the mean-force break criterion).
    """
    status = 0
    for k in range(n_pairs):
        i = pair_i[k]
        j = pair_j[k]
        d0 = x[i, 0] - x[j, 0]
        d1 = x[i, 1] - x[j, 1]
        d2 = x[i, 2] - x[j, 2]
        rsum = pair_c[k, 0]
        dd = d0 * d0 + d1 * d1 + d2 * d2
        if dd >= rsum * rsum:
            pair_h[k, 0] = 0.0
            pair_h[k, 1] = 0.0
            pair_h[k, 2] = 0.0
            continue
        if use_family:
            fi = family[i]
            if fi >= 0 and fi == family[j]:
                sib[i] = 1
                sib[j] = 1
                pair_h[k, 0] = 0.0
                pair_h[k, 1] = 0.0
                pair_h[k, 2] = 0.0
                continue
        d = math.sqrt(dd)
        delta = rsum - d
        if delta > pair_c[k, 6]:
            err[0] = i
            status = 4
        inv = 1.0 / d
        e0 = d0 * inv
        e1 = d1 * inv
        e2 = d2 * inv
        vr0 = v[i, 0] - v[j, 0]
        vr1 = v[i, 1] - v[j, 1]
        vr2 = v[i, 2] - v[j, 2]
        vn = vr0 * e0 + vr1 * e1 + vr2 * e2
        fn, sd, q = _normal_force(delta, vn, pair_c[k, 1], pair_c[k, 2])
        ri = radius[i]
        rj = radius[j]
        wx = ri * w[i, 0] + rj * w[j, 0]
        wy = ri * w[i, 1] + rj * w[j, 1]
        wz = ri * w[i, 2] + rj * w[j, 2]
        vt0 = vr0 - vn * e0 - (wy * e2 - wz * e1)
        vt1 = vr1 - vn * e1 - (wz * e0 - wx * e2)
        vt2 = vr2 - vn * e2 - (wx * e1 - wy * e0)
        ft0, ft1, ft2 = _tangential_force(pair_h, k, vt0, vt1, vt2, e0, e1, e2, sd, q,
                                          pair_c[k, 3], pair_c[k, 4], pair_c[k, 5] * abs(fn),
                                          hist_dt)
        fx = fn * e0 + ft0
        fy = fn * e1 + ft1
        fz = fn * e2 + ft2
        f[i, 0] += fx
        f[i, 1] += fy
        f[i, 2] += fz
        f[j, 0] -= fx
        f[j, 1] -= fy
        f[j, 2] -= fz
        t0 = e1 * ft2 - e2 * ft1
        t1 = e2 * ft0 - e0 * ft2
        t2 = e0 * ft1 - e1 * ft0
        tq[i, 0] -= ri * t0
        tq[i, 1] -= ri * t1
        tq[i, 2] -= ri * t2
        tq[j, 0] -= rj * t0
        tq[j, 1] -= rj * t1
        tq[j, 2] -= rj * t2
        if mu_roll > 0.0:
            m0, m1, m2 = _rolling_torque(w[i, 0] - w[j, 0], w[i, 1] - w[j, 1],
                                         w[i, 2] - w[j, 2], fn, pair_c[k, 7], mu_roll)
            tq[i, 0] += m0
            tq[i, 1] += m1
            tq[i, 2] += m2
            tq[j, 0] -= m0
            tq[j, 1] -= m1
            tq[j, 2] -= m2
        if fn > 0.0:
            if fn > max_fn[i]:
                max_fn[i] = fn
            if fn > max_fn[j]:
                max_fn[j] = fn
            if want_mean:
                sum_fn[i] += fn
                sum_fn[j] += fn
                n_fn[i] += 1
                n_fn[j] += 1
    return status


@njit
def _coordination(n, x, pair_i, pair_j, pair_c, n_pairs, family, coord):
    """Number of touching non-sibling neighbours of each particle (walls excluded)."""
    for i in range(n):
        coord[i] = 0
    for k in range(n_pairs):
        i = pair_i[k]
        j = pair_j[k]
        d0 = x[i, 0] - x[j, 0]
        d1 = x[i, 1] - x[j, 1]
        d2 = x[i, 2] - x[j, 2]
        if d0 * d0 + d1 * d1 + d2 * d2 < pair_c[k, 0] * pair_c[k, 0]:
            if family[i] < 0 or family[i] != family[j]:
                coord[i] += 1
                coord[j] += 1


@njit
def _compute_forces(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn, n_fn,
                    pw_c, pair_i, pair_j, pair_c, pair_h, n_pairs, wall_kind, wall_geom,
                    wall_vel, wall_h, wall_force, consts, fparams, iparams, hist_dt, err):
    """Gravity + all contact forces and torques at the current positions. Returns a status."""
    gx = fparams[F_GX]
    gy = fparams[F_GY]
    gz = fparams[F_GZ]
    for i in range(n):
        m = mass[i]
        f[i, 0] = m * gx
        f[i, 1] = m * gy
        f[i, 2] = m * gz
        tq[i, 0] = 0.0
        tq[i, 1] = 0.0
        tq[i, 2] = 0.0
        max_fn[i] = 0.0
        sum_fn[i] = 0.0
        n_fn[i] = 0
    use_family = iparams[I_NFAMILY] > 0
    if use_family:
        for i in range(n):
            sib[i] = 0
    s1 = _pair_forces(n, x, v, w, f, tq, radius, family, sib, max_fn, sum_fn, n_fn,
                      iparams[I_BREAK_MODE] == 2,
                      pair_i, pair_j, pair_c, pair_h, n_pairs, consts[0, 5], use_family,
                      hist_dt, err)
    s2 = _wall_forces(n, x, v, w, f, tq, radius, pw_c, max_fn, sum_fn, n_fn, wall_kind,
                      wall_geom, wall_vel, wall_h, wall_force, consts, hist_dt,
                      fparams[F_OVERLAP], err)
    if use_family:
        nf = 0
        for i in range(n):
            if family[i] >= 0:
                if sib[i] == 0:
                    family[i] = -1
                else:
                    nf += 1
        iparams[I_NFAMILY] = nf
    if s2 != 0:
        return s2
    return s1


@njit
def _rebuild(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_c, pair_h, pair_start,
             box, consts, fparams, iparams, err):
    """Rebuild the pair list and per-particle wall constants. Returns 0, 3 or 5."""
    np_new = _build_pairs(n, x, radius, mass, x_ref, box, fparams[F_CELL], fparams[F_SKIN],
                          consts, fparams[F_DT], fparams[F_OVERLAP], pair_i, pair_j, pair_c,
                          pair_h, pair_start, iparams[I_NPAIRS], iparams[I_NBUILT], err)
    if np_new == -1:
        return 5
    if np_new == -3:
        return 3
    _wall_constants(n, radius, mass, consts, pw_c)
    iparams[I_NPAIRS] = np_new
    iparams[I_NBUILT] = n
    iparams[I_NREBUILD] += 1
    iparams[I_REBUILD] = 0
    return 0


@njit
def _advance(n_steps, x, v, w, f, tq, radius, mass, inv_mass, inv_inertia, strength, damage,
             family, sib, max_fn, sum_fn, n_fn, x_ref, pw_c, pair_i, pair_j, pair_c,
             pair_h, pair_start, wall_kind, wall_geom, wall_vel, wall_h, wall_force,
             wall_force_sum, box, consts, fparams, iparams, break_idx, err):
    """Advance up to ``n_steps`` velocity-Verlet steps; return a status code (module doc).

    Shapes (cap = particle capacity, n = iparams[I_N] active, P pair capacity, W walls):
    x, v, w, f, tq, x_ref (cap, 3); radius, mass, inv_mass, inv_inertia, strength, damage,
    max_fn, sum_fn (cap,); family, sib, n_fn, break_idx (cap,) int64; pw_c (cap, 4);
    pair_i, pair_j (P,) int64; pair_c (P, 8); pair_h (P, 3); pair_start (cap + 1,) int64;
    wall_kind (W,); wall_geom (W, 8); wall_vel, wall_force, wall_force_sum (W, 3);
    wall_h (cap * W, 3); box (2, 3); consts (2, 8); fparams (8,); iparams (11,); err (2,).
    """
    n = iparams[I_N]
    nw = wall_kind.shape[0]
    dt = fparams[F_DT]
    hdt = 0.5 * dt
    half_skin2 = (0.5 * fparams[F_SKIN]) ** 2
    vlim2 = fparams[F_VLIM] ** 2
    mode = iparams[I_BREAK_MODE]
    iparams[I_NBREAK] = 0
    if iparams[I_REBUILD] != 0:
        st = _rebuild(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_c, pair_h,
                      pair_start, box, consts, fparams, iparams, err)
        if st != 0:
            return st
    if iparams[I_FORCES_VALID] == 0:
        st = _compute_forces(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn,
                             n_fn, pw_c, pair_i, pair_j, pair_c, pair_h,
                             iparams[I_NPAIRS], wall_kind, wall_geom, wall_vel, wall_h,
                             wall_force, consts, fparams, iparams, 0.0, err)
        iparams[I_FORCES_VALID] = 1
        if st != 0:
            return st
    for _step in range(n_steps):
        maxd2 = 0.0
        for i in range(n):
            im = inv_mass[i]
            ii = inv_inertia[i]
            for a in range(3):
                v[i, a] += hdt * f[i, a] * im
                w[i, a] += hdt * tq[i, a] * ii
                x[i, a] += dt * v[i, a]
            q0 = x[i, 0] - x_ref[i, 0]
            q1 = x[i, 1] - x_ref[i, 1]
            q2 = x[i, 2] - x_ref[i, 2]
            dq = q0 * q0 + q1 * q1 + q2 * q2
            if dq > maxd2:
                maxd2 = dq
        for k in range(nw):
            wall_geom[k, 0] += dt * wall_vel[k, 0]
            wall_geom[k, 1] += dt * wall_vel[k, 1]
            wall_geom[k, 2] += dt * wall_vel[k, 2]
        if maxd2 > half_skin2 or not (maxd2 == maxd2):
            st = _rebuild(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_c, pair_h,
                          pair_start, box, consts, fparams, iparams, err)
            if st != 0:
                # undo this step's drift so that the state is that of the last full step
                for i in range(n):
                    for a in range(3):
                        x[i, a] -= dt * v[i, a]
                        v[i, a] -= hdt * f[i, a] * inv_mass[i]
                        w[i, a] -= hdt * tq[i, a] * inv_inertia[i]
                for k in range(nw):
                    for a in range(3):
                        wall_geom[k, a] -= dt * wall_vel[k, a]
                if st == 5:
                    iparams[I_REBUILD] = 1
                return st
        st = _compute_forces(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn,
                             n_fn, pw_c, pair_i, pair_j, pair_c, pair_h,
                             iparams[I_NPAIRS], wall_kind, wall_geom, wall_vel, wall_h,
                             wall_force, consts, fparams, iparams, dt, err)
        vmax2 = 0.0
        imax = 0
        bad = -1
        for i in range(n):
            im = inv_mass[i]
            ii = inv_inertia[i]
            for a in range(3):
                v[i, a] += hdt * f[i, a] * im
                w[i, a] += hdt * tq[i, a] * ii
            s = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
            if s > vmax2:
                vmax2 = s
                imax = i
            if bad < 0 and not (s - s == 0.0):  # NaN or Inf (inf - inf is NaN)
                bad = i
        iparams[I_STEP] += 1
        iparams[I_NAVG] += 1
        for k in range(nw):
            for a in range(3):
                wall_force_sum[k, a] += wall_force[k, a]
        if bad >= 0:
            err[0] = bad
            return 6
        if st != 0:
            return st
        if vmax2 > vlim2:
            err[0] = imax
            return 2
        if mode > 0:
            nb = 0
            for i in range(n):
                if mode == 1:
                    crit = max_fn[i]
                elif n_fn[i] > 0:
                    crit = sum_fn[i] / n_fn[i]
                else:
                    crit = 0.0
                if crit >= strength[i] * (1.0 - damage[i]):
                    break_idx[nb] = i
                    nb += 1
            if nb > 0:
                iparams[I_NBREAK] = nb
                return 1
    return 0


def new_params() -> tuple[np.ndarray, np.ndarray]:
    """Zeroed (fparams, iparams) arrays of the right length."""
    return np.zeros(N_FPARAMS), np.zeros(N_IPARAMS, dtype=np.int64)
