"""Size grid of the population-balance model: sieve classes plus a pan.

A grid is a descending array of class edges ``edges = [top, a_0, a_1, ..., a_{n-1}]``
(m): class ``i`` holds the particles retained on aperture ``a_i``, sizes in
``[a_i, edges[i])``; the pan (class ``n``) holds everything below ``a_{n-1}``.  The
``aperture`` coordinate of the results is ``[a_0, ..., a_{n-1}, 0]`` (descending, pan 0),
the convention of ``multiscale.sieves``.  A finer geometric grid *maps onto* a sieve
series when every sieve aperture is one of its edges (:meth:`SizeGrid.refine` builds such
a grid); :meth:`SizeGrid.sieve_map` then regroups exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pbm.errors import PBMError

#: Relative tolerance to match a sieve aperture with a grid edge.
EDGE_RTOL = 1e-9


def _as_descending_edges(edges, what: str) -> np.ndarray:
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or e.size < 2:
        raise PBMError(f"{what}: need at least two edges (top size and one aperture), got {e!r}")
    # the array methods: np.all / np.any cost more than the checks on a few edges
    if not np.isfinite(e).all() or (e <= 0).any():
        raise PBMError(f"{what}: edges must be finite and > 0 m (the pan is implicit), got {e!r}")
    if (e[1:] >= e[:-1]).any():  # np.diff(e) >= 0
        raise PBMError(f"{what}: edges must be strictly descending, got {e!r}")
    return e


@dataclass(frozen=True, eq=False)
class SizeGrid:
    """Size classes from the top size down to the finest aperture, plus a pan.

    Parameters
    ----------
    edges : array_like, shape (n + 1,)
        Strictly descending class edges (m): the top size, then the apertures.

    Notes
    -----
    Within a class the mass is taken as uniform in ``log d`` (the natural assumption on a
    geometric grid); the breakage matrix and the particle numbers integrate over it.
    """

    edges: np.ndarray

    def __post_init__(self) -> None:
        e = _as_descending_edges(self.edges, "SizeGrid")
        e.setflags(write=False)
        object.__setattr__(self, "edges", e)
        # the class diameters, computed once (the diagnosis reads them in every likelihood)
        d = np.concatenate([np.sqrt(e[:-1] * e[1:]), [0.5 * e[-1]]])
        d.setflags(write=False)
        object.__setattr__(self, "_diameters", d)

    # -- constructors ---------------------------------------------------------------
    @classmethod
    def sieves(cls, apertures, top: float | None = None) -> SizeGrid:
        """Grid of sieve classes.

        Parameters
        ----------
        apertures : array_like, shape (k,)
            Descending sieve apertures (m); a trailing 0 (the pan) is dropped.
        top : float, optional
            Top size (m), upper edge of the coarsest class.  Default: one series step above
            the coarsest sieve, ``a_0**2 / a_1`` (``sqrt(2) a_0`` on a sqrt(2) series).
        """
        a = np.asarray(apertures, dtype=float)
        if a.ndim != 1:
            raise PBMError(f"apertures must be 1-D, got shape {a.shape}")
        if a.size and a[-1] == 0:
            a = a[:-1]
        if a.size == 0:
            raise PBMError("need at least one sieve aperture > 0")
        if top is None:
            top = a[0] ** 2 / a[1] if a.size > 1 else 2.0 * a[0]
        return cls(np.concatenate([[float(top)], a]))

    @classmethod
    def geometric(cls, top: float, bottom: float, n_classes: int) -> SizeGrid:
        """Geometric grid of ``n_classes`` classes from ``top`` down to aperture ``bottom`` (m)."""
        if not (np.isfinite(top) and np.isfinite(bottom) and 0 < bottom < top):
            raise PBMError(f"geometric grid needs 0 < bottom < top, got {bottom}, {top}")
        if int(n_classes) != n_classes or n_classes < 1:
            raise PBMError(f"n_classes must be a positive integer, got {n_classes}")
        return cls(np.geomspace(top, bottom, int(n_classes) + 1))

    def refine(self, factor: int) -> SizeGrid:
        """Split every class into ``factor`` geometric sub-classes (maps onto this grid)."""
        if int(factor) != factor or factor < 1:
            raise PBMError(f"refine factor must be a positive integer, got {factor}")
        k = int(factor)
        t = np.arange(k) / k
        hi, lo = self.edges[:-1, None], self.edges[1:, None]
        inner = (hi * (lo / hi) ** t).ravel()
        return SizeGrid(np.concatenate([inner, self.edges[-1:]]))

    # -- geometry -------------------------------------------------------------------
    @property
    def n_classes(self) -> int:
        """Number of size classes, pan excluded."""
        return self.edges.size - 1

    @property
    def apertures(self) -> np.ndarray:
        """Lower edge of every class, pan included as 0 (m), shape (n + 1,), descending."""
        return np.concatenate([self.edges[1:], [0.0]])

    @property
    def upper(self) -> np.ndarray:
        """Upper edge of every class, pan included (m), shape (n + 1,)."""
        return self.edges.copy()

    @property
    def diameters(self) -> np.ndarray:
        """Representative diameter of every class (m), shape (n + 1,).

        Geometric mean of the class edges; for the pan, half the finest aperture (the pan
        never breaks, this value only labels it).
        """
        return self._diameters.copy()

    def mean_inverse_volume(self) -> np.ndarray:
        """Mass-weighted mean of ``1 / (pi d^3 / 6)`` in every class (m^-3), shape (n + 1,).

        With mass uniform in ``log d`` over ``[lo, hi]``:
        ``<d^-3> = (lo^-3 - hi^-3) / (3 ln(hi / lo))``.  Multiplied by a mass over the
        density it gives a particle number.  The pan gets ``nan`` (its sizes are unknown).
        """
        hi, lo = self.edges[:-1], self.edges[1:]
        inv_d3 = (lo**-3.0 - hi**-3.0) / (3.0 * np.log(hi / lo))
        return np.concatenate([6.0 / np.pi * inv_d3, [np.nan]])

    # -- mapping --------------------------------------------------------------------
    def bin(self, diameters, masses=None) -> np.ndarray:
        """Mass per class (pan last) of spheres: retained on the largest aperture <= d.

        Parameters
        ----------
        diameters : array_like, shape (p,)
            Sphere diameters (m), each <= the top size.
        masses : array_like, shape (p,), optional
            Masses (kg); default ``pi/6 d^3`` (volume, for a unit density).

        Returns
        -------
        ndarray, shape (n + 1,)
        """
        d = np.asarray(diameters, dtype=float).ravel()
        m = np.pi / 6 * d**3 if masses is None else np.asarray(masses, dtype=float).ravel()
        if m.shape != d.shape:
            raise PBMError(f"diameters and masses differ in shape: {d.shape} vs {m.shape}")
        if not (np.all(np.isfinite(d)) and np.all(d >= 0) and np.all(np.isfinite(m))):
            raise PBMError("diameters must be finite and >= 0, masses finite")
        if np.any(m < 0):
            raise PBMError("masses must be >= 0")
        if np.any(d > self.edges[0]):
            raise PBMError(
                f"a diameter {d.max()} m is above the grid's top size {self.edges[0]} m"
            )
        a = self.apertures  # descending, pan 0
        # number of apertures > d  ->  index of the largest aperture <= d
        idx = np.searchsorted(-a, -d, side="left")
        idx = np.minimum(idx, self.n_classes)
        return np.bincount(idx, weights=m, minlength=self.n_classes + 1)

    def sieve_map(self, apertures) -> np.ndarray:
        """0/1 matrix that regroups this grid's classes onto a sieve series.

        Parameters
        ----------
        apertures : array_like, shape (k,) or (k + 1,)
            Descending sieve apertures (m); a trailing 0 (pan) is optional.  Each aperture
            inside the grid's range must be one of the grid's edges.

        Returns
        -------
        ndarray, shape (k + 1, n + 1)
            ``M @ mass`` gives the mass on each sieve and in the pan.  Grid classes finer
            than the finest sieve go to the pan; classes above the coarsest sieve go to it.
        """
        a = np.asarray(apertures, dtype=float)
        if a.size and a[-1] == 0:
            a = a[:-1]
        if a.ndim != 1 or a.size == 0 or np.any(np.diff(a) >= 0) or np.any(a <= 0):
            raise PBMError(f"sieve apertures must be descending and > 0, got {a!r}")
        lower = self.apertures  # (n + 1,), lower edge of each class
        for ap in a:
            inside = self.edges[-1] * (1 - EDGE_RTOL) <= ap <= self.edges[0] * (1 + EDGE_RTOL)
            if inside and not np.any(np.abs(self.edges - ap) <= EDGE_RTOL * ap):
                raise PBMError(
                    f"sieve aperture {ap} m is not an edge of the grid: the grid does not map "
                    "onto these sieves (use SizeGrid.refine of the sieve grid)"
                )
        # class retained on the largest sieve aperture <= its lower edge (with tolerance)
        target = np.searchsorted(-a, -lower * (1 + EDGE_RTOL), side="left")
        target = np.minimum(target, a.size)
        out = np.zeros((a.size + 1, lower.size))
        out[target, np.arange(lower.size)] = 1.0
        return out
