"""Staged compression of a particle bed: selection with load memory, then breakage.

Model (one stage per point of the :class:`~pbm.stress.StressPath`)
------------------------------------------------------------------
``P(d, sigma)`` is the *cumulative* selection, the probability that a particle of size
``d`` never loaded before breaks when the bed stress rises to ``sigma`` (the selection
object: strength distribution met by the largest contact force on the particle).  Each
particle keeps its strength and its place in the force network (a quenched disorder), so
a particle that survived the running-maximum stress ``G`` breaks later only when the
stress exceeds ``G``; the fraction of a population broken by stage ``n`` is
``P(d, G_n)``, and the stage selection of the survivors is

    s_n = (P(d, G_n) - P(d, G_{n-1})) / (1 - P(d, G_{n-1})),   G_n = max(sigma_0..sigma_n)

(0 when the stress does not exceed the running maximum: no second break at the same
force).  Fragments are born untested: those produced in stage ``n`` are tested first in
stage ``n + 1`` against ``max(sigma_n, sigma_{n+1})`` with ``P_prev = 0`` (the staged
one-stage lag of fragments, which vanishes as the stages refine).

Exact scheme (pools by running maximum)
---------------------------------------
All mass whose running maximum is attained at the same stage ``k`` shares the same
future, so it is kept in one pool ``k`` instead of one cohort per birth stage (exact,
not an approximation).  At stage ``n``::

    broken = 0
    for every pool k with sigma_k < sigma_n:          # pools with a higher max: s = 0
        s = (T[n] - T[k]) / (1 - T[k]);  broken += s m_k;  move survivors to pool n
    fresh fragments: key = n if sigma_n > sigma_{n-1} else n - 1
        s = T[key];  broken += s m_fresh;  survivors join pool key
    fragments = B @ broken;  mass = mass - broken + fragments;  fresh = fragments

with ``T[k, i] = P(d_i, sigma_k)`` tabulated once (one vectorised call of the selection)
and ``B`` the class-integrated breakage matrix (columns sum to one, so the total mass is
kept to rounding).  A monotone path keeps a single pool: a loop of ``k`` stages with a
handful of length-``n`` vector operations and one ``(n+1) x (n+1)`` mat-vec each.
The loop runs compiled (:func:`pbm._kernels.staged`, numba options in :mod:`pbm._jit`;
imported at the first solve, so that building a model, as the diagnosis does for its
one-stage balance, imports no numba);
``_solve_reference`` is the same scheme in NumPy, kept as the readable reference that the
tests and ``studies/benchmarks/pbm_speed.py`` compare it with.

Without memory (``memory=False``, the crude fatigue option) every stage is an independent
load application: all mass, survivors included, breaks with ``s_n = T[n]``.  The result
then depends on the number of stages (each stage is one load cycle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pbm.errors import PBMError
from pbm.grid import SizeGrid
from pbm.matrix import breakage_matrix
from pbm.protocols import CumulativeBreakage, SelectionFunction, satisfies
from pbm.stress import StressPath

#: Tolerance on the selection table: values outside [0, 1] or decreasing with stress by
#: more than this are errors of the selection object, smaller ones are rounding.
TABLE_TOL = 1e-12


def selection_table(
    selection: SelectionFunction, diameters: np.ndarray, stress: np.ndarray
) -> np.ndarray:
    """Tabulate the cumulative selection ``T[k, i] = P(d_i, sigma_k)``, pan column 0.

    Parameters
    ----------
    selection : SelectionFunction
    diameters : ndarray, shape (n,)
        Representative class diameters (m), pan excluded.
    stress : ndarray, shape (k,)
        Bed stress of each stage (Pa).

    Returns
    -------
    ndarray, shape (k, n + 1)
        In [0, 1], non-decreasing in stress, 0 at zero stress; last column (pan) 0.
    """
    if not satisfies(selection, SelectionFunction):
        raise PBMError("selection must have probability(diameter, stress) (SelectionFunction)")
    d = np.asarray(diameters, dtype=float)
    sig = np.asarray(stress, dtype=float)
    p = np.asarray(selection.probability(d[None, :], sig[:, None]), dtype=float)
    if p.shape != (sig.size, d.size):
        p = np.broadcast_to(p, (sig.size, d.size))
    lo, hi = (float(p.min()), float(p.max())) if p.size else (0.0, 0.0)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # min/max carry any NaN or inf
        raise PBMError("selection.probability returned non-finite values")
    if lo < -TABLE_TOL or hi > 1 + TABLE_TOL:
        raise PBMError("selection.probability must lie in [0, 1]")
    out = np.empty((sig.size, d.size + 1))
    out[:, -1] = 0.0  # the pan
    p = np.clip(p, 0.0, 1.0, out=out[:, :-1])
    if np.any(p[sig == 0] > TABLE_TOL):
        raise PBMError("selection.probability must be 0 at zero bed stress")
    rising = sig.size < 2 or bool(np.all(sig[1:] >= sig[:-1]))
    q = p if rising else p[np.argsort(sig, kind="stable")]  # a rising path is its own order
    # exact test first (a boolean array, an eighth of the table's size); the tolerance only
    # when something decreases at all
    if np.any(q[1:] < q[:-1]) and np.any(np.diff(q, axis=0) < -TABLE_TOL):
        raise PBMError("selection.probability must be non-decreasing in stress")
    return out


def _stage_selection(t_now: np.ndarray, t_prev: np.ndarray) -> np.ndarray:
    """``(T_now - T_prev) / (1 - T_prev)`` in [0, 1]; 1 where everything had broken."""
    left = 1.0 - t_prev
    s = np.ones_like(t_now)
    np.divide(t_now - t_prev, left, out=s, where=left > 0)
    return np.clip(s, 0.0, 1.0, out=s)


def _kernel_matrix(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(B.T in C order, first)`` for :func:`pbm._kernels.staged`: ``first[j]`` bounds the
    rows above which column ``j`` of ``B`` is zero (the first non-zero row of each column,
    made non-decreasing by a suffix minimum so that it bounds every later column too)."""
    b_t = np.ascontiguousarray(b.T, dtype=float)
    first = np.minimum.accumulate(np.argmax(b_t != 0.0, axis=1)[::-1])[::-1]
    return b_t, first.astype(np.int64)


def _solve(
    feed: np.ndarray, b: np.ndarray, table: np.ndarray, stress: np.ndarray, memory: bool,
    kernel_matrix: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Staged solver over plain arrays: the compiled :func:`pbm._kernels.staged`.

    The same scheme, arguments and returns as :func:`_solve_reference`, to rounding: only
    the mat-vec ``B @ broken`` sums in another order (see :mod:`pbm._kernels`).
    ``kernel_matrix`` is :func:`_kernel_matrix` of ``b`` when the caller keeps it.
    """
    from pbm._kernels import staged

    n_stages, n1 = table.shape
    mass = np.empty((n_stages, n1))
    broken = np.empty((n_stages, n1))
    b_t, first = _kernel_matrix(b) if kernel_matrix is None else kernel_matrix
    feed = np.ascontiguousarray(feed, dtype=float)
    n_pools = n_stages if memory else 0
    staged(feed, b_t, first, np.ascontiguousarray(table, dtype=float),
           np.ascontiguousarray(stress, dtype=float), bool(memory), mass, broken,
           feed.copy(), feed.copy(), np.empty(n1), np.empty(n1), np.empty(n1),
           np.empty((n_pools, n1)), np.zeros(n_stages, dtype=np.bool_),
           np.empty(n_stages, dtype=np.int64), np.empty(n_stages, dtype=np.int64),
           np.empty(n_pools, dtype=np.int64))
    return mass, broken


def _solve_reference(
    feed: np.ndarray, b: np.ndarray, table: np.ndarray, stress: np.ndarray, memory: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Staged solver in NumPy, one stage at a time (the scheme of the module docstring).

    The readable reference of :func:`_solve` (tests compare the two; the benchmark
    ``studies/benchmarks/pbm_speed.py`` times both).

    Parameters
    ----------
    feed : (n + 1,) mass per class;  b : (n + 1, n + 1) breakage matrix;
    table : (k, n + 1) cumulative selection;  stress : (k,) bed stress.

    Returns
    -------
    mass : (k, n + 1) mass per class after each stage
    broken : (k, n + 1) mass broken out of each class in each stage
    """
    n_stages, n1 = table.shape
    mass = np.empty((n_stages, n1))
    broken = np.empty((n_stages, n1))
    total = feed.copy()
    fresh = feed.copy()
    pools: dict[int, np.ndarray] = {}
    for n in range(n_stages):
        t_now = table[n]
        if memory:
            sig = stress[n]
            br = np.zeros(n1)
            merged = None
            for k in [k for k in pools if stress[k] < sig]:
                m = pools.pop(k)
                b_k = _stage_selection(t_now, table[k]) * m
                br += b_k
                merged = m - b_k if merged is None else merged + (m - b_k)
            key = n if (n == 0 or sig > stress[n - 1]) else n - 1
            b_f = table[key] * fresh
            br += b_f
            surv = fresh - b_f
            if merged is not None:
                pools[n] = merged
            pools[key] = pools[key] + surv if key in pools else surv
        else:
            br = t_now * total
        fragments = b @ br
        total = (total - br) + fragments
        fresh = fragments
        mass[n] = total
        broken[n] = br
    return mass, broken


def _validate_feed(feed, grid: SizeGrid) -> np.ndarray:
    f = np.asarray(feed, dtype=float)
    n1 = grid.n_classes + 1
    if f.shape != (n1,):
        raise PBMError(f"feed must give the mass of each of the {n1} classes (pan last), "
                       f"got shape {f.shape}")
    if not np.all(np.isfinite(f)) or np.any(f < 0) or f.sum() <= 0:
        raise PBMError("feed masses must be finite, >= 0 and not all zero")
    return f


@dataclass(frozen=True, eq=False)
class Compression:
    """Result of a staged compression (arrays; :meth:`to_dataset` for xarray).

    Attributes
    ----------
    grid : SizeGrid
    path : StressPath
    feed : ndarray, shape (n + 1,)          mass per class before loading (kg)
    mass : ndarray, shape (k, n + 1)        mass per class after each stage (kg)
    broken : ndarray, shape (k, n + 1)      mass broken out of each class in each stage (kg)
    selection : ndarray, shape (k, n + 1)   cumulative selection table T[k, i]
    memory : bool
    parent_points : int
    """

    grid: SizeGrid
    path: StressPath
    feed: np.ndarray
    mass: np.ndarray
    broken: np.ndarray
    selection: np.ndarray
    memory: bool
    parent_points: int

    def to_dataset(self, density: float | None = None):
        """xarray Dataset on (displacement, aperture); see :func:`pbm.results.to_dataset`."""
        from pbm.results import to_dataset

        return to_dataset(self, density=density)


class CompressionModel:
    """A PBM of bed compression on one grid with one selection and breakage function.

    Parameters
    ----------
    grid : SizeGrid
    selection : SelectionFunction
        Cumulative selection ``probability(diameter, stress)``.
    breakage : CumulativeBreakage
        ``cumulative(x)`` and ``dmax_ratio`` (the same object the DEM samples fragments from).
    memory : bool
        Survivors remember the highest load they have seen (default).  ``False``: every
        stage is an independent load application (fatigue-like, stage-count dependent).
    parent_points : int
        Gauss-Legendre points across a parent class for the breakage matrix.

    Attributes
    ----------
    matrix : ndarray, shape (n + 1, n + 1)   the breakage matrix (computed once, read-only)
    """

    def __init__(
        self,
        grid: SizeGrid,
        selection: SelectionFunction,
        breakage: CumulativeBreakage,
        *,
        memory: bool = True,
        parent_points: int = 8,
    ) -> None:
        if not isinstance(grid, SizeGrid):
            raise PBMError("grid must be a pbm.grid.SizeGrid")
        if not satisfies(selection, SelectionFunction):
            raise PBMError("selection must have probability(diameter, stress)")
        self.grid = grid
        self.selection = selection
        self.breakage = breakage
        self.memory = bool(memory)
        self.parent_points = int(parent_points)
        self.matrix = breakage_matrix(grid, breakage, parent_points)
        self.matrix.setflags(write=False)  # the kernel's copy must not go stale
        #: (matrix, B.T, first) of :func:`_kernel_matrix`, prepared at the first predict
        self._kernel_matrix: tuple | None = None

    def table(self, path: StressPath) -> np.ndarray:
        """Cumulative selection table ``(k, n + 1)`` for the stages of ``path``."""
        return selection_table(self.selection, self.grid.diameters[:-1], path.stress)

    def predict(self, feed, path: StressPath, table: np.ndarray | None = None) -> Compression:
        """Sieve analysis after each stage of ``path``.

        Parameters
        ----------
        feed : array_like, shape (n + 1,)
            Mass per class before loading (kg), pan last.
        path : StressPath
        table : ndarray, shape (k, n + 1), optional
            A selection table from :meth:`table` for this path, to reuse.
        """
        f = _validate_feed(feed, self.grid)
        if not isinstance(path, StressPath):
            raise PBMError("path must be a pbm.stress.StressPath")
        t = self.table(path) if table is None else np.asarray(table, dtype=float)
        if t.shape != (path.n_stages, self.grid.n_classes + 1):
            raise PBMError(f"selection table has shape {t.shape}, expected "
                           f"{(path.n_stages, self.grid.n_classes + 1)}")
        if self._kernel_matrix is None or self._kernel_matrix[0] is not self.matrix:
            # the first predict, or the matrix was replaced: prepare it (again)
            self._kernel_matrix = (self.matrix, *_kernel_matrix(self.matrix))
        mass, broken = _solve(f, self.matrix, t, path.stress, self.memory,
                              self._kernel_matrix[1:])
        return Compression(self.grid, path, f, mass, broken, t, self.memory, self.parent_points)


def compress(
    feed,
    grid: SizeGrid,
    selection: SelectionFunction,
    breakage: CumulativeBreakage,
    path: StressPath,
    *,
    memory: bool = True,
    parent_points: int = 8,
) -> Compression:
    """One-call staged compression: ``CompressionModel(...).predict(feed, path)``."""
    model = CompressionModel(
        grid, selection, breakage, memory=memory, parent_points=parent_points
    )
    return model.predict(feed, path)
