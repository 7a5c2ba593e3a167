"""Fatigue: damage accumulated by loads below the strength (Kalman et al. 2009's fifth function).

Law used here: a force-ratio, continuum-damage law of the Tavares type (after Tavares &
King 2002, "Modeling of particle fracture by repeated impacts using continuum damage
mechanics", Powder Technol. 123, 138-146, who let damage ``D`` reduce the particle's
fracture energy as ``E_m (1 - D)`` and grow by a power of the load ratio). We state it in
force, the variable of the paper's compression tests and of the DEM break test:

* effective strength      ``S_eff = S (1 - D)``, ``0 <= D <= 1``;
* a load event (cycle) with peak force ``F`` breaks the particle when ``F >= S_eff``
  (then ``D = 1``);
* otherwise it adds ``dD = alpha * (F / S_eff)^gamma`` when ``F / S_eff > threshold``
  (``0`` below the endurance threshold), and ``D`` is clipped to 1 (reaching 1 is breakage).

``gamma`` (> 0) is the damage exponent (Tavares & King's ``gamma``, of order 2-10 for
minerals), ``alpha`` in (0, 1] the damage of a load at the current strength. Zero load
gives zero damage; ``dD`` grows with ``F`` and with ``D`` (a weakened particle is damaged
faster), so damage is monotone in load and in the number of cycles. The law is not
calibrated to the paper (the paper has no fatigue data); it is off unless a caller passes
a :class:`FatigueLaw` (the DEM, PBM and diagnosis take ``fatigue=None`` by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiscale.errors import MultiscaleError

__all__ = ["FatigueLaw"]


@dataclass(frozen=True)
class FatigueLaw:
    """Tavares-type damage per load event: ``dD = alpha (F / (S (1 - D)))^gamma``.

    Parameters
    ----------
    gamma : float
        Damage exponent, > 0.
    alpha : float
        Damage from a load at the effective strength, in (0, 1].
    threshold : float
        Endurance limit as a fraction of the effective strength, in [0, 1): loads with
        ``F / S_eff <= threshold`` do no damage.
    """

    gamma: float = 5.0
    alpha: float = 1.0
    threshold: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gamma) and self.gamma > 0):
            raise MultiscaleError(f"fatigue gamma must be > 0, got {self.gamma}")
        if not (0 < self.alpha <= 1):
            raise MultiscaleError(f"fatigue alpha must be in (0, 1], got {self.alpha}")
        if not (0 <= self.threshold < 1):
            raise MultiscaleError(f"fatigue threshold must be in [0, 1), got {self.threshold}")

    @staticmethod
    def effective_strength(strength, damage) -> np.ndarray:
        """``S (1 - D)`` (N), broadcast over arrays."""
        return np.asarray(strength, dtype=float) * (1.0 - np.asarray(damage, dtype=float))

    def damage_increment(self, force, strength, damage=0.0) -> np.ndarray:
        """Damage added by one load event of peak ``force`` (N), arrays broadcast.

        Returns ``1 - D`` (to full damage) where the force reaches the effective strength.
        """
        force = np.asarray(force, dtype=float)
        damage = np.asarray(damage, dtype=float)
        if np.any(force < 0) or np.any((damage < 0) | (damage > 1)):
            raise MultiscaleError("fatigue: force must be >= 0 and damage in [0, 1]")
        s_eff = self.effective_strength(strength, damage)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(s_eff > 0, force / s_eff, np.inf)
        inc = np.where(ratio > self.threshold, self.alpha * np.minimum(ratio, 1.0) ** self.gamma,
                       0.0)
        inc = np.where(ratio >= 1.0, 1.0 - damage, np.minimum(inc, 1.0 - damage))
        return inc

    def apply(self, force, strength, damage=0.0) -> tuple[np.ndarray, np.ndarray]:
        """One load event: new damage and whether each particle broke (``D`` reached 1).

        Parameters
        ----------
        force, strength, damage : array_like, broadcast together
            Peak force (N), virgin strength (N), damage before the event.

        Returns
        -------
        damage, broken : ndarray
        """
        damage = np.asarray(damage, dtype=float)
        new = damage + self.damage_increment(force, strength, damage)
        new = np.minimum(new, 1.0)
        return new, new >= 1.0

    def cycles_to_failure(self, force, strength, max_cycles: int = 100_000) -> np.ndarray:
        """Number of identical load events of ``force`` (N) that break a particle of
        ``strength`` (N); ``max_cycles + 1`` where it survives ``max_cycles``. Vectorised."""
        force, strength = np.broadcast_arrays(np.asarray(force, dtype=float),
                                              np.asarray(strength, dtype=float))
        damage = np.zeros(force.shape)
        cycles = np.full(force.shape, max_cycles + 1)
        alive = np.ones(force.shape, dtype=bool)
        for n in range(1, max_cycles + 1):
            damage_new, broken = self.apply(force[alive], strength[alive], damage[alive])
            damage[alive] = damage_new
            idx = np.flatnonzero(alive)
            cycles.flat[idx[broken]] = n
            alive.flat[idx[broken]] = False
            # particles that no longer accumulate damage survive forever
            if not np.any(alive) or np.all(self.damage_increment(
                    force[alive], strength[alive], damage[alive]) == 0):
                break
        return cycles
