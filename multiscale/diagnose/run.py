"""Entry point: recordings folder -> components -> locate -> explain -> report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multiscale.diagnose.explain import run_catalogue
from multiscale.diagnose.fitting import Component, Fit
from multiscale.diagnose.locate import control_false_discoveries
from multiscale.diagnose.report import DiagnosisReport
from multiscale.errors import MultiscaleError

__all__ = ["build_components", "diagnose", "diagnose_components"]


def build_components(recordings: dict, simulation=None) -> list[Component]:
    """One component per recording kind present in ``recordings``.

    Parameters
    ----------
    recordings : dict
        Output of :func:`multiscale.recordings.read_recording_folder`.
    simulation : dict of xarray.Dataset, optional
        Groups of a study archive; a group with a sieve prediction replaces the sieve
        component's own base model prediction.
    """
    comps: list[Component] = []
    setup = recordings.get("setup", {}) or {}
    if "crushing" in recordings:
        from multiscale.diagnose.crushing import CrushingComponent

        comps.append(CrushingComponent.from_dataset(recordings["crushing"]))
    breakage = None
    if "fragments" in recordings:
        from multiscale.diagnose.fitting import fit
        from multiscale.diagnose.fragments import FragmentsComponent

        frag = FragmentsComponent.from_dataset(recordings["fragments"])
        comps.append(frag)
        breakage = (float(fit(frag).base[0]), float(frag.describe([1.0], [], None)["dmax_ratio"]))
    if "curves" in recordings:
        from multiscale.diagnose.curves import CurvesComponent

        comps.append(CurvesComponent.from_dataset(recordings["curves"], setup))
    if "sieve" in recordings:
        from multiscale.diagnose.sieve import SieveComponent

        comps.append(SieveComponent.from_recordings(recordings, setup, simulation, breakage))
    return comps


def _named(cand, components, intervals: dict) -> dict:
    """One selected mechanism for the report: its physics name, parameters, intervals."""
    from multiscale.diagnose.covariates import describe, is_covariate, resolve

    comp = next(c for c in components if c.kind == cand.data)
    ext = cand.ext_values()
    if is_covariate(cand.mechanism):
        name, params = describe(cand.mechanism, ext, getattr(comp, "family_covariates", {}))
    else:
        name = cand.mechanism
        params = {p.name: float(v) for p, v in zip(resolve(cand.mechanism).parameters, ext,
                                                   strict=True)}
    return {"mechanism": name, "identifier": cand.mechanism, "data": cand.data,
            "parameters": params,
            "intervals": {k: [float(v[0]), float(v[1])] for k, v in intervals.items()},
            "lr_gain": cand.gain, "score": cand.score, "delta_aic": cand.delta_aic,
            "held_out_gain": cand.held_out_gain, "round": cand.round,
            "located_before": cand.located_before[0],
            "located_with": None if cand.located_with is None else cand.located_with[0]}


def _per_component(components, before, after) -> dict:
    """Per component: located parts before -> after, and what stays unexplained (where)."""
    out = {}
    for comp in components:
        b = [c for c in before if c.data == comp.kind and c.significant]
        a = [c for c in after if c.data == comp.kind and c.significant]
        out[comp.kind] = {"located_before": len(b), "located_after": len(a),
                          "unexplained": [f"{c.axis}: {c.where} (residual {c.residual:+.2f})"
                                          for c in a]}
    return out


def _at_bounds(comp, f) -> list[str]:
    """Base parameters fitted at (within 0.1 % of the log range of) a bound."""
    out = []
    for p, v in zip(comp.base_parameters, f.base, strict=True):
        span = np.log(p.upper / p.lower) if p.lower > 0 else (p.upper - p.lower)
        for bound, side in ((p.lower, "lower"), (p.upper, "upper")):
            d = abs(np.log(v / bound)) if p.lower > 0 and v > 0 else abs(v - bound)
            if d <= 1e-3 * span:
                out.append(f"{p.name} = {v:.4g} at its {side} bound {bound:g}")
    return out


def _fit_summary(components, fits: dict[str, Fit], comparisons) -> dict:
    ll = sum(f.loglik for f in fits.values())
    k = sum(f.n_parameters for f in fits.values())
    n = sum(f.n_units for f in fits.values())
    res = [abs(c.residual) for c in comparisons]
    return {
        "loglik": ll, "aic": 2 * k - 2 * ll, "bic": k * np.log(max(n, 1)) - 2 * ll,
        "n_parameters": k, "n_units": n,
        "n_located": int(sum(c.significant for c in comparisons)),
        "max_abs_residual": max(res) if res else 0.0,
        "per_data": {kind: {"loglik": f.loglik, "n_parameters": f.n_parameters,
                            "aic": f.aic, "mechanism": f.mechanism or "base"}
                     for kind, f in fits.items()},
    }


def _comparisons(components, fits: dict[str, Fit], seed: int, q: float):
    out = []
    for comp in components:
        f = fits[comp.kind]
        # same seed before and after: the randomized PIT of censored tests is comparable
        rng = np.random.default_rng([seed, len(comp.kind)])
        out.extend(comp.comparisons(f.base, f.ext, f.mechanism, rng))
    return control_false_discoveries(out, q)


def diagnose_components(
    components: list[Component],
    rng_seed: int = 0,
    n_boot: int = 19,
    k_folds: int = 5,
    alpha: float = 0.05,
    q: float = 0.05,
    recordings: str = "",
) -> DiagnosisReport:
    """Locate, explain and report on already-built components (see :func:`diagnose`)."""
    if not components:
        raise MultiscaleError("no recordings to diagnose")
    rng = np.random.default_rng(rng_seed)
    res = run_catalogue(components, rng, n_boot=n_boot, k_folds=k_folds, alpha=alpha, q=q,
                        seed=rng_seed)
    before = _comparisons(components, res.base_fits, rng_seed, q)
    after_fits = dict(res.final_fits) if res.selected else dict(res.base_fits)
    mechanisms = [_named(c, components, iv) for c, iv in zip(res.selected,
                                                            res.selected_intervals,
                                                            strict=True)]
    parameters = mechanisms[0]["parameters"] if mechanisms else {}
    after = _comparisons(components, after_fits, rng_seed, q)
    figure_data = {}
    fig_comp = (next(c for c in components if c.kind == res.winner.data)
                if res.winner is not None else components[0])
    if hasattr(fig_comp, "figure"):
        figure_data = fig_comp.figure(res.base_fits[fig_comp.kind],
                                      after_fits[fig_comp.kind] if res.winner is not None
                                      else None)
    base_model = {}
    for comp in components:
        f = res.base_fits[comp.kind]
        base_model[comp.kind] = comp.describe(f.base, f.ext, None)
        at = _at_bounds(comp, f)
        if at:
            base_model[comp.kind]["at_bounds"] = at
    return DiagnosisReport(
        mechanism=mechanisms[0]["mechanism"] if mechanisms else "none",
        data=res.winner.data if res.winner is not None else None,
        parameters=parameters,
        intervals=res.intervals,
        mechanisms=mechanisms,
        per_component=_per_component(components, before, after),
        final_model={comp.kind: comp.describe(after_fits[comp.kind].base,
                                              after_fits[comp.kind].ext,
                                              after_fits[comp.kind].mechanism)
                     for comp in components},
        fit_before=_fit_summary(components, res.base_fits, before),
        fit_after=_fit_summary(components, after_fits, after),
        located=[c.to_dict() for c in before if c.significant],
        located_after=[c.to_dict() for c in after if c.significant],
        comparisons_before=[c.to_dict() for c in before],
        comparisons_after=[c.to_dict() for c in after],
        candidates=[c.to_dict() for c in res.candidates],
        calibration={"threshold": res.threshold, "bootstrap": res.bootstrap.tolist(),
                     "thresholds": res.thresholds,
                     "family_p": res.family_p, "alpha": alpha, "q": q,
                     "n_boot": int(res.bootstrap.size), "k_folds": k_folds,
                     "control": "winner must exceed the (1 - alpha) quantile of the "
                                "parametric-bootstrap max score over the catalogue under the "
                                "base model, and gain on held-out units; located parts: "
                                f"Benjamini-Hochberg at FDR {q}"},
        base_model=base_model,
        recordings=recordings,
        seed=rng_seed,
        figure_data=figure_data,
    )


def diagnose(
    recordings_dir: Path,
    simulation: Path | None = None,
    rng_seed: int = 0,
    n_boot: int = 19,
    k_folds: int = 5,
    confirm_dem: bool = False,
    dem_seeds=(0,),
) -> DiagnosisReport:
    """Locate a model-recording mismatch, name the missing mechanism, refit and report.

    Parameters
    ----------
    recordings_dir : Path
        Folder with any subset of ``crushing.csv``, ``curves.csv``, ``fragments.csv``,
        ``sieve.csv``, ``bed_curve.csv`` and an optional ``recording.toml`` (DESIGN.md).
    simulation : Path, optional
        A study archive (netCDF); its sieve prediction is the base model of the sieve data.
        Without it the base model is built from the recordings (fits + PBM).
    rng_seed : int
        Seed of every random draw (bootstrap, folds, randomized residuals).
    n_boot : int
        Parametric-bootstrap replicates of the catalogue's largest score (19: exact 5 % test).
    k_folds : int
        Folds of the held-out check (whole tests / particles / curves / samples).
    confirm_dem : bool
        Confirm a bed-data winner with the bed DEM (two DEM runs per seed, ~10 s each at
        300 particles; :func:`multiscale.diagnose.confirm.confirm_with_dem`); the result is
        ``report.dem_confirmation``.
    dem_seeds : sequence of int
        DEM seeds of the confirmation.

    Returns
    -------
    DiagnosisReport
    """
    from multiscale.recordings import read_recording_folder

    recordings = read_recording_folder(recordings_dir)
    sim = None
    if simulation is not None:
        from multiscale.archive import read_archive

        sim, _ = read_archive(simulation)
    comps = build_components(recordings, sim)
    if not comps:
        raise MultiscaleError(f"{recordings_dir}: no recording files (crushing.csv, curves.csv, "
                              "fragments.csv, sieve.csv) to diagnose")
    report = diagnose_components(comps, rng_seed, n_boot, k_folds,
                                 recordings=str(recordings_dir))
    report.understanding = recordings.get("report")
    if confirm_dem:
        from multiscale.diagnose.confirm import confirm_with_dem

        report.dem_confirmation = confirm_with_dem(report, recordings, seeds=dem_seeds,
                                                   folder=recordings_dir)
    return report
