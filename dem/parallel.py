"""The time step in threads, with the bits of one thread.

:func:`_advance_threads` is :func:`dem.kernel._advance` with its particle and pair loops cut
into :data:`RANGES_PER_THREAD` ranges per thread (cut where few pairs cross them,
:func:`dem.forces._range_bounds`), run by numba's ``prange`` (OpenMP first,
:mod:`dem._jit`). In the forces' loop each thread takes its own ranges, then any another
thread has not started (:func:`_visit`, :func:`_claim`): which thread computes a range changes
no bit of it.

* kicks and drift are per particle (the second half kick of a range right after its forces,
  in the same parallel loop, and without a break test the next step's first half kick and
  drift too, :func:`dem.kernel._kick_kick_drift`); the largest displacement, the largest
  speed (first particle with it), the first non-finite speed and the break count are
  combined over the ranges in range order, which gives what one loop finds;
* forces take the two passes of :mod:`dem.forces`: the pairs that cross from one range into
  a later one into the pair buffer, then each range in the one-thread order (buffered pairs
  read back where they fall) and its walls; the forces on the walls are summed in particle
  order, range by range as each is done, by the first thread with no range left to take
  (:func:`_walls_in_order`), while the others finish theirs;
* a neighbour rebuild counts and writes each range's pairs in threads
  (:func:`_build_pairs_threads`: the same list); its cell sort, the incidence list and the
  event checks stay serial.

No floating-point sum depends on the thread count or on where the ranges are cut, so any
thread count gives the bits of :func:`dem.kernel._advance` (``tests/test_dem_threads.py``).
"""

from __future__ import annotations

import numpy as np
from numba import prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from dem._jit import njit, njit_threads
from dem.forces import (
    _force_status,
    _init_range,
    _pair_loop,
    _scratch,
    _wall_add,
    _wall_range,
    _wall_zero,
)
from dem.grid import _old_list, _sort_into_cells, _traverse
from dem.kernel import (
    F_CELL,
    F_DT,
    F_GX,
    F_GY,
    F_GZ,
    F_OVERLAP,
    F_SKIN,
    I_BREAK_MODE,
    I_N,
    I_NBUILT,
    I_NFAMILY,
    I_NPAIRS,
    I_REBUILD,
    _after_build,
    _end_step,
    _fuses,
    _kick,
    _kick_drift,
    _kick_kick_drift,
    _move_walls,
    _start,
    _undo_drift,
    _undo_kick_drift,
)

#: Ranges per thread of the threaded step. Each thread takes its own ranges in order, then
#: the ones the others have not started, from the far end of theirs (:func:`_visit`): when a
#: core runs slower for a while (a shared host), the faster takes over its last ranges in
#: place of waiting for them. Five per thread: 30 000 spheres on two threads took 0.78-0.95
#: of the time of one range per thread (``studies/benchmarks/README.md``, seventh session).
RANGES_PER_THREAD = 5


def _flag_pointer(context, builder, signature, args):
    """The address of ``flags[k]`` in an intrinsic's code (flags (K,) int64, k int)."""
    array_type = signature.args[0]
    array = context.make_array(array_type)(context, builder, args[0])
    return cgutils.get_item_pointer(context, builder, array_type, array, [args[1]])


@intrinsic
def _claim(typingctx, claimed, c):
    """``claimed[c]`` set to 1, atomically; returns what it was (0: the caller has range c,
    or the wall sum for c = 2 C). claimed (2 C + 1,) int64 (:func:`dem.forces._scratch`)."""

    def codegen(context, builder, signature, args):
        ptr = _flag_pointer(context, builder, signature, args)
        return builder.atomic_rmw("xchg", ptr, context.get_constant(types.int64, 1),
                                  "monotonic")

    return types.int64(claimed, c), codegen


@intrinsic
def _publish(typingctx, flags, k):
    """``flags[k]`` set to 1 with release order: what the thread wrote before is seen by a
    thread that then finds the flag set (:func:`_is_set`). flags (K,) int64."""

    def codegen(context, builder, signature, args):
        ptr = _flag_pointer(context, builder, signature, args)
        builder.store_atomic(context.get_constant(types.int64, 1), ptr, "release", 8)
        return context.get_dummy_value()

    return types.void(flags, k), codegen


@intrinsic
def _is_set(typingctx, flags, k):
    """``flags[k]``, read with acquire order (:func:`_publish`). flags (K,) int64."""

    def codegen(context, builder, signature, args):
        return builder.load_atomic(_flag_pointer(context, builder, signature, args),
                                   "acquire", 8)

    return types.int64(flags, k), codegen


@njit
def _visit(t, n_threads, n_ranges, q):
    """The q-th range (0 <= q < n_ranges) thread t tries: its own, ranges
    n_ranges t // T <= c < n_ranges (t + 1) // T, in order; then those of threads t + 1,
    t + 2, ... (mod T), each from its last backwards. Every range once for each t."""
    c0 = n_ranges * t // n_threads
    c1 = n_ranges * (t + 1) // n_threads
    if q < c1 - c0:
        return c0 + q
    q -= c1 - c0
    for s in range(1, n_threads):
        o = (t + s) % n_threads
        c0 = n_ranges * o // n_threads
        c1 = n_ranges * (o + 1) // n_threads
        if q < c1 - c0:
            return c1 - 1 - q
        q -= c1 - c0
    return -1


@njit
def _walls_in_order(wall_force, wbuf, wany, n_touch, bounds, flags):
    """The forces on the walls, range by range in order (:func:`dem.forces._wall_add`: one
    thread's sums), each range as soon as it is done (``flags[C + c]``, :func:`_publish`):
    run by the first thread with no range left to take, while the others finish theirs.
    n_touch (C,) int64 view, read once the range is done."""
    n_ranges = n_touch.shape[0]
    _wall_zero(wall_force)
    for c in range(n_ranges):
        while _is_set(flags, n_ranges + c) == 0:  # its thread is computing it
            pass
        _wall_add(wall_force, wbuf, wany, bounds[c], n_touch[c])


@njit_threads
def _compute_forces_threads(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn,
                            n_fn, pw_c, pair_i, pair_j, pair_h, pair_start, n_pairs,
                            wall_kind, wall_geom, wall_vel, wall_h, wall_force, consts,
                            fparams, iparams, hist_dt, err, scratch, chunk_out, kick, inv_mass,
                            inv_inertia, hdt, strength, damage, chunk_max, chunk_idx, x_ref,
                            drift, n_threads):
    """:func:`dem.kernel._compute_forces` in ``chunk_out.shape[0]`` ranges on ``n_threads``
    threads (module docstring). chunk_out (C, 5) int64: work space for the per-range results.

    With ``kick`` each range then gives its particles the second half kick
    (:func:`dem.kernel._kick`; their forces are complete once their range is done), its
    results in ``chunk_max[:, 1]`` and ``chunk_idx`` (C, 3): one parallel loop fewer per step.
    With ``drift`` as well, the first half kick and drift of the next step follow
    (:func:`dem.kernel._kick_kick_drift`, no break test), the largest displacement in
    ``chunk_max[:, 0]``: the next step then needs no parallel loop of its own for them.
    """
    (pcode, pbuf, proll, rev_start, rev_k, wbuf, wany, wall_n, wall_list, cross, blk_n, blk,
     bounds, claimed) = scratch
    use_family = iparams[I_NFAMILY] > 0
    want_mean = iparams[I_BREAK_MODE] == 2
    n_ranges = chunk_out.shape[0]
    any_cross = False  # ranges with pairs into a later one (dem.forces._incidence)
    for c in range(2 * n_ranges + 1):  # taken, done, the walls summed (_walls_in_order)
        claimed[c] = 0
    for c in range(n_ranges):
        chunk_out[c, 0] = -1
        any_cross |= bounds[c] < bounds[c + 1] and cross[bounds[c]] >= 0
    if any_cross:  # those pairs, into the pair buffer (no fork when there are none)
        for c in prange(n_ranges):
            chunk_out[c, 0] = _pair_loop(
                bounds[c], bounds[c + 1], n, True, x, v, w, f, tq, radius, mass, family, sib,
                max_fn, sum_fn, n_fn, want_mean, pair_j, pair_h, pair_start, use_family,
                consts[0], fparams[F_DT], fparams[F_OVERLAP], hist_dt, pcode, pbuf, proll,
                cross, blk_n[c], blk[c])
    for t in prange(n_threads):  # each range in the one-thread order, then its walls
        for q in range(n_ranges):
            c = _visit(t, n_threads, n_ranges, q)
            if _claim(claimed, c) != 0:  # taken by the thread that owns it, or by another
                continue
            p0 = bounds[c]
            p1 = bounds[c + 1]
            _init_range(p0, p1, f, tq, radius, mass, sib, max_fn, sum_fn, n_fn, want_mean,
                        rev_start, rev_k, consts[0, 5], pcode, pbuf, proll, fparams[F_GX],
                        fparams[F_GY], fparams[F_GZ])
            last = _pair_loop(p0, p1, n, False, x, v, w, f, tq, radius, mass, family, sib,
                              max_fn, sum_fn, n_fn, want_mean, pair_j, pair_h, pair_start,
                              use_family, consts[0], fparams[F_DT], fparams[F_OVERLAP], hist_dt,
                              pcode, pbuf, proll, cross, blk_n[c], blk[c])
            chunk_out[c, 0] = max(chunk_out[c, 0], last)
            escaped, wall_over, n_family, n_touch = _wall_range(
                p0, p1, False, x, v, w, f, tq, radius, family, sib, max_fn, sum_fn, n_fn,
                pw_c, wall_kind, wall_geom, wall_vel, wall_h, wall_force, consts[1, 4],
                consts[1, 5], hist_dt, fparams[F_OVERLAP], use_family, wbuf, wany, wall_n,
                wall_list)
            chunk_out[c, 1] = escaped
            chunk_out[c, 2] = wall_over
            chunk_out[c, 3] = n_family
            chunk_out[c, 4] = n_touch
            if kick and drift:
                vmax2_c, imax_c, bad_c, chunk_max[c, 0] = _kick_kick_drift(
                    p0, p1, x, v, w, f, tq, inv_mass, inv_inertia, x_ref, hdt, fparams[F_DT])
                n_break_c = 0
            elif kick:
                vmax2_c, imax_c, bad_c, n_break_c = _kick(
                    p0, p1, v, w, f, tq, inv_mass, inv_inertia, hdt, iparams[I_BREAK_MODE],
                    strength, damage, max_fn, sum_fn, n_fn)
            if kick:
                chunk_max[c, 1] = vmax2_c
                chunk_idx[c, 0] = imax_c
                chunk_idx[c, 1] = bad_c
                chunk_idx[c, 2] = n_break_c
            _publish(claimed, n_ranges + c)
        if _claim(claimed, 2 * n_ranges) == 0:  # the first thread out of ranges
            _walls_in_order(wall_force, wbuf, wany, chunk_out[:, 4], bounds, claimed)
    last_pair_over = -1
    escaped = -1
    wall_over = -1
    n_family = 0
    for c in range(n_ranges):  # in range order: the last / first that one loop would find
        last_pair_over = max(last_pair_over, chunk_out[c, 0])
        if escaped < 0:
            escaped = chunk_out[c, 1]
        wall_over = max(wall_over, chunk_out[c, 2])
        n_family += chunk_out[c, 3]
    if use_family:
        iparams[I_NFAMILY] = n_family
    return _force_status(pair_i, last_pair_over, escaped, wall_over, err)


@njit_threads
def _build_pairs_threads(n, x, radius, x_ref, box, cell_size, skin, pair_i, pair_j, pair_h,
                         pair_start, n_old, n_built, err, n_chunks):
    """:func:`dem.grid._build_pairs` (same arguments, results and list) with the particles in
    ``n_chunks`` ranges: each range counts its pairs in a thread, the counts give each range
    its first pair, and each range writes its pairs (and their carried-over histories) in a
    thread. The cell sort stays serial."""
    cell, start, order, nx, ny, nz = _sort_into_cells(n, x, box, cell_size, err)
    if nx < 0:
        return -3
    empty_i = np.zeros(1, dtype=np.int64)
    empty_h = np.zeros((1, 3))
    count_only, write, zero = n < 0, n >= 0, n - n  # not literals (dem.grid._build_pairs)
    first = np.zeros(n_chunks + 1, dtype=np.int64)
    for c in prange(n_chunks):
        first[c + 1] = _traverse(count_only, n * c // n_chunks, n * (c + 1) // n_chunks, zero,
                                 x, radius, cell, start, order, nx, ny, nz, skin, pair_i,
                                 pair_j, pair_h, pair_start, empty_i, empty_i, empty_h, zero)
    for c in range(n_chunks):
        first[c + 1] += first[c]
    count = first[n_chunks]
    if count > pair_i.shape[0]:
        err[1] = count
        return -1
    old_start, old_j, old_h, nb = _old_list(n, pair_j, pair_h, pair_start, n_old, n_built)
    for c in prange(n_chunks):
        p0 = n * c // n_chunks
        p1 = n * (c + 1) // n_chunks
        _traverse(write, p0, p1, first[c], x, radius, cell, start, order, nx, ny, nz, skin,
                  pair_i, pair_j, pair_h, pair_start, old_start, old_j, old_h, nb)
        for i in range(p0, p1):
            x_ref[i, 0] = x[i, 0]
            x_ref[i, 1] = x[i, 1]
            x_ref[i, 2] = x[i, 2]
    pair_start[n] = count
    return count


@njit
def _rebuild_threads(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_h, pair_start,
                     wall_kind, wall_geom, wall_h, box, consts, fparams, iparams, err, scratch,
                     n_chunks):
    """:func:`dem.kernel._rebuild` for threads, the pair list built by
    :func:`_build_pairs_threads`."""
    np_new = _build_pairs_threads(n, x, radius, x_ref, box, fparams[F_CELL], fparams[F_SKIN],
                                  pair_i, pair_j, pair_h, pair_start, iparams[I_NPAIRS],
                                  iparams[I_NBUILT], err, n_chunks)
    return _after_build(np_new, n, x, radius, mass, pw_c, pair_j, pair_start, wall_kind,
                        wall_geom, wall_h, consts, fparams, iparams, scratch,
                        n_chunks > 0)  # True, not as a literal (a second signature)


@njit_threads
def _advance_threads(n_steps, x, v, w, f, tq, radius, mass, inv_mass, inv_inertia, strength,
                     damage, family, sib, max_fn, sum_fn, n_fn, x_ref, pw_c, pair_i, pair_j,
                     pair_h, pair_start, wall_kind, wall_geom, wall_vel, wall_h,
                     wall_force, wall_force_sum, box, consts, fparams, iparams, break_idx, err,
                     n_threads):
    """:func:`dem.kernel._advance` (same arguments, same status codes, same bits) with its
    loops in ``RANGES_PER_THREAD * n_threads`` ranges run in ``n_threads`` threads."""
    n_ranges = RANGES_PER_THREAD * n_threads
    n = iparams[I_N]
    dt = fparams[F_DT]
    hdt = 0.5 * dt
    skin = fparams[F_SKIN]
    half_skin2 = (0.5 * skin) ** 2
    travel = 0.0
    scratch = _scratch(n, pair_i.shape[0], wall_kind.shape[0], consts[0, 5] > 0.0,
                       n_ranges)
    bounds = scratch[12]  # where the ranges start (dem.forces._range_bounds)
    chunk_out = np.zeros((n_ranges, 5), dtype=np.int64)
    chunk_max = np.zeros((n_ranges, 2))
    chunk_idx = np.zeros((n_ranges, 3), dtype=np.int64)
    # a rebuild pending from Python (after break events, grown arrays) in threads too
    rebuilt = iparams[I_REBUILD] != 0
    if rebuilt:
        st = _rebuild_threads(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_h,
                              pair_start, wall_kind, wall_geom, wall_h, box, consts, fparams,
                              iparams, err, scratch, n_threads)
        if st != 0:
            return st
    st = _start(n, x, v, w, f, tq, radius, mass, family, sib, max_fn, sum_fn, n_fn, x_ref,
                pw_c, pair_i, pair_j, pair_h, pair_start, wall_kind, wall_geom,
                wall_vel, wall_h, wall_force, box, consts, fparams, iparams, err, scratch, True,
                rebuilt)
    if st != 0:
        return st
    mode = iparams[I_BREAK_MODE]
    advanced = False  # this step's first kick and drift done by the last step's forces
    for step in range(n_steps):
        if not advanced:
            for c in prange(n_ranges):
                chunk_max[c, 0] = _kick_drift(bounds[c], bounds[c + 1], x, v, w, f, tq,
                                              inv_mass, inv_inertia, x_ref, hdt, dt)
        maxd2 = 0.0
        for c in range(n_ranges):
            if chunk_max[c, 0] > maxd2:
                maxd2 = chunk_max[c, 0]
        travel = _move_walls(n, x, radius, wall_kind, wall_geom, wall_vel, wall_h, dt, skin,
                             travel, scratch)
        if maxd2 > half_skin2:
            travel = 0.0
            st = _rebuild_threads(n, x, radius, mass, x_ref, pw_c, pair_i, pair_j, pair_h,
                                  pair_start, wall_kind, wall_geom, wall_h, box, consts,
                                  fparams, iparams, err, scratch, n_threads)
            if st != 0:
                _undo_drift(n, x, v, w, f, tq, inv_mass, inv_inertia, wall_geom, wall_vel, dt,
                            hdt)
                if st == 5:
                    iparams[I_REBUILD] = 1
                return st
        advanced = _fuses(mode, step, n_steps)
        st = _compute_forces_threads(n, x, v, w, f, tq, radius, mass, family, sib, max_fn,
                                     sum_fn, n_fn, pw_c, pair_i, pair_j, pair_h,
                                     pair_start, iparams[I_NPAIRS], wall_kind, wall_geom,
                                     wall_vel, wall_h, wall_force, consts, fparams, iparams,
                                     dt, err, scratch, chunk_out, True, inv_mass, inv_inertia,
                                     hdt, strength, damage, chunk_max, chunk_idx, x_ref,
                                     advanced, n_threads)
        vmax2 = 0.0
        imax = 0
        bad = -1
        n_break = 0
        for c in range(n_ranges):
            if chunk_max[c, 1] > vmax2:
                vmax2 = chunk_max[c, 1]
                imax = chunk_idx[c, 0]
            if bad < 0:
                bad = chunk_idx[c, 1]
            n_break += chunk_idx[c, 2]
        st = _end_step(n, vmax2, imax, bad, n_break, st, strength, damage, max_fn, sum_fn,
                       n_fn, wall_force, wall_force_sum, fparams, iparams, break_idx, err)
        if st >= 0:
            if advanced:  # an error status: back to the end of this step
                _undo_kick_drift(0, n, x, v, w, f, tq, inv_mass, inv_inertia, dt, hdt)
            return st
    return 0
