"""Compiled mass balance of the sieve component: power-law breakage matrices and one PBM stage.

:class:`multiscale.diagnose.sieve.SieveComponent` evaluates its likelihood thousands of times
per diagnosis (every optimizer step, every bootstrap replicate), on a few samples and a
dozen classes, where numpy's per-call overheads were most of the cost: a breakage matrix
rebuilt for a new ``c`` or ``d_max/d_p`` took 120-180 us, a matrix per test (breakage
varying with a covariate) 250-300 us. These kernels work over plain arrays and do the same
arithmetic:

* :func:`_power_matrices`: the class-integrated breakage matrix of ``B = x^c``,
  ``x = d / (r d_p)`` clipped to [0, 1], one per ``(c, r)``: :func:`pbm.matrix.breakage_matrix`
  of a :class:`~multiscale.comminution.breakage.BreakageFunction` (Gauss-Legendre nodes in
  ``log d_p`` across each parent class, the cumulative differenced over each receiving
  class, the pan the residual and a sink); equal to it to rounding (tested), the pan's
  residual a plain sum rather than an exactly rounded one;
* :func:`_stage`: one stage ``m = f - T f + B (T f)`` per sample, optionally with a fraction
  ``s`` of the fresh fragments broken once more, the mass below a cut dropped, and the
  predicted class fractions with the unaccounted mass (floored) as the last category;
* :func:`_stage_grad`: the derivatives of a likelihood backwards through the stage;
* :func:`_selection_rows`: the tabulated selection of every (stress, class) pair, or its
  derivatives in ``ln sigma`` and the strength shape.

Compiled with :data:`multiscale._jit.JIT_OPTIONS` at the first call; they call no compiled
code of another module (see :mod:`multiscale._jit`).
"""

from __future__ import annotations

import numpy as np

from multiscale._jit import njit


@njit
def _power_matrices(edges, c, r, dp, w, out):
    """Breakage matrices of ``B = x^c``, ``d_max = r d_p``, on the grid of ``edges``.

    Parameters
    ----------
    edges : ndarray, shape (n + 1,)
        Descending class edges (m); the pan is below the last.
    c, r : ndarray, shape (T,)
        Exponent and largest-fragment ratio of each matrix.
    dp : ndarray, shape (n, q)
        Parent sizes at the Gauss-Legendre nodes of each class (:func:`pbm.matrix.parent_sizes`).
    w : ndarray, shape (q,)
        Gauss-Legendre weights on [0, 1].
    out : ndarray, shape (T, n + 1, n + 1)
        Filled: ``out[k, i, j]`` the mass fraction of parent class ``j``'s fragments in
        class ``i`` (pan last).
    """
    n = edges.size - 1
    q = w.size
    cum = np.empty(n + 1)
    for k in range(c.size):
        m = out[k]
        m[:, :] = 0.0
        for j in range(n):
            cum[:] = 0.0
            for a in range(q):
                dmax = r[k] * dp[j, a]
                for e in range(n + 1):
                    x = edges[e] / dmax
                    # 1^c w = w: no power for the edges above the largest fragment
                    cum[e] += x ** c[k] * w[a] if x < 1.0 else w[a]
            total = 0.0
            for i in range(n):
                frac = max(cum[i] - cum[i + 1], 0.0)
                m[i, j] = frac
                total += frac
            m[n, j] = max(1.0 - total, 0.0)
        m[n, n] = 1.0


@njit
def _stage(feed, matrices, table, s, cut, lost_floor, mass, out, again):
    """One PBM stage per sample, and the predicted fractions.

    Parameters
    ----------
    feed : ndarray, shape (T, K)
        Feed mass per class (pan last; with ``cut``, an empty class below the cut last).
    matrices : ndarray, shape (T, K, K) or (1, K, K)
        Breakage matrix of each sample, or one for all.
    table : ndarray, shape (T, K)
        Cumulative selection (broken fraction) per class; the pan's 0.
    s : float
        Fraction of the fresh fragments broken once more (secondary breakage); < 0: none.
    cut : bool
        The last class is the mass below the cut: lost, not recorded.
    lost_floor : float
        Smallest predicted unaccounted mass fraction.
    mass : ndarray, shape (T, K)
        Filled with the mass after the stage (``f - T f + B (T f)``, then
        ``- s F + B (s F)`` with ``F`` the fresh fragments ``B (T f)`` but the pan's).
    out : ndarray, shape (T, K - cut + 1)
        Filled with the predicted fractions of the feed: the recorded classes (clipped at
        0), then the unaccounted mass ``max(1 - sum, lost_floor)``, renormalised to sum 1.
    again : ndarray, shape (T, K)
        With ``s >= 0``, filled with the mass change per unit of ``s``, ``B F - F`` (what
        :func:`_stage_grad` needs); untouched otherwise.
    """
    n_t, k = feed.shape
    broken = np.empty(k)
    fresh = np.empty(k)
    one = matrices.shape[0] == 1
    kept = k - 1 if cut else k
    for u in range(n_t):
        m = matrices[0] if one else matrices[u]
        for i in range(k):
            broken[i] = feed[u, i] * table[u, i]
        for i in range(k):
            acc = 0.0
            for j in range(k):
                acc += m[i, j] * broken[j]
            fresh[i] = acc
            mass[u, i] = feed[u, i] - broken[i] + acc
        if s >= 0.0:
            fresh[k - 1] = 0.0  # the pan is a sink
            for i in range(k):
                acc = 0.0
                for j in range(k):
                    acc += m[i, j] * fresh[j]
                again[u, i] = acc - fresh[i]
            for i in range(k):
                fresh[i] *= s
            for i in range(k):
                acc = 0.0
                for j in range(k):
                    acc += m[i, j] * fresh[j]
                mass[u, i] = mass[u, i] - fresh[i] + acc
        total = 0.0
        for i in range(k):
            total += feed[u, i]
        recorded = 0.0
        for i in range(kept):
            v = max(mass[u, i], 0.0) / total
            out[u, i] = v
            recorded += v
        lost = max(1.0 - recorded, lost_floor)
        norm = recorded + lost
        for i in range(kept):
            out[u, i] /= norm
        out[u, kept] = lost / norm


@njit
def _stage_grad(feed, matrix, s, cut, lost_floor, mass, probs, again, g_probs, d_log, d_b,
                out):
    """Backwards through :func:`_stage` (one matrix for all samples): the derivatives of a
    likelihood whose derivatives in the predicted fractions are ``g_probs``.

    Parameters
    ----------
    feed : ndarray, shape (T, K)
    matrix : ndarray, shape (K, K)
    s, cut, lost_floor
        As :func:`_stage` took them.
    mass, probs, again : ndarray, shape (T, K), (T, K - cut + 1) and (T, K)
        What :func:`_stage` gave.
    g_probs : ndarray, shape (T, K - cut + 1)
        Derivatives of each sample's likelihood in its ``probs`` (as given, before the
        renormalisation).
    d_log, d_b : ndarray, shape (T, K)
        Derivatives of ``table`` in ``ln sigma`` and in the strength shape ``b``.
    out : ndarray, shape (T, 3)
        Filled with the derivatives in ``s``, in ``ln sigma`` and in ``b``: through the
        renormalisation ``p = q / sum q``, the floored unaccounted mass, the clip at 0 and
        the feed total (``dl/dm``), then the balance ``m = f + (f T)(B^T - I)`` and
        ``+ s F (B^T - I)``, ``F = (f T) B^T`` with the pan's set to 0 (``dl/dT``).
    """
    n_t, k = feed.shape
    kept = k - 1 if cut else k
    g_fresh = np.empty(k)
    g_mass = np.empty(k)
    g_broken = np.empty(k)
    for u in range(n_t):
        total = 0.0
        for i in range(k):
            total += feed[u, i]
        recorded = 0.0
        for i in range(kept):
            recorded += max(mass[u, i], 0.0) / total
        lost_raw = 1.0 - recorded
        q_sum = recorded + max(lost_raw, lost_floor)
        dot = 0.0
        for i in range(kept + 1):
            dot += g_probs[u, i] * probs[u, i]
        g_lost = (g_probs[u, kept] - dot) / q_sum if lost_raw > lost_floor else 0.0
        for i in range(k):
            g_mass[i] = 0.0
            if i < kept and mass[u, i] > 0.0:
                g_mass[i] = ((g_probs[u, i] - dot) / q_sum - g_lost) / total
        for j in range(k):
            acc = 0.0
            for i in range(k):
                acc += g_mass[i] * matrix[i, j]
            g_broken[j] = acc - g_mass[j]
        g_s = 0.0
        if s >= 0.0:
            for i in range(k):
                g_s += g_mass[i] * again[u, i]
            for i in range(k):  # dl/dF, the pan's 0, into dl/d(f T) through F = (f T) B^T
                g_fresh[i] = s * g_broken[i] if i < k - 1 else 0.0
            for j in range(k):
                acc = 0.0
                for i in range(k):
                    acc += g_fresh[i] * matrix[i, j]
                g_broken[j] += acc
        g_log = 0.0
        g_b = 0.0
        for j in range(k):
            g_table = feed[u, j] * g_broken[j]
            g_log += g_table * d_log[u, j]
            g_b += g_table * d_b[u, j]
        out[u, 0] = g_s
        out[u, 1] = g_log
        out[u, 2] = g_b


@njit
def _selection_rows(diameters, stress, d_ref, log_s, p, slope, derivatives, out, d_b):
    """The tabulated selection of every (stress, class) pair or, with ``derivatives``, its
    derivatives in ``ln sigma`` and in the strength shape ``b``
    (:meth:`multiscale.diagnose.sieve._GridSelection.table` and ``derivatives``, which
    document them). The pan column is 0.

    Parameters
    ----------
    diameters : ndarray, shape (n,)
    stress : ndarray, shape (T,)
    d_ref : float
    log_s : ndarray, shape (S,)
        Ascending nodes of the table in ``ln(sigma d^2 / d_ref^2)``.
    p : ndarray, shape (S,) or (0,)
        The selection at the nodes (table) or its derivative in ``b`` (derivatives; empty:
        ``b`` beyond the grid, 0), interpolated linearly at
        ``ln(max(sigma d^2 / d_ref^2, 1e-30))``, 0 below the first node and ``p[-1]`` above
        the last (as ``np.interp(arg, log_s, p, left=0, right=p[-1])``).
    slope : ndarray, shape (S - 1,)
        The selection's slope on each interval (read with ``derivatives``).
    derivatives : bool
    out, d_b : ndarray, shape (T, n + 1)
        ``out`` the table, or with ``derivatives`` the derivative in ``ln sigma`` (the slope
        of the argument's interval, 0 outside the table and where the argument is floored)
        and ``d_b`` the one in ``b``.
    """
    n_s = log_s.size
    k = diameters.size
    for u in range(stress.size):
        for i in range(k + 1):
            out[u, i] = 0.0
            if derivatives:
                d_b[u, i] = 0.0
        for i in range(k):
            ratio = diameters[i] / d_ref
            raw = stress[u] * ratio ** 2
            arg = np.log(max(raw, 1e-30))
            m = np.searchsorted(log_s, arg, side="right") - 1
            if derivatives and 0 <= m < n_s - 1 and raw > 1e-30:
                out[u, i] = slope[m]
            if p.size == 0 or m < 0:
                value = 0.0
            elif m >= n_s - 1:
                value = p[n_s - 1]
            else:
                value = p[m] + (arg - log_s[m]) * (p[m + 1] - p[m]) / (log_s[m + 1] - log_s[m])
            if derivatives:
                d_b[u, i] = value
            else:
                out[u, i] = value
