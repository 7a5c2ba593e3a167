"""Breakage by impact: a sequence of impacts as stages, selection by the equivalent force.

Model
-----
Each stage is one impact of every particle on the target (speed ``v_j``, angle
``theta_j``). The selection object gives ``C(d; j | b)``: the probability that a particle
of size ``d`` born before impact ``b`` (untested) has broken by impact ``j >= b``
(:class:`ImpactSelectionFunction`; ``multiscale.comminution.equivalence.ImpactSelection``
computes it as the strength distribution at the Hertz equivalent force, with or without a
fatigue law). Particles keep their strength, so the population is kept in *cohorts* by
birth: the feed is cohort 0, the fragments of impact ``j`` cohort ``j + 1``. At impact
``j`` the survivors of cohort ``b`` break with the stage selection

    s = (C_j - C_{j-1}) / (1 - C_{j-1}),   C_{b-1} = 0,

the broken mass goes through the class-integrated breakage matrix (:mod:`pbm.matrix`,
columns sum to one, the pan a sink) and becomes cohort ``j + 1``. Total mass is kept to
rounding. Without fatigue and at one speed, a survivor never breaks again (its strength
exceeds the force it already withstood); fragments are new particles and may.

Within a class the mass is uniform in ``log d`` (as in :mod:`pbm.grid`); ``C`` is averaged
over ``points`` Gauss-Legendre nodes across each class, exact for a cohort that kept its
shape within the class.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pbm.compression import _stage_selection, _validate_feed
from pbm.errors import PBMError
from pbm.grid import SizeGrid
from pbm.matrix import breakage_matrix, gauss_legendre_unit, parent_sizes
from pbm.protocols import CumulativeBreakage

__all__ = ["Impact", "ImpactModel", "ImpactSelectionFunction", "impact"]


@runtime_checkable
class ImpactSelectionFunction(Protocol):
    """Cumulative selection of untested particles over a sequence of impacts.

    ``cumulative(diameter, speeds, angles)``: diameters (n,) m, speeds (k,) m/s, angles (k,)
    rad from the surface; returns (k, n) probabilities in [0, 1], non-decreasing along k.
    """

    def cumulative(self, diameter: np.ndarray, speeds: np.ndarray,
                   angles: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Impact:
    """Result of a sequence of impacts (arrays).

    Attributes
    ----------
    grid : SizeGrid
    speeds, angles : ndarray, shape (k,)     m/s and rad of each impact
    feed : ndarray, shape (n + 1,)           mass per class before the first impact (kg)
    mass : ndarray, shape (k, n + 1)         mass per class after each impact (kg)
    broken : ndarray, shape (k, n + 1)       mass broken out of each class at each impact
    """

    grid: SizeGrid
    speeds: np.ndarray
    angles: np.ndarray
    feed: np.ndarray
    mass: np.ndarray
    broken: np.ndarray

    def passing(self, sizes, stage: int = -1) -> np.ndarray:
        """Cumulative mass fraction passing ``sizes`` (m) after impact ``stage`` (-1 = last;
        use :attr:`feed` for before), linear in ``log d`` within a class."""
        m = self.mass[stage]
        return cumulative_passing(self.grid, m, sizes)

    def to_dataset(self):
        """xarray Dataset on (impact, aperture)."""
        import xarray as xr

        g = self.grid
        total = self.mass.sum(axis=1, keepdims=True)
        k = self.speeds.size
        return xr.Dataset(
            {"mass_retained": (("impact", "aperture"), self.mass,
                               {"units": "kg", "long_name": "mass per size class after impact"}),
             "mass_fraction": (("impact", "aperture"), self.mass / total,
                               {"units": "1", "long_name": "mass fraction per size class"}),
             "broken_mass": (("impact", "aperture"), self.broken,
                             {"units": "kg", "long_name": "mass broken out of each class"}),
             "feed_mass": ("aperture", self.feed,
                           {"units": "kg", "long_name": "mass per class before impact"}),
             "impact_speed": ("impact", self.speeds, {"units": "m s-1",
                                                      "long_name": "impact speed"}),
             "impact_angle": ("impact", self.angles, {"units": "rad", "long_name":
                                                      "impact angle from the surface"}),
             "upper_size": ("aperture", g.upper, {"units": "m", "long_name":
                                                  "upper edge of the size class"})},
            coords={"impact": ("impact", np.arange(1, k + 1), {"long_name": "impact number"}),
                    "aperture": ("aperture", g.apertures, {"units": "m", "long_name":
                                                           "lower class edge (0 = pan)"})},
            attrs={"model": "pbm.impact (cohorts by birth, equivalent-force selection)"})


def cumulative_passing(grid: SizeGrid, mass: np.ndarray, sizes) -> np.ndarray:
    """Cumulative mass fraction below ``sizes`` (m) of class masses ``mass`` (n + 1,), pan last.

    The mass is uniform in ``log d`` within each class, so the passing fraction is linear in
    ``log d`` between class edges. The pan has no sizes inside it: below the finest edge the
    value stays at the pan's fraction; above the top size it is 1.
    """
    m = np.asarray(mass, dtype=float)
    below_edge = np.cumsum(m[::-1])[::-1]  # below_edge[i] = mass below edges[i], (n + 1,)
    x = np.log(np.asarray(sizes, dtype=float))
    q = np.interp(x, np.log(grid.edges[::-1]), below_edge[::-1])
    return q / m.sum()


class ImpactModel:
    """A PBM of repeated impacts on one grid, one selection and one breakage function.

    Parameters
    ----------
    grid : SizeGrid
    selection : ImpactSelectionFunction
    breakage : CumulativeBreakage
        The same object the DEM samples fragments from.
    points : int
        Gauss-Legendre nodes in ``log d`` across a class for the selection.
    parent_points : int
        The same for the breakage matrix.
    """

    def __init__(self, grid: SizeGrid, selection: ImpactSelectionFunction,
                 breakage: CumulativeBreakage, *, points: int = 4, parent_points: int = 8
                 ) -> None:
        if not isinstance(grid, SizeGrid):
            raise PBMError("grid must be a pbm.grid.SizeGrid")
        if not isinstance(selection, ImpactSelectionFunction):
            raise PBMError("selection must have cumulative(diameter, speeds, angles)")
        if int(points) != points or points < 1:
            raise PBMError(f"points must be a positive integer, got {points}")
        self.grid, self.selection, self.breakage = grid, selection, breakage
        self.points = int(points)
        self.matrix = breakage_matrix(grid, breakage, parent_points)
        t, self._w = gauss_legendre_unit(self.points)
        self._nodes = parent_sizes(grid.edges, t).ravel()  # (n * q,)

    def table(self, speeds: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """``C[b, j, i]``: cohort ``b``'s class-averaged cumulative selection by impact ``j``
        (0 for ``j < b``), shape (k, k, n + 1), pan column 0."""
        k, n = speeds.size, self.grid.n_classes
        out = np.zeros((k, k, n + 1))
        for b in range(k):
            c = np.asarray(self.selection.cumulative(self._nodes, speeds[b:], angles[b:]),
                           dtype=float)
            if c.shape != (k - b, self._nodes.size) or not np.all(np.isfinite(c)):
                raise PBMError("selection.cumulative must return finite values, shape (k, n)")
            if np.any(c < -1e-12) or np.any(c > 1 + 1e-12) or np.any(np.diff(c, axis=0) < -1e-12):
                raise PBMError("selection.cumulative must lie in [0, 1], non-decreasing in k")
            # averaged over the Gauss nodes of each class: (k - b, n, q) @ (q,)
            out[b, b:, :n] = np.clip(c, 0.0, 1.0).reshape(k - b, n, -1) @ self._w
        return out

    def predict(self, feed, speeds, angles=np.pi / 2) -> Impact:
        """Mass per class after each impact of the sequence.

        Parameters
        ----------
        feed : array_like, shape (n + 1,)
            Mass per class before the first impact (kg), pan last.
        speeds : array_like, shape (k,)
            Impact speeds (m/s), k >= 1.
        angles : array_like, shape (k,) or scalar
            Impact angles (rad from the surface; pi/2 = normal).
        """
        f = _validate_feed(feed, self.grid)
        v = np.atleast_1d(np.asarray(speeds, dtype=float))
        a = np.broadcast_to(np.asarray(angles, dtype=float), v.shape).copy()
        if v.ndim != 1 or v.size < 1 or np.any(~np.isfinite(v)) or np.any(v < 0):
            raise PBMError("speeds must be a non-empty 1-D array of finite speeds >= 0 m/s")
        if np.any(~np.isfinite(a)) or np.any((a < 0) | (a > np.pi / 2 + 1e-12)):
            raise PBMError("angles must be in [0, pi/2] rad from the surface")
        table = self.table(v, a)
        mass, broken = _solve_cohorts(f, self.matrix, table)
        return Impact(self.grid, v, a, f, mass, broken)


def _solve_cohorts(feed: np.ndarray, b: np.ndarray, table: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Cohort solver (module docstring): feed (n + 1,), matrix (n + 1, n + 1), table
    (k, k, n + 1) -> mass and broken mass after each impact, both (k, n + 1)."""
    k, n1 = table.shape[0], feed.size
    mass, broken = np.empty((k, n1)), np.empty((k, n1))
    cohorts = [feed.copy()]
    for j in range(k):
        br = np.zeros(n1)
        for birth, m in enumerate(cohorts):
            prev = table[birth, j - 1] if j > birth else np.zeros(n1)
            b_c = _stage_selection(table[birth, j], prev) * m
            cohorts[birth] = m - b_c
            br += b_c
        cohorts.append(b @ br)
        mass[j] = np.sum(cohorts, axis=0)
        broken[j] = br
    return mass, broken


def impact(feed, grid: SizeGrid, selection: ImpactSelectionFunction,
           breakage: CumulativeBreakage, speeds, angles=np.pi / 2, **kw) -> Impact:
    """One call: ``ImpactModel(grid, selection, breakage, **kw).predict(feed, speeds, angles)``."""
    return ImpactModel(grid, selection, breakage, **kw).predict(feed, speeds, angles)
