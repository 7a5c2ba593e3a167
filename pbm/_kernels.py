"""Compiled kernel of the staged compression (plain arrays in, plain arrays out).

:func:`staged` runs the pool scheme of :mod:`pbm.compression` (see its module docstring)
and performs the same IEEE operations, element by element, as the NumPy reference
``pbm.compression._solve_reference``, except the fragment mat-vec ``B @ broken``: here it is
a sum over parent classes in ascending order (:func:`_fragments`), where NumPy's BLAS sums
in an order of its own (and of the BLAS build), so the two agree to rounding (a few ulps
per stage), not bit for bit.
"""

from __future__ import annotations

from pbm._jit import njit


@njit
def _fragments(b_t, first, broken, out):
    """``out = B @ broken``, each entry summed over parents ``j`` in ascending order.

    ``out[i] = (...((0 + B[i, 0] broken[0]) + B[i, 1] broken[1]) + ...)``, exactly (products
    with the zeros of ``B`` add nothing, so skipping them does not change a bit; nor do parents
    that broke no mass, which are skipped too).  Four
    parents per pass over the rows keep that order while loading and storing ``out`` a
    quarter as often; rows above ``first[j]`` (exact zeros of column ``j`` of the
    lower-triangular ``B``; ``first`` non-decreasing) are skipped.  ``b_t = B.T`` in C order.
    The loops index slices from 0 so that LLVM vectorises them.
    """
    n1 = broken.size
    for i in range(n1):  # loops, not slice assignment: it compiles numpy's broadcasting
        out[i] = 0.0     # setitem with its error-message string code (~1 s cold)
    j = 0
    while j + 4 <= n1:
        s = first[j]
        v0, v1, v2, v3 = broken[j], broken[j + 1], broken[j + 2], broken[j + 3]
        if v0 == 0.0 and v1 == 0.0 and v2 == 0.0 and v3 == 0.0:
            j += 4  # adding finite B x (+-0) changes no bit: empty or unloaded classes
            continue
        r0, r1, r2, r3 = b_t[j, s:], b_t[j + 1, s:], b_t[j + 2, s:], b_t[j + 3, s:]
        o = out[s:]
        for i in range(o.size):
            o[i] = (((o[i] + r0[i] * v0) + r1[i] * v1) + r2[i] * v2) + r3[i] * v3
        j += 4
    while j < n1:
        s = first[j]
        v = broken[j]
        if v == 0.0:
            j += 1
            continue
        r = b_t[j, s:]
        o = out[s:]
        for i in range(o.size):
            o[i] += r[i] * v
        j += 1


@njit
def staged(feed, b_t, first, table, stress, memory, mass, broken, total, fresh, br, frag,
           merged, pools, active, order, slot, free):
    """Staged compression over plain arrays; fills ``mass`` and ``broken`` in place.

    Parameters
    ----------
    feed : (n1,) mass per class;  b_t : (n1, n1) transposed breakage matrix, C order;
    first : (n1,) int64, non-decreasing; rows above ``first[j]`` of column ``j`` of ``B`` are 0;
    table : (k, n1) cumulative selection;  stress : (k,) bed stress;  memory : bool;
    mass, broken : (k, n1) outputs (mass after each stage, mass broken in each stage).
    total, fresh : (n1,) copies of ``feed``; br, frag, merged : (n1,) scratch;
    pools : (k, n1) scratch (``(0, n1)`` without memory); active : (k,) bool, False;
    order, slot, free : (k,) int64 scratch. The caller allocates them: allocating inside the
    kernel compiles numpy's allocation overloads and their error-message string code (~1.5 s
    of the kernel's ~2.7 s cold compile).

    The pool of running maximum ``stress[k]`` (key ``k``) is kept in row ``slot[k]`` of
    ``pools``, rows taken from the stack ``free`` and given back when the pool merges into a
    higher one, so that a rising path, which keeps one or two pools alive, writes two rows
    of ``pools`` instead of one per stage (fresh memory: page faults).  The keys are kept in
    ``order`` in the order the pools were created (the iteration order of the reference's
    dict), so that the broken masses are summed in the same order.
    """
    n_stages, n1 = table.shape
    n_active = 0
    n_free = pools.shape[0]
    for a in range(n_free):  # slot 0 on top: a rising path uses rows 0 and 1 only
        free[a] = n_free - 1 - a
    for n in range(n_stages):
        if memory:
            sig = stress[n]
            for i in range(n1):
                br[i] = 0.0
            have_merged = False
            kept = 0
            for a in range(n_active):
                k = order[a]
                if stress[k] < sig:  # survivors of pool k now see a higher maximum
                    pool = pools[slot[k]]
                    for i in range(n1):
                        t_prev = table[k, i]
                        left = 1.0 - t_prev
                        s = 1.0
                        if left > 0.0:
                            s = (table[n, i] - t_prev) / left
                            if s < 0.0:
                                s = 0.0
                            elif s > 1.0:
                                s = 1.0
                        m = pool[i]
                        b_k = s * m
                        br[i] += b_k
                        if have_merged:
                            merged[i] = merged[i] + (m - b_k)
                        else:
                            merged[i] = m - b_k
                    have_merged = True
                    active[k] = False
                    free[n_free] = slot[k]
                    n_free += 1
                else:
                    order[kept] = k
                    kept += 1
            n_active = kept
            key = n if (n == 0 or sig > stress[n - 1]) else n - 1
            if have_merged:
                n_free -= 1
                slot[n] = free[n_free]
                pool = pools[slot[n]]
                for i in range(n1):
                    pool[i] = merged[i]
                active[n] = True
                order[n_active] = n
                n_active += 1
            new_key = not active[key]
            if new_key:
                n_free -= 1
                slot[key] = free[n_free]
            pool = pools[slot[key]]
            for i in range(n1):  # fresh fragments, untested: P_prev = 0
                b_f = table[key, i] * fresh[i]
                br[i] += b_f
                surv = fresh[i] - b_f
                if new_key:
                    pool[i] = surv
                else:
                    pool[i] = pool[i] + surv
            if new_key:
                active[key] = True
                order[n_active] = key
                n_active += 1
        else:
            for i in range(n1):
                br[i] = table[n, i] * total[i]
        _fragments(b_t, first, br, frag)
        for i in range(n1):
            total[i] = (total[i] - br[i]) + frag[i]
            fresh[i] = frag[i]
            mass[n, i] = total[i]
            broken[n, i] = br[i]
