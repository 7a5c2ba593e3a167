"""Bed stress along the platen path: from a platen force, a recorded curve or a law.

The PBM is staged over platen displacement; each stage carries the bed stress
``sigma = F / A`` (Pa) on the platen of area ``A``.  Three sources:

* a DEM run's platen force or a recorded bed compression curve
  (:meth:`StressPath.from_force`, optionally resampled onto a number of stages);
* a bed compressibility law (:meth:`StressPath.from_law`), e.g. :class:`PowerLawBed`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pbm.errors import PBMError
from pbm.protocols import BedCompressibility, satisfies


def _vector(values, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise PBMError(f"{what} must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise PBMError(f"{what} must be finite")
    return v


@dataclass(frozen=True, eq=False)
class StressPath:
    """Bed stress at each stage of a compression.

    Parameters
    ----------
    displacement : array_like, shape (k,)
        Platen displacement of each stage (m).  Need not be monotone (load cycles).
    stress : array_like, shape (k,)
        Bed stress at that stage (Pa), >= 0.  May decrease (unloading); the load memory
        of the PBM sees only its running maximum.
    """

    displacement: np.ndarray
    stress: np.ndarray

    def __post_init__(self) -> None:
        s = _vector(self.displacement, "displacement")
        p = _vector(self.stress, "stress")
        if s.shape != p.shape:
            raise PBMError(f"displacement and stress differ in shape: {s.shape} vs {p.shape}")
        if np.any(p < 0):
            raise PBMError("bed stress must be >= 0 Pa")
        s.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "displacement", s)
        object.__setattr__(self, "stress", p)

    @property
    def n_stages(self) -> int:
        return self.stress.size

    @classmethod
    def from_force(
        cls, displacement, force, area: float, n_stages: int | None = None
    ) -> StressPath:
        """Stress from a platen force (DEM run or recorded bed curve), ``sigma = F / A``.

        Parameters
        ----------
        displacement, force : array_like, shape (k,)
            Platen displacement (m) and force (N).  Negative forces (noise) clip to 0.
        area : float
            Platen (die) area (m^2).
        n_stages : int, optional
            Resample onto this many equally spaced displacements from the first to the
            last (linear interpolation; needs a non-decreasing displacement).
        """
        s = _vector(displacement, "displacement")
        f = _vector(force, "force")
        if s.shape != f.shape:
            raise PBMError(f"displacement and force differ in shape: {s.shape} vs {f.shape}")
        if not (np.isfinite(area) and area > 0):
            raise PBMError(f"platen area must be > 0 m^2, got {area}")
        f = np.maximum(f, 0.0)
        if n_stages is not None:
            if np.any(np.diff(s) < 0):
                raise PBMError("resampling needs a non-decreasing displacement")
            if int(n_stages) != n_stages or n_stages < 1:
                raise PBMError(f"n_stages must be a positive integer, got {n_stages}")
            grid = np.linspace(s[0], s[-1], int(n_stages))
            f = np.interp(grid, s, f)
            s = grid
        return cls(s, f / area)

    @classmethod
    def from_law(cls, law: BedCompressibility, displacement) -> StressPath:
        """Stress from a bed compressibility law at the given displacements (m)."""
        s = _vector(displacement, "displacement")
        if not satisfies(law, BedCompressibility):
            raise PBMError("law must have stress(displacement) (BedCompressibility)")
        return cls(s, np.asarray(law.stress(s), dtype=float))


@dataclass(frozen=True)
class PowerLawBed:
    """Power-law bed compressibility, ``sigma = modulus * (s / height)^exponent``.

    A one-dimensional confined compression law on the engineering strain ``s / height``
    of a bed of initial height ``height``: ``exponent = 1.5`` is a Hertzian (elastic
    sphere) bed, larger exponents a stiffening, crushing bed.

    Parameters
    ----------
    modulus : float
        Stress at unit strain (Pa), > 0.
    exponent : float
        > 0.
    height : float
        Initial bed height (m), > 0.
    """

    modulus: float
    exponent: float
    height: float

    def __post_init__(self) -> None:
        for name in ("modulus", "exponent", "height"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise PBMError(f"PowerLawBed.{name} must be finite and > 0, got {v}")

    def stress(self, displacement) -> np.ndarray:
        """Bed stress (Pa) at platen displacement (m, clipped to >= 0)."""
        s = np.maximum(np.asarray(displacement, dtype=float), 0.0)
        return self.modulus * (s / self.height) ** self.exponent

    @classmethod
    def fit(cls, displacement, stress, height: float) -> PowerLawBed:
        """Least squares on ``log sigma = log K + n log(s / H)`` over the loaded points."""
        s = _vector(displacement, "displacement")
        p = _vector(stress, "stress")
        if s.shape != p.shape:
            raise PBMError("displacement and stress differ in shape")
        keep = (s > 0) & (p > 0)
        if np.count_nonzero(keep) < 2 or np.ptp(s[keep]) == 0:
            raise PBMError("need at least two loaded points at different displacements to fit")
        slope, intercept = np.polyfit(np.log(s[keep] / height), np.log(p[keep]), 1)
        if slope <= 0:
            raise PBMError(f"fitted exponent {slope} is not > 0: stress does not rise")
        return cls(float(np.exp(intercept)), float(slope), float(height))
