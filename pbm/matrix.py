"""Breakage matrix on a size grid from the cumulative breakage function B (paper Eq 4).

Entry ``b[i, j]`` is the mass fraction of the fragments of a parent in class ``j`` that
falls into class ``i``.  It is integrated over both classes, not taken from point values:

* over the receiving class, as a difference of the cumulative function at its edges,
  ``B(hi_i / d_max) - B(lo_i / d_max)`` with ``d_max = dmax_ratio * d_p`` (Kalman et al.
  2009; B is the cumulative mass fraction below ``x = d_f / d_max``, clipped to [0, 1]);
* over the parent class, averaging over parent sizes ``d_p`` uniform in ``log d`` across
  ``[lo_j, hi_j)`` with Gauss-Legendre points.

Every column sums to one *for any grid*: the mass below the finest aperture goes to the
pan, and the pan entry is computed as the residual ``1 - sum(other entries)``, so the
column sum is one to rounding.  Since ``d_max <= d_p``, fragments never land in a coarser
class (the matrix is lower triangular, coarse to fine).  The pan is a sink: column ``n``
is the unit vector of the pan.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from pbm.errors import PBMError
from pbm.grid import SizeGrid
from pbm.protocols import CumulativeBreakage, satisfies

#: Tolerance on a decrease of B between class edges before it counts as non-monotone.
MONOTONE_TOL = 1e-12


@functools.lru_cache(maxsize=32)
def _gauss_legendre_unit(n: int) -> tuple[np.ndarray, np.ndarray]:
    t, w = np.polynomial.legendre.leggauss(n)
    t, w = 0.5 * (t + 1.0), 0.5 * w
    t.flags.writeable = False
    w.flags.writeable = False
    return t, w


def gauss_legendre_unit(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1] (cached: numpy recomputes them per call)."""
    return _gauss_legendre_unit(int(n))


def parent_sizes(edges: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Parent sizes at the nodes ``t`` (q,) on [0, 1] in ``log d`` across each class of the
    descending ``edges`` (n + 1,): ``d[j, a] = hi_j (lo_j / hi_j)^t_a``, shape (n, q).

    One numpy expression for every class integration (:func:`breakage_matrix`,
    :class:`pbm.impact.ImpactModel`, the diagnosis's compiled matrices): a power from
    another library can differ by an ulp, and ``B = x^c`` turns one ulp of ``d`` into ~c.
    """
    hi, lo = edges[:-1, None], edges[1:, None]
    return hi * (lo / hi) ** t[None, :]


#: Values of ``B`` evaluated per block of parent classes (160 kB of float64): the blocks stay
#: in the cache and the allocator reuses their memory from block to block and call to call,
#: where the whole (n, q, n + 1) array (650 kB for 100 classes and 8 points, three of them at
#: once) came back from the system, page by page, at every build.
_BLOCK_VALUES = 20_000


def _class_averaged_cumulative(
    breakage: CumulativeBreakage, edges: np.ndarray, dmax: np.ndarray, w: np.ndarray,
    block_values: int = _BLOCK_VALUES,
) -> np.ndarray:
    """``sum_q w_q B(min(edge_e / dmax[j, q], 1))``, shape (n, n + 1), block by block of ``j``.

    Parameters
    ----------
    edges : (n + 1,) class edges;  dmax : (n, q) largest fragment at each parent point;
    w : (q,) Gauss-Legendre weights;  block_values : values of ``B`` per block (>= 1 parent).

    Each entry is the same sum of the same products whatever the blocks (the tests compare
    block sizes bit for bit).
    """
    n, q = dmax.shape
    out = np.empty((n, edges.size))
    step = max(1, int(block_values) // (q * edges.size))
    for j in range(0, n, step):
        x = np.divide(edges[None, None, :], dmax[j:j + step, :, None])  # > 0: clip to 1 only
        np.minimum(x, 1.0, out=x)
        cum = np.asarray(breakage.cumulative(x), dtype=float)
        if cum.shape != x.shape or not np.isfinite(cum).all():
            raise PBMError("breakage.cumulative(x) must return finite values of the shape of x")
        np.einsum("jqe,q->je", cum, w, out=out[j:j + step])  # averaged over the parent class
    return out


def breakage_matrix(
    grid: SizeGrid, breakage: CumulativeBreakage, parent_points: int = 8
) -> np.ndarray:
    """Class-integrated breakage matrix, columns summing to one.

    Parameters
    ----------
    grid : SizeGrid
        ``n`` classes plus the pan.
    breakage : CumulativeBreakage
        ``cumulative(x)`` (Eq 4, ``x = d_f / d_max``) and ``dmax_ratio`` in (0, 1].
    parent_points : int
        Gauss-Legendre points in ``log d_p`` across each parent class (1 = the class's
        geometric-mean size only).

    Returns
    -------
    ndarray, shape (n + 1, n + 1)
        ``b[i, j]``: mass fraction of the fragments of class ``j`` landing in class ``i``
        (pan last).  Lower triangular, non-negative, ``b.sum(axis=0) == 1`` to rounding.
    """
    if not satisfies(breakage, CumulativeBreakage):
        raise PBMError("breakage must have cumulative(x) and dmax_ratio (CumulativeBreakage)")
    r = float(breakage.dmax_ratio)
    if not (np.isfinite(r) and 0 < r <= 1):
        raise PBMError(f"dmax_ratio = d_max/d_p must be in (0, 1], got {r}")
    if int(parent_points) != parent_points or parent_points < 1:
        raise PBMError(f"parent_points must be a positive integer, got {parent_points}")
    n = grid.n_classes
    edges = grid.edges  # (n + 1,)
    # Gauss-Legendre nodes on [0, 1] in log d_p across each parent class
    t, w = gauss_legendre_unit(int(parent_points))
    dmax = r * parent_sizes(edges, t)  # (n, q)
    cum = _class_averaged_cumulative(breakage, edges, dmax, w)
    ends = np.asarray(breakage.cumulative(np.array([0.0, 1.0])), dtype=float)
    if abs(ends[0]) > 1e-9 or abs(ends[1] - 1.0) > 1e-9:
        raise PBMError(f"breakage.cumulative must be 0 at x = 0 and 1 at x = 1, got {ends}")
    frac = cum[:, :-1] - cum[:, 1:]  # (parent j, receiving class i < n)
    if (frac < -MONOTONE_TOL).any():
        raise PBMError("breakage.cumulative(x) must be non-decreasing in x")
    frac = np.maximum(frac, 0.0)
    b = np.zeros((n + 1, n + 1))
    b[:n, :n] = frac.T
    # residual to the pan, from the exactly rounded sum of the column: the column's exact sum
    # is one to half an ulp of each of the two roundings (a pairwise sum would leave a few ulps)
    b[n, :n] = [1.0 - math.fsum(col) for col in frac.tolist()]  # frac[j] = column j
    if (b[n, :n] < -MONOTONE_TOL).any():
        raise PBMError("breakage.cumulative must not exceed 1")
    b[n, :n] = np.maximum(b[n, :n], 0.0)
    b[n, n] = 1.0
    return b
