"""Walls: infinite planes (fixed or moving with a prescribed velocity, e.g. the platen) and the
inside of a vertical cylinder. Each wall is a row of small arrays the kernel reads; the kernel
records the force each wall receives from the particles at every step.

Particle-wall contact uses the same sub-models as particle-particle contact with R* = r and
m* = m (Eq 9 of the paper) and the wall's elastic constants; a cylinder is treated as locally
flat (as LIGGGHTS's ``primitive zcylinder``), i.e. its curvature does not enter R*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dem._jit import njit
from dem.errors import DemInputError

PLANE = 0
CYLINDER = 1
WALL_GEOM_COLUMNS = 8  # point (3), unit normal / axis (3), radius, unused


@dataclass
class Plane:
    """An infinite plane through ``point`` whose unit ``normal`` points into the particle side.

    ``velocity`` (m/s) moves the plane rigidly (a platen); it can be changed between kernel calls.
    """

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "plane"


@dataclass
class Cylinder:
    """The inside of a vertical cylinder (axis parallel to z through (x0, y0)), infinite in z."""

    radius: float
    center: tuple[float, float] = (0.0, 0.0)
    name: str = "cylinder"


def platen(z: float, speed: float, name: str = "platen") -> Plane:
    """A horizontal platen at height ``z`` facing down, moving down at ``speed`` (m/s, >= 0)."""
    return Plane((0.0, 0.0, z), (0.0, 0.0, -1.0), (0.0, 0.0, -speed), name)


def floor(z: float = 0.0, name: str = "base") -> Plane:
    """A fixed horizontal plane at height ``z`` facing up."""
    return Plane((0.0, 0.0, z), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), name)


def pack_walls(walls) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Walls -> (kind int64 (W,), geometry float64 (W, 8), velocity float64 (W, 3))."""
    nw = len(walls)
    kind = np.zeros(nw, dtype=np.int64)
    geom = np.zeros((max(nw, 1), WALL_GEOM_COLUMNS))[:nw].copy()
    vel = np.zeros((nw, 3))
    for k, w in enumerate(walls):
        if isinstance(w, Plane):
            nrm = np.asarray(w.normal, dtype=float)
            length = float(np.linalg.norm(nrm))
            if not math.isfinite(length) or length == 0.0:
                raise DemInputError(f"wall {w.name!r}: normal must be a non-zero vector")
            kind[k] = PLANE
            geom[k, 0:3] = w.point
            geom[k, 3:6] = nrm / length
            vel[k] = w.velocity
        elif isinstance(w, Cylinder):
            if not w.radius > 0:
                raise DemInputError(f"wall {w.name!r}: radius must be > 0")
            kind[k] = CYLINDER
            geom[k, 0:2] = w.center
            geom[k, 5] = 1.0
            geom[k, 6] = w.radius
        else:
            raise DemInputError(f"unknown wall type {type(w).__name__}")
    return kind, geom, vel


@njit
def _wall_gap(kind, g0, g1, g2, g3, g4, g5, g6, x0, x1, x2, ri):
    """Overlap of a sphere (centre x, radius ri) with a wall, and the wall's unit normal
    towards the sphere. ``g`` is the wall's geometry row (point, normal or axis, radius).
    Returns (delta, e0, e1, e2); delta <= 0 when apart (e then unused). Scalars only: a
    helper with array arguments in the contact loops costs reference counting per call.
    """
    if kind == PLANE:
        dist = (x0 - g0) * g3 + (x1 - g1) * g4 + (x2 - g2) * g5
        return ri - dist, g3, g4, g5
    px = x0 - g0
    py = x1 - g1
    rho2 = px * px + py * py
    lim = g6 - ri
    if lim > 0.0 and rho2 < lim * lim:  # cheap rejection without a square root
        return -1.0, 0.0, 0.0, 0.0
    rho = math.sqrt(rho2)
    if rho > 0.0:
        return rho + ri - g6, -px / rho, -py / rho, 0.0
    return rho + ri - g6, 1.0, 0.0, 0.0
