"""The *explain and model* step: forward selection of the mechanisms that earn their keep.

Order of operations of :func:`run_catalogue` (components already built from the
recordings; the candidates of a component are its catalogue mechanisms and the covariate
family of :mod:`multiscale.diagnose.covariates`):

1. fit each component's base model (maximum likelihood); it is the *current* model;
2. every applicable candidate not yet in its component's current model is fitted on top of
   it: likelihood-ratio gain ``G``, score ``T = -log p_chi2(G)``, AIC and BIC changes;
   a candidate whose gain is ~0 while its own signature is located is refitted from a dense
   multistart (a fit failure is reported as such, never as "ruled out");
3. calibrate: parametric bootstrap of ``max T`` over every candidate under the current
   fitted models (:func:`multiscale.diagnose.fitting.bootstrap_max_score`); the threshold is
   its ``1 - alpha`` quantile (19 replicates, alpha = 0.05: an exact 5 % level test of the
   whole family, recalibrated in every round);
4. the candidates above the threshold get a K-fold held-out gain over whole units and the
   *consistency* check: the located mismatch of their component must fall (fewer located
   parts, or a smaller total |residual| over the parts located before). The best candidate
   that passes all three joins its component's current model;
5. repeat from 2 while a candidate earns its parameters (at most ``max_mechanisms``);
6. profile-likelihood intervals (or a unit bootstrap where the component asks for it) of
   every selected mechanism's parameters, in its final model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multiscale.diagnose import fitting
from multiscale.diagnose.covariates import combine, is_covariate, parse, resolve, split
from multiscale.diagnose.fitting import Component, Fit
from multiscale.diagnose.locate import control_false_discoveries

__all__ = ["Candidate", "CatalogueResult", "run_catalogue"]

#: covariate-family members fitted per component and round (screened by a quick gain)
SCREEN = 3
#: a likelihood-ratio gain below this is "no gain": with a located signature, a fit failure
_NO_GAIN = 0.5
#: comparison axes that are a catalogue mechanism's own signature
_SIGNATURE_AXES = {"size_effect": ("diameter",), "fatigue": ("preload", "preload_cycles"),
                   "wall_friction": ("layer", "depth"), "non_breaking_fraction": ("broken",),
                   "bimodal_breakage": ("fragment_class",),
                   "secondary_breakage": ("sieve_class",), "fines_truncation": ("sieve_class",),
                   "elastoplastic_contact": ("curve_region",)}


@dataclass
class Candidate:
    """One (mechanism, component) candidate of one selection round and its scores."""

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
    round: int = 1
    #: located parts of the component (count, total |residual|) before -> with it
    located_before: tuple[int, float] = (0, 0.0)
    located_with: tuple[int, float] | None = None
    refitted: bool = False

    def ext_values(self) -> np.ndarray:
        """This candidate's own extension parameters (the last of its combined fit)."""
        n = resolve(self.mechanism).n_parameters
        return self.fit.ext[len(self.fit.ext) - n:]

    def to_dict(self) -> dict:
        out = {"mechanism": self.mechanism, "data": self.data, "verdict": self.verdict,
               "round": self.round}
        if self.applicable:
            params = resolve(self.mechanism).parameters
            out.update(
                parameters={p.name: float(v) for p, v in zip(params, self.ext_values(),
                                                             strict=True)},
                lr_gain=self.gain, score=self.score, delta_aic=self.delta_aic,
                delta_bic=self.delta_bic, held_out_gain=self.held_out_gain,
                located_before=self.located_before[0],
                located_with=None if self.located_with is None else self.located_with[0],
                refitted=self.refitted,
            )
        else:
            out["reason"] = self.reason
        return out


@dataclass
class CatalogueResult:
    """What :func:`run_catalogue` found.

    ``selected`` are the named mechanisms in the order they were chosen; ``final_fits`` the
    model of every component with its selected mechanisms; ``winner`` the first (strongest).
    ``threshold``/``bootstrap`` are the first round's calibration, ``thresholds`` every
    round's.
    """

    base_fits: dict[str, Fit]
    candidates: list[Candidate]
    winner: Candidate | None
    threshold: float
    bootstrap: np.ndarray
    family_p: float
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    alpha: float = 0.05
    selected: list[Candidate] = field(default_factory=list)
    final_fits: dict[str, Fit] = field(default_factory=dict)
    thresholds: list[float] = field(default_factory=list)
    selected_intervals: list[dict] = field(default_factory=list)


def _located(comp: Component, f: Fit, seed: int, q: float) -> list:
    rng = np.random.default_rng([seed, len(comp.kind)])
    return [c for c in control_false_discoveries(comp.comparisons(f.base, f.ext, f.mechanism,
                                                                  rng), q) if c.significant]


def _signature_located(mechanism: str, located: list) -> bool:
    if is_covariate(mechanism):
        axes = (parse(mechanism)[2],)
    else:
        axes = _SIGNATURE_AXES.get(mechanism, ())
    return any(c.axis in axes for c in located)


def _mismatch(located: list) -> tuple[int, float]:
    return len(located), float(sum(abs(c.residual) for c in located))


def _consistent(before_located: list, comp: Component, f: Fit, seed: int, q: float
                ) -> tuple[bool, tuple[int, float]]:
    """The located mismatch of the component falls with the candidate (count or the total
    |residual| over the parts located before)."""
    with_located = _located(comp, f, seed, q)
    if not before_located:
        return True, _mismatch(with_located)
    keys = {(c.axis, c.where) for c in before_located}
    after_same = [c for c in _all(comp, f, seed) if (c.axis, c.where) in keys]
    n0, s0 = _mismatch(before_located)
    s1 = float(sum(abs(c.residual) for c in after_same))
    ok = len(with_located) < n0 or s1 < s0
    return ok, _mismatch(with_located)


def _all(comp: Component, f: Fit, seed: int) -> list:
    rng = np.random.default_rng([seed, len(comp.kind)])
    return comp.comparisons(f.base, f.ext, f.mechanism, rng)


def _fit_candidate(comp: Component, current: Fit, mech: str, dense: bool = False,
                   memo: dict | None = None) -> Fit:
    """``mech`` fitted on top of the ``current`` model, from its parameters.

    ``memo``: fits already made in this selection, by (component, current fit, mechanism,
    dense); a component whose model did not change since the last round has the same
    candidates to fit again (a fit is deterministic: the same fit)."""
    key = (id(comp), id(current), mech, dense)
    if memo is not None and key in memo:
        return memo[key][2]
    combined = combine(current.mechanism, mech)
    start_ext = None if current.mechanism is None else current.ext
    out = fitting.fit(comp, combined, start=current.base, start_ext=start_ext, dense=dense)
    if memo is not None:  # the objects are kept with it, so their ids stay theirs
        memo[key] = (comp, current, out)
    return out


def run_catalogue(
    components: list[Component],
    rng: np.random.Generator,
    n_boot: int = 19,
    k_folds: int = 5,
    alpha: float = 0.05,
    q: float = 0.05,
    max_mechanisms: int = 3,
    seed: int = 0,
) -> CatalogueResult:
    """Forward selection over the catalogue and the covariate family (module docstring)."""
    by_kind = {c.kind: c for c in components}
    base_fits = {c.kind: fitting.fit(c) for c in components}
    current = dict(base_fits)
    all_candidates: list[Candidate] = []
    selected: list[Candidate] = []
    thresholds: list[float] = []
    first_boot, first_threshold, family_p = np.zeros(0), float("inf"), 1.0
    fits_made: dict = {}
    for rnd in range(1, max_mechanisms + 1):
        round_candidates: list[Candidate] = []
        located_of: dict[str, list] = {}  # each component's located parts, current model
        for comp in components:
            f0 = current[comp.kind]
            taken = set(split(f0.mechanism))
            before_located = _located(comp, f0, seed, q)
            located_of[comp.kind] = before_located
            chosen_here, quick = _screened(comp, f0)
            for mech, reason in comp.candidates().items():
                if mech in taken:
                    continue
                if reason is not None:
                    if rnd == 1:
                        round_candidates.append(Candidate(mech, comp.kind, False, reason,
                                                          verdict=f"not applicable: {reason}"))
                    continue
                if mech not in chosen_here:
                    round_candidates.append(Candidate(
                        mech, comp.kind, False, "screened out", round=rnd,
                        verdict=f"screened out in round {rnd}: quick gain {quick[mech]:.2f} "
                                f"below the {SCREEN} best of the covariate family"))
                    continue
                f1 = _fit_candidate(comp, f0, mech, memo=fits_made)
                g, t = fitting.score(f0, f1)
                cand = Candidate(mech, comp.kind, True, fit=f1, gain=g, score=t,
                                 delta_aic=f1.aic - f0.aic, delta_bic=f1.bic - f0.bic,
                                 round=rnd, located_before=_mismatch(before_located))
                if g < _NO_GAIN and _signature_located(mech, before_located):
                    dense = _fit_candidate(comp, f0, mech, dense=True, memo=fits_made)
                    cand.refitted = True
                    if dense.loglik > f1.loglik:
                        cand.fit = dense
                        cand.gain, cand.score = fitting.score(f0, dense)
                        cand.delta_aic, cand.delta_bic = dense.aic - f0.aic, dense.bic - f0.bic
                round_candidates.append(cand)
        applicable = [c for c in round_candidates if c.applicable]
        if not applicable:
            all_candidates += round_candidates
            break
        boot = (fitting.bootstrap_max_score(components, [current[c.kind] for c in components],
                                            rng, n_boot, candidates_of=_pending(current))
                if n_boot > 0 else np.zeros(0))
        threshold = float(np.quantile(boot, 1 - alpha, method="higher")) if boot.size \
            else float("inf")
        thresholds.append(threshold)
        if rnd == 1:
            first_boot, first_threshold = boot, threshold
            best_t = max((c.score for c in applicable), default=0.0)
            family_p = float((1 + np.sum(boot >= best_t)) / (boot.size + 1)) if boot.size \
                else 1.0
        chosen = None
        for c in sorted(applicable, key=lambda c: -c.score):
            comp = by_kind[c.data]
            if c.score <= threshold:
                c.verdict = (f"ruled out: score {c.score:.2f} not above the calibrated "
                             f"threshold {threshold:.2f} (likelihood gain {c.gain:.2f})")
                if c.refitted and c.gain < _NO_GAIN:
                    c.verdict = ("fit failure: its signature is located but even a dense "
                                 f"multistart gains only {c.gain:.2f}; not ruled out")
                continue
            if chosen is not None:
                c.verdict = (f"not chosen in round {rnd}: {chosen.mechanism} scores higher "
                             f"({c.score:.2f} < {chosen.score:.2f})")
                continue
            c.held_out_gain = fitting.held_out_gain(comp, combine(current[c.data].mechanism,
                                                                  c.mechanism),
                                                    rng, k_folds, current[c.data],
                                                    base_mechanism=current[c.data].mechanism)
            if not c.held_out_gain > 0:
                c.verdict = (f"ruled out: no held-out gain ({c.held_out_gain:.2f}) although "
                             f"the score {c.score:.2f} passes the threshold")
                continue
            ok, with_located = _consistent(located_of[c.data], comp, c.fit, seed, q)
            c.located_with = with_located
            if not ok:
                c.verdict = (f"ruled out: does not reduce the located mismatch of {c.data} "
                             f"({c.located_before[0]} located before, {with_located[0]} with "
                             "it)")
                continue
            chosen = c
            c.verdict = "named" if rnd == 1 else f"named (round {rnd})"
        all_candidates += round_candidates
        if chosen is None:
            break
        selected.append(chosen)
        current[chosen.data] = chosen.fit
    intervals: dict[str, tuple[float, float]] = {}
    selected_intervals: list[dict] = []
    for c in selected:
        selected_intervals.append(_intervals(by_kind[c.data], current[c.data], c, rng))
    if selected:
        intervals = selected_intervals[0]
    return CatalogueResult(base_fits, all_candidates, selected[0] if selected else None,
                           first_threshold, first_boot, family_p, intervals, alpha,
                           selected, current, thresholds, selected_intervals)


def _screened(comp: Component, current: Fit) -> tuple[list[str], dict[str, float]]:
    """The candidates to fit on top of ``current``: every catalogue mechanism, and the
    :data:`SCREEN` covariate-family members of largest :func:`fitting.quick_gain`."""
    taken = set(split(current.mechanism))
    open_ = [m for m, reason in comp.candidates().items() if reason is None and m not in taken]
    catalogue = [m for m in open_ if not is_covariate(m)]
    quick = {m: fitting.quick_gain(comp, current, m) for m in open_ if is_covariate(m)}
    top = sorted(quick, key=lambda m: -quick[m])[:SCREEN]
    return catalogue + top, quick


def _pending(current: dict[str, Fit]):
    """For the bootstrap: each replicate's candidates, screened as the data's were."""
    def candidates_of(comp, fit) -> list[str]:
        return _screened(comp, fit)[0]
    return candidates_of


def _intervals(comp: Component, final: Fit, cand: Candidate, rng) -> dict:
    """Intervals of one selected mechanism's parameters in its component's final model."""
    params = resolve(cand.mechanism).parameters
    parts = split(final.mechanism)
    offset = sum(resolve(p).n_parameters for p in parts[:parts.index(cand.mechanism)])
    out = {}
    if getattr(comp, "interval_method", "profile") == "unit_bootstrap":
        ivs = fitting.unit_bootstrap_interval(comp, final, rng)
        for i, p in enumerate(params):
            out[p.name] = ivs[offset + i]
    else:
        for i, p in enumerate(params):
            out[p.name] = fitting.profile_interval(comp, final, offset + i)
    return out
