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
  predicted class fractions with the unaccounted mass (floored) as the last category.

Compiled with :data:`multiscale._jit.JIT_OPTIONS` at the first call; they call no compiled
code of another module (see :mod:`multiscale._jit`).
"""

from __future__ import annotations

import numpy as np

from multiscale._jit import njit


@njit
def _power_matrices(edges, c, r, t, w, out):
    """Breakage matrices of ``B = x^c``, ``d_max = r d_p``, on the grid of ``edges``.

    Parameters
    ----------
    edges : ndarray, shape (n + 1,)
        Descending class edges (m); the pan is below the last.
    c, r : ndarray, shape (T,)
        Exponent and largest-fragment ratio of each matrix.
    t, w : ndarray, shape (q,)
        Gauss-Legendre nodes and weights on [0, 1].
    out : ndarray, shape (T, n + 1, n + 1)
        Filled: ``out[k, i, j]`` the mass fraction of parent class ``j``'s fragments in
        class ``i`` (pan last).
    """
    n = edges.size - 1
    q = t.size
    cum = np.empty(n + 1)
    for k in range(c.size):
        m = out[k]
        m[:, :] = 0.0
        for j in range(n):
            hi = edges[j]
            ratio = edges[j + 1] / hi
            cum[:] = 0.0
            for a in range(q):
                dmax = r[k] * (hi * ratio ** t[a])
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
def _stage(feed, matrices, table, s, cut, lost_floor, mass, out):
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
