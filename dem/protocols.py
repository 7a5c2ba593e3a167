"""The small protocols through which :mod:`dem` receives the comminution functions.

``dem`` never imports :mod:`multiscale`; any object with these methods works, in particular
``multiscale.comminution.strength.StrengthDistribution`` and
``multiscale.comminution.breakage.BreakageFunction``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class StrengthSampler(Protocol):
    """Draws particle strengths (crushing forces)."""

    def sample(self, rng: np.random.Generator, n: int, diameters: np.ndarray | None) -> np.ndarray:
        """Return ``n`` strengths in N, shape ``(n,)``; ``diameters`` (m) for size effects."""
        ...


@runtime_checkable
class FragmentSampler(Protocol):
    """Draws the fragment sizes of one broken particle."""

    def fragments(
        self, rng: np.random.Generator, parent_diameter: float, d_min: float
    ) -> tuple[np.ndarray, float]:
        """Return fragment diameters (m, all >= ``d_min``) and the fines volume (m^3).

        The volumes add up to the parent's: ``sum(pi/6 d^3) + fines == pi/6 parent_diameter^3``.
        """
        ...
