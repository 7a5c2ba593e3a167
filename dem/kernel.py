"""The time-stepping kernel: many velocity-Verlet steps per call, returning a status code.

Order of operations in one step (the only order; HOOMD-style pseudocode)::

    v += dt/2 F/m ;  w += dt/2 T/I                 # first half kick (F, T of previous step)
    x += dt v                                       # drift; track max |x - x_ref|
    p_wall += dt v_wall                             # walls move (platen)
    if max |x - x_ref| > skin/2: rebuild pairs      # cell list, histories carried over
    F = m g ; T = 0 ; pair contacts ; wall contacts # forces at new x, half-step velocities
                                                    # (dem.forces: one fixed summation order)
    v += dt/2 F/m ;  w += dt/2 T/I                 # second half kick
    step += 1 ; wall-force sums ; family reset      # bookkeeping
    checks: non-finite velocity (6), speed limit (2), break criterion (1)

Without a break test (``break_mode`` 0) the second half kick of a step and the first half kick
and drift of the next run as one pass over the particles (:func:`_kick_kick_drift`: the same
operations in the same order, so the same bits), but in the last step of a call. When a check
of that step then stops the run (an error status), the pass is undone, so the state is that
of the end of the step to rounding (:func:`_undo_kick_drift`), as after a failed rebuild.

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
from dem.forces import (
    U1,
    U2,
    U3,
    _flat_state,
    _force_status,
    _incidence,
    _init_range,
    _near_walls,
    _pair_loop,
    _scratch,
    _wall_range,
)
from dem.grid import _build_pairs, _wall_constants

#: Near-wall lists keep the walls closer than this many skins (:func:`dem.forces._near_walls`).
WALL_MARGIN = 1.5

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
def _coordination(n, x, radius, pair_i, pair_j, n_pairs, family, coord):
    """Number of touching non-sibling neighbours of each particle (walls excluded)."""
    for i in range(n):
        coord[i] = 0
    for k in range(n_pairs):
        i = pair_i[k]
        j = pair_j[k]
        d0 = x[i, 0] - x[j, 0]
        d1 = x[i, 1] - x[j, 1]
        d2 = x[i, 2] - x[j, 2]
        rsum = radius[i] + radius[j]
        if d0 * d0 + d1 * d1 + d2 * d2 < rsum * rsum:
            if family[i] < 0 or family[i] != family[j]:
                coord[i] += 1
                coord[j] += 1


@njit
def _compute_forces(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn, n_fn,
                    pw_c, pair_i, pair_j, pair_h, pair_start, n_pairs, wall_kind,
                    wall_geom, wall_vel, wall_h, wall_force, consts, fparams, iparams, hist_dt,
                    err, scratch):
    """Gravity + all contact forces and torques at the current positions, one thread
    (:mod:`dem.forces`; ``scratch`` from :func:`dem.forces._scratch`). Returns a status
    (0, 3 or 4)."""
    (pcode, pbuf, proll, rev_start, rev_k, wbuf, wany, wall_n, wall_list, cross, blk_n,
     blk) = scratch[:12]
    use_family = iparams[I_NFAMILY] > 0
    want_mean = iparams[I_BREAK_MODE] == 2
    _init_range(0, n, f, tq, radius, mass, sib, max_fn, sum_fn, n_fn, want_mean,
                rev_start, rev_k, consts[0, 5], pcode, pbuf, proll, fparams[F_GX],
                fparams[F_GY], fparams[F_GZ])
    last_pair_over = _pair_loop(0, n, n, False, x, v, w, f, tq, radius, mass, family, sib,
                                max_fn, sum_fn, n_fn, want_mean, pair_j, pair_h, pair_start,
                                use_family, consts[0], fparams[F_DT], fparams[F_OVERLAP],
                                hist_dt, pcode, pbuf, proll, cross, blk_n[0], blk[0])
    escaped, wall_over, n_family, _ = _wall_range(
        0, n, True, x, v, w, f, tq, radius, family, sib, max_fn, sum_fn, n_fn, pw_c, wall_kind,
        wall_geom, wall_vel, wall_h, wall_force, consts[1, 4], consts[1, 5], hist_dt,
        fparams[F_OVERLAP], use_family, wbuf, wany, wall_n, wall_list)
    if use_family:
        iparams[I_NFAMILY] = n_family
    return _force_status(pair_i, last_pair_over, escaped, wall_over, err)


@njit
def _rebuild(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_h, pair_start,
             wall_kind, wall_geom, wall_h, box, consts, fparams, iparams, err, scratch,
             threaded):
    """Rebuild the pair list, the per-particle wall constants and near walls and, for threads,
    the incidence list. Returns 0, 3 or 5. (:func:`dem.parallel._rebuild_threads` builds the
    pair list in threads.)"""
    np_new = _build_pairs(n, x, radius, x_ref, box, fparams[F_CELL], fparams[F_SKIN], pair_i,
                          pair_j, pair_h, pair_start, iparams[I_NPAIRS], iparams[I_NBUILT], err)
    return _after_build(np_new, n, x, radius, mass, pw_c, pair_j, pair_start, wall_kind,
                        wall_geom, wall_h, consts, fparams, iparams, scratch, threaded)


@njit
def _after_build(np_new, n, x, radius, mass, pw_c, pair_j, pair_start, wall_kind, wall_geom,
                 wall_h, consts, fparams, iparams, scratch, threaded):
    """What follows a pair-list build of ``np_new`` pairs (or its error code -1, -3): the wall
    constants, the counters and the derived lists. Returns 0, 3 or 5."""
    if np_new == -1:
        return 5
    if np_new == -3:
        return 3
    _wall_constants(n, radius, mass, consts, pw_c)
    iparams[I_NPAIRS] = np_new
    iparams[I_NBUILT] = n
    iparams[I_NREBUILD] += 1
    iparams[I_REBUILD] = 0
    _derived_lists(n, x, radius, pair_j, pair_start, wall_kind, wall_geom, wall_h, fparams,
                   scratch, threaded)
    return 0


@njit
def _derived_lists(n, x, radius, pair_j, pair_start, wall_kind, wall_geom, wall_h, fparams,
                   scratch, threaded):
    """What a kernel call derives from the pair list and the walls: the near walls and, for
    threads, the ranges and the lists of the pairs that cross them
    (:func:`dem.forces._incidence`; in ``scratch``, :func:`dem.forces._scratch`)."""
    if threaded:
        _incidence(n, scratch[12], pair_j, pair_start, scratch[3], scratch[4], scratch[9])
    _near_walls(n, x, radius, wall_kind, wall_geom, WALL_MARGIN * fparams[F_SKIN], wall_h,
                scratch[7], scratch[8])


#: Particles per tile of the kicks: the vectorised updates and the scalar checks of a tile
#: run while its arrays are in the first-level cache.
KICK_TILE = 256


@njit
def _kicks(t0, t1, vf, ff, inv_mass, hdt, twice, speeds, s2):
    """Half kick of particles t0 <= i < t1: vf[3 i + a] += hdt ff[3 i + a] inv_mass[i] (flat
    (3 n,) views): of v (with f, 1/m) or of w (with the torque, 1/I). With ``twice``, this
    step's second half kick and the next step's first (the same increment, added twice: the
    bits of two passes, with v read and written once); with ``speeds``, |v|^2 after the
    first into ``s2[i - t0]`` (:data:`KICK_TILE`,) for :func:`_speeds`. LLVM vectorises it."""
    for i in range(t0, t1):
        im = inv_mass[i]
        b = U3 * np.uint64(i)
        a0 = hdt * ff[b] * im
        a1 = hdt * ff[b + U1] * im
        a2 = hdt * ff[b + U2] * im
        v0 = vf[b] + a0
        v1 = vf[b + U1] + a1
        v2 = vf[b + U2] + a2
        if speeds:
            s2[i - t0] = v0 * v0 + v1 * v1 + v2 * v2
        if twice:
            v0 += a0
            v1 += a1
            v2 += a2
        vf[b] = v0
        vf[b + U1] = v1
        vf[b + U2] = v2


@njit
def _drift(t0, t1, xf, vf, rf, dt, maxd2):
    """Drift of particles t0 <= i < t1 (flat (3 n,) views, vectorised), then the largest
    |x - x_ref|^2 of them and ``maxd2``."""
    for q in range(U3 * np.uint64(t0), U3 * np.uint64(t1)):
        xf[q] += dt * vf[q]
    for i in range(t0, t1):
        b = U3 * np.uint64(i)
        q0 = xf[b] - rf[b]
        q1 = xf[b + U1] - rf[b + U1]
        q2 = xf[b + U2] - rf[b + U2]
        dq = q0 * q0 + q1 * q1 + q2 * q2
        if dq > maxd2:
            maxd2 = dq
    return maxd2


@njit
def _speeds(t0, t1, s2, vmax2, imax, bad):
    """The speed checks of particles t0 <= i < t1 after their second half kick (speed^2 in
    ``s2[i - t0]``, :func:`_kicks`), carried on from (vmax2, imax, bad): the largest speed^2,
    the first particle with it, the first particle with a non-finite speed or -1."""
    for i in range(t0, t1):
        s = s2[i - t0]
        if s > vmax2:
            vmax2 = s
            imax = i
        if bad < 0 and not (s - s == 0.0):  # NaN or Inf (inf - inf is NaN)
            bad = i
    return vmax2, imax, bad


@njit
def _kick_drift(p0, p1, x, v, w, f, tq, inv_mass, inv_inertia, x_ref, hdt, dt):
    """First half kick and drift of particles p0 <= i < p1; returns max |x - x_ref|^2.
    Tile by tile (:data:`KICK_TILE`): the kicks (:func:`_kicks`) and the drift vectorised,
    then the displacement check (the same operations per element as one loop over all:
    the same bits)."""
    xf, vf, wf, ff, tf = _flat_state(x, v, w, f, tq)
    rf = x_ref.reshape(x_ref.size)
    maxd2 = 0.0
    no = p1 < p0  # not the literal False: _kicks would compile once per literal pattern
    for t0 in range(p0, p1, KICK_TILE):
        t1 = min(t0 + KICK_TILE, p1)
        # without speeds _kicks never touches its buffer: rf stands in (same type, one compile)
        _kicks(t0, t1, vf, ff, inv_mass, hdt, no, no, rf)
        _kicks(t0, t1, wf, tf, inv_inertia, hdt, no, no, rf)
        maxd2 = _drift(t0, t1, xf, vf, rf, dt, maxd2)
    return maxd2


@njit
def _breaks(mode, max_fn, sum_fn, n_fn, strength, damage):
    """Break criterion of one particle (module docstring). Scalars only: with array arguments
    this call per particle and step cost reference counting (the bed with breakage ran at
    0.6x the rate of the bed without)."""
    if mode == 1:
        crit = max_fn
    elif n_fn > 0:
        crit = sum_fn / n_fn
    else:
        crit = 0.0
    return crit >= strength * (1.0 - damage)


@njit
def _kick(p0, p1, v, w, f, tq, inv_mass, inv_inertia, hdt, mode, strength, damage, max_fn,
          sum_fn, n_fn):
    """Second half kick of particles p0 <= i < p1, tile by tile as :func:`_kick_drift`.
    Returns (largest speed^2, the first particle with it, the first with a non-finite speed
    or -1, the number that break)."""
    vmax2 = 0.0
    imax = p1 - p1 + p0  # not the literals 0 and -1: _speeds would also compile for
    bad = p1 - p1 - 1    # Literal[int](0) and Literal[int](-1) (cold start)
    n_break = 0
    vf = v.reshape(v.size)
    wf = w.reshape(w.size)
    ff = f.reshape(f.size)
    tf = tq.reshape(tq.size)
    s2 = np.empty(KICK_TILE)
    no = p1 < p0  # not the literals: _kicks would compile once per literal pattern
    for t0 in range(p0, p1, KICK_TILE):
        t1 = min(t0 + KICK_TILE, p1)
        _kicks(t0, t1, vf, ff, inv_mass, hdt, no, not no, s2)
        _kicks(t0, t1, wf, tf, inv_inertia, hdt, no, no, s2)
        vmax2, imax, bad = _speeds(t0, t1, s2, vmax2, imax, bad)
        if mode > 0:
            for i in range(t0, t1):
                if _breaks(mode, max_fn[i], sum_fn[i], n_fn[i], strength[i], damage[i]):
                    n_break += 1
    return vmax2, imax, bad, n_break


@njit
def _fuses(mode, step, n_steps):
    """Whether step ``step`` of a call of ``n_steps`` ends with :func:`_kick_kick_drift`: only
    without a break test and not in the call's last step (module docstring). Both kernels
    decide by this, so that every thread count takes the same path, error statuses included."""
    return mode == 0 and step < n_steps - 1


@njit
def _kick_kick_drift(p0, p1, x, v, w, f, tq, inv_mass, inv_inertia, x_ref, hdt, dt):
    """The second half kick of this step (:func:`_kick` without a break test) and the first
    half kick and drift of the next (:func:`_kick_drift`) of particles p0 <= i < p1 in one
    pass, tile by tile: the same operations in the same order, so the same bits, with the
    particle arrays read once per step in place of twice. Returns (largest speed^2 after the
    second kick, the first particle with it, the first non-finite or -1, max
    |x - x_ref|^2 after the drift). :func:`_undo_kick_drift` goes back to the end of this
    step (to rounding) when the checks stop the run."""
    xf, vf, wf, ff, tf = _flat_state(x, v, w, f, tq)
    rf = x_ref.reshape(x_ref.size)
    vmax2 = 0.0
    imax = p1 - p1 + p0  # not the literals 0 and -1: _speeds would also compile for
    bad = p1 - p1 - 1    # Literal[int](0) and Literal[int](-1) (cold start)
    maxd2 = 0.0
    s2 = np.empty(KICK_TILE)
    no = p1 < p0  # not the literals: _kicks would compile once per literal pattern
    for t0 in range(p0, p1, KICK_TILE):
        t1 = min(t0 + KICK_TILE, p1)
        _kicks(t0, t1, vf, ff, inv_mass, hdt, not no, not no, s2)
        _kicks(t0, t1, wf, tf, inv_inertia, hdt, not no, no, s2)
        vmax2, imax, bad = _speeds(t0, t1, s2, vmax2, imax, bad)
        maxd2 = _drift(t0, t1, xf, vf, rf, dt, maxd2)
    return vmax2, imax, bad, maxd2


@njit
def _move_walls(n, x, radius, wall_kind, wall_geom, wall_vel, wall_h, dt, skin, travel,
                scratch):
    """Move the walls by one step; returns how far the walls have moved since their near-wall
    lists were built (at most skin/2: past it they are built again here)."""
    step = 0.0
    for k in range(wall_geom.shape[0]):
        wall_geom[k, 0] += dt * wall_vel[k, 0]
        wall_geom[k, 1] += dt * wall_vel[k, 1]
        wall_geom[k, 2] += dt * wall_vel[k, 2]
        step = max(step, dt * math.sqrt(wall_vel[k, 0] ** 2 + wall_vel[k, 1] ** 2
                                        + wall_vel[k, 2] ** 2))
    travel += step
    if travel > 0.5 * skin:
        _near_walls(n, x, radius, wall_kind, wall_geom, WALL_MARGIN * skin, wall_h,
                    scratch[7], scratch[8])
        return 0.0
    return travel


@njit
def _undo_kick_drift(p0, p1, x, v, w, f, tq, inv_mass, inv_inertia, dt, hdt):
    """Undo the last first half kick and drift of particles p0 <= i < p1 (to rounding)."""
    for i in range(p0, p1):
        for a in range(3):
            x[i, a] -= dt * v[i, a]
            v[i, a] -= hdt * f[i, a] * inv_mass[i]
            w[i, a] -= hdt * tq[i, a] * inv_inertia[i]


@njit
def _undo_drift(n, x, v, w, f, tq, inv_mass, inv_inertia, wall_geom, wall_vel, dt, hdt):
    """Undo this step's kick and drift and the walls' move, so that the state is that of the
    last full step (to rounding)."""
    _undo_kick_drift(0, n, x, v, w, f, tq, inv_mass, inv_inertia, dt, hdt)
    for k in range(wall_geom.shape[0]):
        for a in range(3):
            wall_geom[k, a] -= dt * wall_vel[k, a]


@njit
def _end_step(n, vmax2, imax, bad, n_break, force_status, strength, damage, max_fn, sum_fn,
              n_fn, wall_force, wall_force_sum, fparams, iparams, break_idx, err):
    """Bookkeeping after a step and its checks: the status to return, or -1 to go on."""
    iparams[I_STEP] += 1
    iparams[I_NAVG] += 1
    for k in range(wall_force.shape[0]):
        for a in range(3):
            wall_force_sum[k, a] += wall_force[k, a]
    if bad >= 0:
        err[0] = bad
        return NONFINITE
    if force_status != 0:
        return force_status
    if vmax2 > fparams[F_VLIM] ** 2:
        err[0] = imax
        return BLOWUP
    if n_break > 0:
        mode = iparams[I_BREAK_MODE]
        nb = 0
        for i in range(n):
            if _breaks(mode, max_fn[i], sum_fn[i], n_fn[i], strength[i], damage[i]):
                break_idx[nb] = i
                nb += 1
        iparams[I_NBREAK] = nb
        return BREAK
    return -1


@njit
def _start(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn, n_fn, x_ref, pw_c,
           pair_i, pair_j, pair_h, pair_start, wall_kind, wall_geom, wall_vel, wall_h,
           wall_force, box, consts, fparams, iparams, err, scratch, threaded, rebuilt):
    """Start of a kernel call: a pending rebuild, for threads the incidence list of a list
    Python may have compacted, and the forces if they are not valid (one thread: the same
    bits). ``rebuilt``: the caller has just rebuilt the list and its derived lists
    (:func:`dem.parallel._advance_threads` builds a pending one in threads). Returns a status
    (0 = go on)."""
    iparams[I_NBREAK] = 0
    if iparams[I_REBUILD] != 0:
        st = _rebuild(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_h,
                      pair_start, wall_kind, wall_geom, wall_h, box, consts, fparams,
                      iparams, err, scratch, threaded)
        if st != 0:
            return st
    elif not rebuilt:
        _derived_lists(n, x, radius, pair_j, pair_start, wall_kind, wall_geom, wall_h,
                       fparams, scratch, threaded)
    if iparams[I_FORCES_VALID] == 0:
        st = _compute_forces(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn,
                             n_fn, pw_c, pair_i, pair_j, pair_h, pair_start,
                             iparams[I_NPAIRS], wall_kind, wall_geom, wall_vel, wall_h,
                             wall_force, consts, fparams, iparams, 0.0, err, scratch)
        iparams[I_FORCES_VALID] = 1
        return st
    return 0


@njit
def _advance(n_steps, x, v, w, f, tq, radius, mass, inv_mass, inv_inertia, strength, damage,
             family, sib, max_fn, sum_fn, n_fn, x_ref, pw_c, pair_i, pair_j,
             pair_h, pair_start, wall_kind, wall_geom, wall_vel, wall_h, wall_force,
             wall_force_sum, box, consts, fparams, iparams, break_idx, err):
    """Advance up to ``n_steps`` velocity-Verlet steps; return a status code (module doc).

    Shapes (cap = particle capacity, n = iparams[I_N] active, P pair capacity, W walls):
    x, v, w, f, tq, x_ref (cap, 3); radius, mass, inv_mass, inv_inertia, strength, damage,
    max_fn, sum_fn (cap,); family, sib, n_fn, break_idx (cap,) int64; pw_c (cap, 4);
    pair_i, pair_j (P,) int64; pair_h (P, 3); pair_start (cap + 1,) int64;
    wall_kind (W,); wall_geom (W, 8); wall_vel, wall_force, wall_force_sum (W, 3);
    wall_h (W * cap, 3) wall-major (row k cap + p); box (2, 3); consts (2, 8); fparams (8,);
    iparams (11,); err (2,).
    :func:`dem.parallel._advance_threads` is the same step in threads, with the same bits.
    """
    n = iparams[I_N]
    dt = fparams[F_DT]
    hdt = 0.5 * dt
    skin = fparams[F_SKIN]
    half_skin2 = (0.5 * skin) ** 2
    mode = iparams[I_BREAK_MODE]
    travel = 0.0
    scratch = _scratch(n, 0, wall_kind.shape[0], False, 1)
    st = _start(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn, n_fn, x_ref,
                pw_c, pair_i, pair_j, pair_h, pair_start, wall_kind, wall_geom,
                wall_vel, wall_h, wall_force, box, consts, fparams, iparams, err, scratch, False,
                n < 0)  # not rebuilt (n < 0, not the literal False: a second signature)
    if st != 0:
        return st
    advanced = False  # this step's first kick and drift done by the last step's pass
    maxd2 = 0.0
    for step in range(n_steps):
        if not advanced:
            maxd2 = _kick_drift(0, n, x, v, w, f, tq, inv_mass, inv_inertia, x_ref, hdt, dt)
        travel = _move_walls(n, x, radius, wall_kind, wall_geom, wall_vel, wall_h, dt, skin,
                             travel, scratch)
        if maxd2 > half_skin2:
            travel = 0.0
            st = _rebuild(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_h,
                          pair_start, wall_kind, wall_geom, wall_h, box, consts, fparams,
                          iparams, err, scratch, False)
            if st != 0:
                _undo_drift(n, x, v, w, f, tq, inv_mass, inv_inertia, wall_geom, wall_vel, dt,
                            hdt)
                if st == 5:
                    iparams[I_REBUILD] = 1
                return st
        st = _compute_forces(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn,
                             n_fn, pw_c, pair_i, pair_j, pair_h, pair_start,
                             iparams[I_NPAIRS], wall_kind, wall_geom, wall_vel, wall_h,
                             wall_force, consts, fparams, iparams, dt, err, scratch)
        advanced = _fuses(mode, step, n_steps)
        if advanced:
            vmax2, imax, bad, maxd2 = _kick_kick_drift(0, n, x, v, w, f, tq, inv_mass,
                                                       inv_inertia, x_ref, hdt, dt)
            n_break = 0
        else:
            vmax2, imax, bad, n_break = _kick(0, n, v, w, f, tq, inv_mass, inv_inertia, hdt,
                                              mode, strength, damage, max_fn, sum_fn, n_fn)
        st = _end_step(n, vmax2, imax, bad, n_break, st, strength, damage, max_fn, sum_fn,
                       n_fn, wall_force, wall_force_sum, fparams, iparams, break_idx, err)
        if st >= 0:
            if advanced:  # an error status: back to the end of this step
                _undo_kick_drift(0, n, x, v, w, f, tq, inv_mass, inv_inertia, dt, hdt)
            return st
    return 0


def new_params() -> tuple[np.ndarray, np.ndarray]:
    """Zeroed (fparams, iparams) arrays of the right length."""
    return np.zeros(N_FPARAMS), np.zeros(N_IPARAMS, dtype=np.int64)
