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
from dem.contact import _normal_force, _rolling_torque, _tangential_force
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
def _wall_forces(n, x, v, w, f, tq, radius, pw_c, max_fn, sum_fn, n_fn,
                 wall_kind, wall_geom, wall_vel, wall_h, wall_force, consts, hist_dt,
                 overlap_frac, err):
    """Add particle-wall contact forces to f, tq; set wall_force (W, 3) (force ON each wall).

    pw_c (n, 4): per-particle wall constants kn_c, cn_c, kt_c, ct_c (R* = r, m* = m).
    wall_h (n*W, 3): shear history, row i*W + k. Returns status 0, 3 (escaped), 4 (overlap).
    """
    nw = wall_kind.shape[0]
    mu = consts[1, 4]
    for k in range(nw):
        wall_force[k, 0] = 0.0
        wall_force[k, 1] = 0.0
        wall_force[k, 2] = 0.0
    status = 0
    for i in range(n):
        ri = radius[i]
        for k in range(nw):
            row = i * nw + k
            if wall_kind[k] == PLANE:
                e0 = wall_geom[k, 3]
                e1 = wall_geom[k, 4]
                e2 = wall_geom[k, 5]
                dist = ((x[i, 0] - wall_geom[k, 0]) * e0 + (x[i, 1] - wall_geom[k, 1]) * e1
                        + (x[i, 2] - wall_geom[k, 2]) * e2)
                delta = ri - dist
            else:
                px = x[i, 0] - wall_geom[k, 0]
                py = x[i, 1] - wall_geom[k, 1]
                rho2 = px * px + py * py
                lim = wall_geom[k, 6] - ri
                if lim > 0.0 and rho2 < lim * lim:  # cheap rejection without a square root
                    delta = -1.0
                    e0 = 0.0
                    e1 = 0.0
                    e2 = 0.0
                else:
                    rho = math.sqrt(rho2)
                    delta = rho + ri - wall_geom[k, 6]
                    if rho > 0.0:
                        e0 = -px / rho
                        e1 = -py / rho
                    else:
                        e0 = 1.0
                        e1 = 0.0
                    e2 = 0.0
            if delta <= 0.0:
                wall_h[row, 0] = 0.0
                wall_h[row, 1] = 0.0
                wall_h[row, 2] = 0.0
                continue
            if delta > ri:
                err[0] = i
                return 3
            if delta > overlap_frac * ri:
                err[0] = i
                status = 4
            vr0 = v[i, 0] - wall_vel[k, 0]
            vr1 = v[i, 1] - wall_vel[k, 1]
            vr2 = v[i, 2] - wall_vel[k, 2]
            vn = vr0 * e0 + vr1 * e1 + vr2 * e2
            fn, sd, q = _normal_force(delta, vn, pw_c[i, 0], pw_c[i, 1])
            # tangential velocity at the contact point: vr - vn e - r w x e
            wx = ri * w[i, 0]
            wy = ri * w[i, 1]
            wz = ri * w[i, 2]
            vt0 = vr0 - vn * e0 - (wy * e2 - wz * e1)
            vt1 = vr1 - vn * e1 - (wz * e0 - wx * e2)
            vt2 = vr2 - vn * e2 - (wx * e1 - wy * e0)
            ft0, ft1, ft2 = _tangential_force(wall_h, row, vt0, vt1, vt2, e0, e1, e2, sd, q,
                                              pw_c[i, 2], pw_c[i, 3], mu * abs(fn), hist_dt)
            fx = fn * e0 + ft0
            fy = fn * e1 + ft1
            fz = fn * e2 + ft2
            f[i, 0] += fx
            f[i, 1] += fy
            f[i, 2] += fz
            tq[i, 0] -= ri * (e1 * ft2 - e2 * ft1)
            tq[i, 1] -= ri * (e2 * ft0 - e0 * ft2)
            tq[i, 2] -= ri * (e0 * ft1 - e1 * ft0)
            if consts[1, 5] > 0.0:
                m0, m1, m2 = _rolling_torque(w[i, 0], w[i, 1], w[i, 2], fn, ri, consts[1, 5])
                tq[i, 0] += m0
                tq[i, 1] += m1
                tq[i, 2] += m2
            wall_force[k, 0] -= fx
            wall_force[k, 1] -= fy
            wall_force[k, 2] -= fz
            if fn > 0.0:
                if fn > max_fn[i]:
                    max_fn[i] = fn
                sum_fn[i] += fn
                n_fn[i] += 1
    return status
