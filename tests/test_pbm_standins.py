"""Simple stand-ins for the comminution objects (used where the real ones do not exist)."""

from __future__ import annotations

import numpy as np


class PowerBreakage:
    """B(x) = x^c with dmax_ratio (paper Eq 4), a stand-in for BreakageFunction."""

    def __init__(self, c: float, dmax_ratio: float) -> None:
        self.c = c
        self.dmax_ratio = dmax_ratio

    def cumulative(self, x):
        return np.clip(np.asarray(x, dtype=float), 0.0, 1.0) ** self.c


class ClosedFormSelection:
    """P(d, sigma) = t / (1 + t), t = k sigma d^2: exponential force on a b = 1 Weibull strength."""

    def __init__(self, k: float) -> None:
        self.k = k

    def probability(self, diameter, stress):
        t = self.k * np.asarray(stress, dtype=float) * np.asarray(diameter, dtype=float) ** 2
        return t / (1.0 + t)
