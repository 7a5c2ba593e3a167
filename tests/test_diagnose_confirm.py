"""DEM confirmation of a bed-data winner (multiscale.diagnose.confirm)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from multiscale.diagnose import confirm
from multiscale.diagnose.locate import dirichlet_multinomial_loglik, fit_concentration
from multiscale.diagnose.sieve import SieveComponent
from multiscale.recordings import builtin_recordings, read_recording_folder
from multiscale.sieves import DEFAULT_APERTURES, sieve_analysis


@pytest.fixture(scope="module")
def recordings():
    return read_recording_folder(builtin_recordings("peppercorn"))


@pytest.fixture(scope="module")
def component(recordings):
    return SieveComponent.from_recordings(recordings, recordings["setup"])


def _sieve_of_masses(mass: np.ndarray, apertures=DEFAULT_APERTURES):
    """A DEM-like sieve Dataset with the given mass retained per class (kg)."""
    # one particle per class at its lower aperture (the pan at 0.1 mm)
    d = np.where(apertures > 0, apertures * 1.0001, 1e-4)
    return sieve_analysis(d, mass, apertures=apertures)


def _report(mechanism):
    return SimpleNamespace(mechanism=mechanism, recordings="")


# ---------------------------------------------------------------- verdict
def test_verdict_confirmed_above_margin_and_not_below():
    v, _, margin = confirm.verdict_from_scores(-100.0, -90.0)
    assert v == "confirmed" and margin == pytest.approx(1.0)
    v, _, _ = confirm.verdict_from_scores(-100.0, -99.5)
    assert v == "not confirmed"
    v, _, _ = confirm.verdict_from_scores(-100.0, -120.0)
    assert v == "not confirmed"
    v, _, _ = confirm.verdict_from_scores(np.nan, -90.0)
    assert v == "not applicable"


def test_verdict_margin_widens_with_seed_to_seed_spread():
    gains = [12.0, -4.0]  # se = 8
    v, _, margin = confirm.verdict_from_scores(-100.0, -96.0, gains)
    assert margin == pytest.approx(1.0 + 2.0 * 8.0)
    assert v == "not confirmed"
    assert confirm.verdict_from_scores(-100.0, -96.0)[0] == "confirmed"


# ---------------------------------------------------------------- scoring
def test_score_is_the_diagnosis_likelihood_and_ranks_predictions(component):
    after = component.after.mean(axis=0) * 1e-3  # recorded g -> kg, the "right" DEM
    before = component.before.mean(axis=0) * 1e-3  # a DEM that breaks nothing
    right = confirm.score_dem_sieves(component, [_sieve_of_masses(after)])
    wrong = confirm.score_dem_sieves(component, [_sieve_of_masses(before)])
    assert right["loglik"] > wrong["loglik"]
    p = right["probs"]
    a = fit_concentration(component.counts, p)
    assert right["loglik"] == pytest.approx(
        float(np.sum(dirichlet_multinomial_loglik(component.counts, p, a))))
    # the no-breakage DEM has no fines: the recorded fines sit above it
    fines = [r for r in wrong["residuals"] if r["where"].startswith("<")]
    assert fines and fines[0]["residual"] > 3.0


def test_score_pools_seeds_and_regroups_finer_series(component):
    after = component.after.mean(axis=0) * 1e-3
    one = confirm.score_dem_sieves(component, [_sieve_of_masses(after)])
    two = confirm.score_dem_sieves(component, [_sieve_of_masses(after / 2),
                                               _sieve_of_masses(after / 2)])
    assert two["loglik"] == pytest.approx(one["loglik"], rel=1e-9)
    fine = np.sort(np.concatenate([DEFAULT_APERTURES, [2.0e-3]]))[::-1]
    mass = np.insert(after, list(fine).index(2.0e-3), 0.0)
    regrouped = confirm.score_dem_sieves(component, [_sieve_of_masses(mass, fine)])
    assert regrouped["loglik"] == pytest.approx(one["loglik"], rel=1e-9)


# ---------------------------------------------------------------- not applicable
def test_wall_friction_and_missing_sieve_are_not_applicable(recordings):
    out = confirm.confirm_with_dem(_report("wall_friction"), recordings, seeds=(0,))
    assert out.verdict == "not applicable" and "not confirmable" in out.reason
    no_sieve = {k: v for k, v in recordings.items() if k != "sieve"}
    out = confirm.confirm_with_dem(_report("secondary_breakage"), no_sieve, seeds=(0,))
    assert out.verdict == "not applicable" and "sieve" in out.reason


# ---------------------------------------------------------------- mapping (fake DEM)
def test_mapping_reaches_the_dem_and_failed_seeds_are_skipped(recordings, component,
                                                              monkeypatch):
    from dem.errors import InstabilityError
    from multiscale import ensemble

    after = component.after.mean(axis=0) * 1e-3
    before = component.before.mean(axis=0) * 1e-3
    calls = []

    def fake_run_bed(config, material, strength, breakage, seed, **_):
        bed = dict(config["bed"])
        calls.append((seed, bed))
        if seed == 1 and bed["smallest_fragment_mm"] == 0.5:
            raise InstabilityError("fragments jammed")
        # the "mechanism" arm reproduces the recording, the base breaks nothing
        mass = after if bed["smallest_fragment_mm"] == 0.5 else before
        return SimpleNamespace(sieve=_sieve_of_masses(mass))

    monkeypatch.setattr(ensemble, "run_bed", fake_run_bed)
    setup = {**recordings["setup"]}
    setup["bed"] = {**setup.get("bed", {}), "n_particles": 40}
    out = confirm.confirm_with_dem(_report("fines_truncation"), recordings, setup,
                                   seeds=(0, 1), folder=builtin_recordings("peppercorn"))
    assert [(s, b["smallest_fragment_mm"]) for s, b in calls] == [(0, 1.0), (0, 0.5),
                                                                 (1, 1.0), (1, 0.5)]
    assert all(b["n_particles"] == 40 and b["compression_mm"] == 5.0 for _, b in calls)
    assert out.seeds == [0]
    assert any(r.get("error", "").startswith("InstabilityError") for r in out.per_seed)
    assert out.verdict == "confirmed" and out.gain > out.margin
    calls.clear()
    out = confirm.confirm_with_dem(_report("secondary_breakage"), recordings, setup,
                                   seeds=(0,), folder=builtin_recordings("peppercorn"))
    assert [b["secondary_breakage"] for _, b in calls] == [False, True]
    assert calls[1][1]["fragment_strength_exponent"] == 2.0
    assert out.verdict == "not confirmed"  # both arms are the no-breakage bed
    calls.clear()
    out = confirm.confirm_with_dem(_report("size_effect"), recordings, setup, seeds=(0,),
                                   folder=builtin_recordings("peppercorn"))
    assert len(calls) == 1 and out.verdict == "not applicable"
    assert np.isfinite(out.loglik_base) and not np.isfinite(out.loglik_mechanism)


# ---------------------------------------------------------------- one real DEM bed
def test_tiny_real_dem_bed_scores_both_arms(recordings):
    from multiscale.config import load_config

    config = load_config("peppercorn")
    config["bed"].update(die_diameter_mm=20.0)
    setup = {**recordings["setup"]}
    setup["bed"] = {**setup.get("bed", {}), "n_particles": 60, "compression_mm": 2.0,
                    "die_diameter_mm": 20.0}
    out = confirm.confirm_with_dem(_report("secondary_breakage"), recordings, setup,
                                   seeds=(0,), base_config=config,
                                   folder=builtin_recordings("peppercorn"))
    assert out.bed["n_particles"] == 60 and out.bed["die_diameter_mm"] == 20.0
    assert out.seeds == [0] or any("error" in r for r in out.per_seed)
    if out.seeds:
        assert np.isfinite(out.loglik_base) and np.isfinite(out.loglik_mechanism)
        assert out.verdict in ("confirmed", "not confirmed")
        assert {r["arm"] for r in out.per_seed} == {"base", "mechanism"}


# ---------------------------------------------------------------- wiring
def test_report_carries_the_confirmation_in_json_summary_and_dataset():
    import json

    from multiscale.cli import _parser
    from multiscale.diagnose import DemConfirmation, DiagnosisReport

    conf = DemConfirmation("secondary_breakage", "not confirmed", "gain +0.5",
                           loglik_base=-10.0, loglik_mechanism=-9.5, gain=0.5, margin=1.0,
                           seeds=[0])
    rep = DiagnosisReport("secondary_breakage", "sieve", {}, {}, {"loglik": 0.0, "aic": 0.0,
                          "n_located": 0}, {"loglik": 0.0, "aic": 0.0, "n_located": 0},
                          [], [], [], [], [], {"threshold": 1.0}, dem_confirmation=conf)
    d = rep.to_json_dict()
    assert d["dem_confirmation"]["verdict"] == "not confirmed"
    assert d["dem_confirmation"]["loglik_base"] == -10.0
    assert "DEM confirmation of secondary_breakage: not confirmed" in rep.summary()
    assert json.loads(rep.to_dataset().attrs["dem_confirmation"])["gain"] == 0.5
    rep.dem_confirmation = None
    assert rep.to_json_dict()["dem_confirmation"] is None
    args = _parser().parse_args(["diagnose", "folder", "--confirm-dem", "--dem-seeds", "2"])
    assert args.confirm_dem and args.dem_seeds == 2
    assert not _parser().parse_args(["diagnose", "folder"]).confirm_dem
