"""The *explain and model* step: fit every applicable mechanism, keep the one that earns it.

Order of operations of :func:`run_catalogue` (components already built from the recordings):

1. fit each component's base model (maximum likelihood);
2. for every applicable (mechanism, component) candidate: fit, likelihood-ratio gain ``G``,
   score ``T = -log p_chi2(G)``, AIC and BIC changes;
3. calibrate: parametric bootstrap of ``max T`` over the whole catalogue under the fitted
   base models (:func:`multiscale.diagnose.fitting.bootstrap_max_score`); the threshold is
   its ``1 - alpha`` quantile (with 19 replicates and alpha = 0.05: the largest of 19, an
   exact 5 % level test of the family);
4. K-fold held-out gain over whole units for the candidates above the threshold;
   the winner is the candidate of largest ``T`` among those with ``T`` above the threshold
   and a positive held-out gain; otherwise ``"none"``;
5. profile-likelihood intervals of the winner's parameters (or, for a component that asks
   for it with ``interval_method = "unit_bootstrap"``, a percentile bootstrap over units).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multiscale.diagnose import fitting
from multiscale.diagnose.fitting import Component, Fit
from multiscale.diagnose.mechanisms import CATALOGUE

__all__ = ["Candidate", "CatalogueResult", "run_catalogue"]


@dataclass
class Candidate:
    """One (mechanism, component) candidate and its scores."""

    mechanism: str
    data: str
    applicable: bool
    reason: str = ""
    fit: Fit | None = None
    gain: float = float("nan")
    score: float = float("nan")
    delta_aic: float = float("nan")
    delta_bic: float = float("nan")
    held_out_gain: float = float("nan")
    verdict: str = ""

    def to_dict(self) -> dict:
        out = {"mechanism": self.mechanism, "data": self.data, "verdict": self.verdict}
        if self.applicable:
            params = CATALOGUE[self.mechanism].parameters
            out.update(
                parameters={p.name: float(v) for p, v in zip(params, self.fit.ext, strict=True)},
                lr_gain=self.gain, score=self.score, delta_aic=self.delta_aic,
                delta_bic=self.delta_bic, held_out_gain=self.held_out_gain,
            )
        else:
            out["reason"] = self.reason
        return out


@dataclass
class CatalogueResult:
    """What :func:`run_catalogue` found."""

    base_fits: dict[str, Fit]
    candidates: list[Candidate]
    winner: Candidate | None
    threshold: float
    bootstrap: np.ndarray
    family_p: float
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    alpha: float = 0.05


def run_catalogue(
    components: list[Component],
    rng: np.random.Generator,
    n_boot: int = 19,
    k_folds: int = 5,
    alpha: float = 0.05,
) -> CatalogueResult:
    """Fit, score, calibrate and choose (see the module docstring)."""
    base_fits = {c.kind: fitting.fit(c) for c in components}
    candidates: list[Candidate] = []
    for comp in components:
        f0 = base_fits[comp.kind]
        for mech, reason in comp.candidates().items():
            if reason is not None:
                candidates.append(Candidate(mech, comp.kind, False, reason,
                                            verdict=f"not applicable: {reason}"))
                continue
            f1 = fitting.fit(comp, mech, start=f0.base)
            g, t = fitting.score(f0, f1)
            candidates.append(Candidate(mech, comp.kind, True, fit=f1, gain=g, score=t,
                                        delta_aic=f1.aic - f0.aic, delta_bic=f1.bic - f0.bic))
    applicable = [c for c in candidates if c.applicable]
    boot = (fitting.bootstrap_max_score(components, [base_fits[c.kind] for c in components],
                                        rng, n_boot)
            if applicable and n_boot > 0 else np.zeros(0))
    if boot.size:
        threshold = float(np.quantile(boot, 1 - alpha, method="higher"))
    else:
        threshold = float("inf")
    best_t = max((c.score for c in applicable), default=0.0)
    family_p = float((1 + np.sum(boot >= best_t)) / (boot.size + 1)) if boot.size else 1.0
    # the held-out check, for every candidate above the threshold (it only decides those)
    by_kind = {c.kind: c for c in components}
    for c in applicable:
        if c.score > threshold:
            c.held_out_gain = fitting.held_out_gain(by_kind[c.data], c.mechanism, rng, k_folds,
                                                    base_fits[c.data])
    winner = None
    for c in sorted(applicable, key=lambda c: -c.score):
        if c.score <= threshold:
            c.verdict = (f"ruled out: score {c.score:.2f} not above the calibrated threshold "
                         f"{threshold:.2f} (likelihood gain {c.gain:.2f})")
        elif not c.held_out_gain > 0:
            c.verdict = (f"ruled out: no held-out gain ({c.held_out_gain:.2f}) although the "
                         f"score {c.score:.2f} passes the threshold")
        elif winner is None:
            winner = c
            c.verdict = "named"
        else:
            c.verdict = (f"ruled out: significant but explains less than {winner.mechanism} "
                         f"(score {c.score:.2f} < {winner.score:.2f})")
    intervals: dict[str, tuple[float, float]] = {}
    if winner is not None:
        comp = next(c for c in components if c.kind == winner.data)
        params = CATALOGUE[winner.mechanism].parameters
        if getattr(comp, "interval_method", "profile") == "unit_bootstrap":
            for p, iv in zip(params, fitting.unit_bootstrap_interval(comp, winner.fit, rng),
                             strict=True):
                intervals[p.name] = iv
        else:
            for i, p in enumerate(params):
                intervals[p.name] = fitting.profile_interval(comp, winner.fit, i)
    return CatalogueResult(base_fits, candidates, winner, threshold, boot, family_p,
                           intervals, alpha)
