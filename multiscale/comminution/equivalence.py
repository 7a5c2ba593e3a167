"""Equivalence function: an impact converted to the force the strength distribution is defined on.

Kalman et al. (2009) name five comminution functions; the *equivalence* function maps a
loading event of one kind onto the variable of another so that one strength distribution
serves both. BGU-DEM used it to simulate breakage by impact (Brosh, Kalman & Levy 2011,
2014); the paper we started from (Singh et al., DEM set-up) replaced it by the contact force
itself for compression. Here it converts an impact of a sphere on a flat target into the
peak force of the elastic (Hertz) collision and back.

Hertz impact of a sphere on a half-space (Johnson 1985, *Contact Mechanics*, section 11.4)
-------------------------------------------------------------------------------------------
A sphere of diameter ``d`` (radius ``R = d/2``), density ``rho`` and mass
``m = pi/6 rho d^3`` meets a rigid-backed flat target (``R* = R``, ``m* = m``) with a normal
speed ``v_n``. With ``1/E* = (1 - nu_p^2)/E_p + (1 - nu_t^2)/E_t``:

* maximum overlap        ``delta = (15 m v_n^2 / (16 E* R^(1/2)))^(2/5)``
* peak (equivalent) force ``F = 4/3 E* R^(1/2) delta^(3/2)``
  ``= 4/3 E*^(2/5) R^(1/5) (15/16 m v_n^2)^(3/5)``, i.e. ``F ~ rho^(3/5) E*^(2/5) d^2 v^(6/5)``
* contact duration        ``t_c = 2.9432 delta / v_n``

The inverse (:meth:`Equivalence.speed`) is ``v_n = (16 E* R^(1/2) / (15 m))^(1/2)
delta^(5/4)`` with ``delta = (3 F / (4 E* R^(1/2)))^(2/3)``. The collision is elastic: a DEM
contact with damping (restitution ``e < 1``) peaks lower than ``F`` (about 8 % lower at
``e = 0.5`` with the damping of :mod:`dem.contact`); :func:`dem.impact.impact` reports the
ratio of its peak contact force to this ``F``.

Impact angle and the tangential component
-----------------------------------------
The angle ``theta`` is measured from the target surface (90 degrees = normal impact), so
``v_n = v sin(theta)`` and ``v_t = v cos(theta)``. Hertz theory loads the particle through
``v_n`` only. The tangential component is kept as a documented option: the force is
computed from an effective normal speed ``v_eff = (v_n^2 + kappa v_t^2)^(1/2)`` with
``kappa = tangential_weight`` in [0, 1]. ``kappa = 0`` (default) is the pure Hertz normal
impact; ``kappa = 1`` makes the speed magnitude count whatever the angle. Oblique-impact
tests (e.g. ``shared/real/stuttgart_impact``) break more at a grazing angle than the normal
component alone explains (165 m/s at 20 degrees, ``v_n = 56`` m/s, breaks more than 103 m/s
at 30 degrees, ``v_n = 52`` m/s); :func:`multiscale.impact.fit_impact` can fit ``kappa``.

Selection in impact
-------------------
:class:`ImpactSelection` joins a strength distribution (and optionally a fatigue law) to an
equivalence: ``S(v, theta, d) = P(F(v, theta, d); d)``, and for a sequence of impacts the
cumulative probability that a particle has broken by impact ``k`` (with fatigue, damage
accumulates between impacts: :meth:`ImpactSelection.cumulative`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from multiscale.errors import MultiscaleError

__all__ = ["DEFAULT_PARTICLE", "Equivalence", "ImpactSelection", "TARGETS"]

#: Hertz's constant of the contact duration, t_c = HERTZ_DURATION delta_max / v_n.
HERTZ_DURATION = 2.9432

#: Elastic constants (E Pa, nu) of common targets. Stainless steel: AISI 304, 193 GPa, 0.29.
TARGETS = {"stainless_steel": (193.0e9, 0.29), "steel": (200.0e9, 0.30),
           "alumina": (370.0e9, 0.22), "glass": (63.0e9, 0.23)}

#: Assumed particle when the recordings do not give one: soda-lime glass (E Pa, nu, rho).
DEFAULT_PARTICLE = (63.0e9, 0.23, 2500.0)


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise MultiscaleError(f"{name} must be finite and > 0, got {value}")
    return value


@dataclass(frozen=True)
class Equivalence:
    """Impact speed <-> equivalent (peak Hertz) force of a sphere on a flat target.

    Parameters
    ----------
    particle_modulus : float
        Young's modulus of the particle ``E_p`` (Pa).
    particle_poisson : float
        Poisson's ratio of the particle, in [0, 0.5).
    particle_density : float
        ``rho`` (kg/m^3).
    target_modulus, target_poisson : float
        The target's ``E_t`` (Pa) and ``nu_t``; default stainless steel (:data:`TARGETS`).
    tangential_weight : float
        ``kappa`` in [0, 1]: weight of the tangential speed in the effective normal speed
        (module docstring); 0 = pure normal (Hertz) impact.
    """

    particle_modulus: float
    particle_poisson: float
    particle_density: float
    target_modulus: float = TARGETS["stainless_steel"][0]
    target_poisson: float = TARGETS["stainless_steel"][1]
    tangential_weight: float = 0.0

    def __post_init__(self) -> None:
        for name in ("particle_modulus", "particle_density", "target_modulus"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        for name in ("particle_poisson", "target_poisson"):
            nu = float(getattr(self, name))
            if not 0.0 <= nu < 0.5:
                raise MultiscaleError(f"{name} must be in [0, 0.5), got {nu}")
            object.__setattr__(self, name, nu)
        k = float(self.tangential_weight)
        if not 0.0 <= k <= 1.0:
            raise MultiscaleError(f"tangential_weight must be in [0, 1], got {k}")
        object.__setattr__(self, "tangential_weight", k)

    @classmethod
    def from_materials(cls, particle, target, tangential_weight: float = 0.0
                       ) -> Equivalence:
        """From two objects with ``youngs_modulus``, ``poisson_ratio`` (and the particle's
        ``density``), e.g. :class:`dem.material.ElasticMaterial`."""
        return cls(particle.youngs_modulus, particle.poisson_ratio, particle.density,
                   target.youngs_modulus, target.poisson_ratio, tangential_weight)

    @property
    def effective_modulus(self) -> float:
        """``E*`` (Pa): ``1/E* = (1 - nu_p^2)/E_p + (1 - nu_t^2)/E_t``."""
        return 1.0 / ((1.0 - self.particle_poisson**2) / self.particle_modulus
                      + (1.0 - self.target_poisson**2) / self.target_modulus)

    def normal_speed(self, speed, angle=math.pi / 2) -> np.ndarray:
        """Effective normal speed ``(v_n^2 + kappa v_t^2)^(1/2)`` (m/s), ``angle`` (rad) from
        the surface; shapes broadcast."""
        v = np.asarray(speed, dtype=float)
        a = np.asarray(angle, dtype=float)
        if np.any(v < 0) or np.any(~np.isfinite(v)):
            raise MultiscaleError("impact speeds must be finite and >= 0 m/s")
        if np.any((a < 0) | (a > math.pi / 2 + 1e-12)):
            raise MultiscaleError("impact angles must be in [0, pi/2] rad from the surface")
        vn, vt = v * np.sin(a), v * np.cos(a)
        return np.sqrt(vn * vn + self.tangential_weight * vt * vt)

    def _mass_root(self, diameter) -> tuple[np.ndarray, np.ndarray]:
        d = np.asarray(diameter, dtype=float)
        if np.any(~(d > 0)) or np.any(~np.isfinite(d)):
            raise MultiscaleError("particle diameters must be finite and > 0 m")
        return math.pi / 6.0 * self.particle_density * d**3, np.sqrt(0.5 * d)

    def overlap(self, diameter, speed, angle=math.pi / 2) -> np.ndarray:
        """Largest Hertz overlap ``delta = (15 m v_n^2 / (16 E* R^(1/2)))^(2/5)`` (m)."""
        m, root_r = self._mass_root(diameter)
        vn = self.normal_speed(speed, angle)
        return (15.0 * m * vn**2 / (16.0 * self.effective_modulus * root_r)) ** 0.4

    def force(self, diameter, speed, angle=math.pi / 2) -> np.ndarray:
        """Equivalent force ``F = 4/3 E* R^(1/2) delta^(3/2)`` (N): the elastic peak force of
        the impact (module docstring); ``diameter`` (m), ``speed`` (m/s) and ``angle`` (rad)
        broadcast."""
        _m, root_r = self._mass_root(diameter)
        delta = self.overlap(diameter, speed, angle)
        return 4.0 / 3.0 * self.effective_modulus * root_r * delta**1.5

    def speed(self, diameter, force, angle=math.pi / 2) -> np.ndarray:
        """Impact speed (m/s) at ``angle`` whose equivalent force is ``force`` (N): the inverse
        of :meth:`force`."""
        f = np.asarray(force, dtype=float)
        if np.any(f < 0) or np.any(~np.isfinite(f)):
            raise MultiscaleError("forces must be finite and >= 0 N")
        m, root_r = self._mass_root(diameter)
        e = self.effective_modulus
        delta = (3.0 * f / (4.0 * e * root_r)) ** (2.0 / 3.0)
        vn = np.sqrt(16.0 * e * root_r / (15.0 * m)) * delta**1.25
        a = np.asarray(angle, dtype=float)
        s, c = np.sin(a), np.cos(a)
        return vn / np.sqrt(s * s + self.tangential_weight * c * c)

    def contact_time(self, diameter, speed, angle=math.pi / 2) -> np.ndarray:
        """Hertz contact duration ``t_c = 2.9432 delta / v_n`` (s)."""
        return HERTZ_DURATION * self.overlap(diameter, speed, angle) \
            / self.normal_speed(speed, angle)

    def with_tangential_weight(self, tangential_weight: float) -> Equivalence:
        """A copy with another ``kappa``."""
        return Equivalence(self.particle_modulus, self.particle_poisson, self.particle_density,
                           self.target_modulus, self.target_poisson, tangential_weight)

    def attrs(self) -> dict:
        """Parameters as flat result attributes (SI units)."""
        return {"equivalence": "hertz_impact", "particle_modulus_Pa": self.particle_modulus,
                "particle_poisson": self.particle_poisson,
                "particle_density_kg_m3": self.particle_density,
                "target_modulus_Pa": self.target_modulus, "target_poisson": self.target_poisson,
                "tangential_weight": self.tangential_weight}


@dataclass(frozen=True)
class ImpactSelection:
    """Selection of particles in impact: the strength distribution at the equivalent force.

    Parameters
    ----------
    strength : StrengthDistribution
        ``cdf(force, diameter)`` (:mod:`multiscale.comminution.strength`); its size effect,
        if any, applies.
    equivalence : Equivalence
    fatigue : FatigueLaw, optional
        Damage between impacts (:mod:`multiscale.comminution.fatigue`); None = a particle
        that survived an impact breaks later only under a larger equivalent force.
    """

    strength: object
    equivalence: Equivalence
    fatigue: object | None = None

    def probability(self, diameter, speed, angle=math.pi / 2) -> np.ndarray:
        """``S(v, theta, d) = P(F(v, theta, d); d)``: probability that a fresh particle breaks
        in one impact; shapes broadcast."""
        d = np.asarray(diameter, dtype=float)
        f = self.equivalence.force(d, speed, angle)
        return np.asarray(self.strength.cdf(f, diameter=np.broadcast_to(d, f.shape)))

    def cumulative(self, diameter, speeds, angles) -> np.ndarray:
        """Probability that a fresh particle has broken by each impact of a sequence.

        Parameters
        ----------
        diameter : array_like, shape (n,)
            Particle diameters (m).
        speeds, angles : array_like, shape (k,)
            Speed (m/s) and angle (rad from the surface) of impacts 1..k.

        Returns
        -------
        ndarray, shape (k, n)
            Non-decreasing in the impact index. Without fatigue a particle of strength ``S``
            has broken by impact ``j`` when ``S <= max(F_1..F_j)``, so the value is
            ``P(max F; d)``. With fatigue the damage law of :attr:`fatigue` runs through the
            sequence; the particles broken by impact ``j`` are those with ``S`` below a
            threshold ``S_j*`` (the law is monotone in ``S``), found by bisection in
            ``log S`` (60 halvings: relative 1e-12 of the bracket).
        """
        d = np.atleast_1d(np.asarray(diameter, dtype=float))
        v = np.atleast_1d(np.asarray(speeds, dtype=float))
        a = np.broadcast_to(np.asarray(angles, dtype=float), v.shape)
        forces = self.equivalence.force(d[None, :], v[:, None], a[:, None])  # (k, n)
        if self.fatigue is None:
            running = np.maximum.accumulate(forces, axis=0)
            return np.asarray(self.strength.cdf(running,
                                                diameter=np.broadcast_to(d, running.shape)))
        lo = np.log(np.maximum(forces.min(axis=0), 1e-300)) - 1.0
        hi = np.log(np.maximum(forces.max(axis=0), 1e-300)) + 40.0  # far above any threshold
        out = np.empty_like(forces)
        for j in range(v.size):
            lo_j, hi_j = lo.copy(), hi.copy()
            for _ in range(60):
                mid = 0.5 * (lo_j + hi_j)
                broken = self._broken_by(np.exp(mid), forces[: j + 1])
                lo_j = np.where(broken, mid, lo_j)
                hi_j = np.where(broken, hi_j, mid)
            out[j] = self.strength.cdf(np.exp(0.5 * (lo_j + hi_j)), diameter=d)
        return np.maximum.accumulate(out, axis=0)

    def _broken_by(self, strength: np.ndarray, forces: np.ndarray) -> np.ndarray:
        """Whether particles of these strengths (n,) have broken under forces (j, n)."""
        damage = np.zeros_like(strength)
        broken = np.zeros(strength.shape, dtype=bool)
        for f in forces:
            damage, now = self.fatigue.apply(f, strength, damage)
            broken |= np.asarray(now, dtype=bool)
        return broken
