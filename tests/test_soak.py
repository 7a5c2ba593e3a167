"""The soak benchmark (studies/benchmarks/soak.py) on a tiny event target: the mass balance
after every event, the JSON keys, and a mass leak failing loudly."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def soak():
    path = ROOT / "studies" / "benchmarks" / "soak.py"
    spec = importlib.util.spec_from_file_location("soak_benchmark", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop(spec.name, None)


@pytest.fixture(scope="module")
def result(soak):
    return soak.soak(events=50, seed=1, progress=False, warm_up_events=3)  # one weak bed


def test_soak_checks_every_event_and_conserves_mass(result):
    assert result["events"] >= 50
    assert result["beds"] >= 1
    assert sum(b["events"] for b in result["per_bed"]) == result["events"]
    assert 0.0 <= result["max_mass_error"] <= 1e-12
    # an event never creates kinetic energy beyond the spin term (non-spinning: equal)
    assert result["max_delta_ke_J"] <= 1e-9
    # fragments start with at most the release bound of contact energy
    assert result["max_fragment_energy_over_bound"] <= 1.0 + 1e-6


def test_soak_json_keys(soak, capsys):
    assert soak.main(["--json", "--events", "20", "--seed", "2", "--no-progress",
                      "--warm-up-events", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("events", "max_mass_error", "max_energy_injection_J", "rss_growth_mb"):
        assert key in out
        assert math.isfinite(out[key]), key
    assert out["events"] >= 20
    assert out["max_mass_error"] <= 1e-12


def test_mass_leak_fails_loudly(soak):
    """The checker compares with its own initial mass: a bed whose mass is off by 1e-9 (as if
    an event had lost it) must raise at the first event."""
    from dem.breakage import BreakageHandler
    from dem.scenarios import load_packing

    packing = load_packing(soak.PACKING)
    sim, m0 = soak._bed_simulation(packing, 0.0)
    setup = soak.SoakSetup()
    handler = BreakageHandler(soak._model(setup, 0, 0.1)).attach(sim)
    stats = soak._new_stats()
    sim.break_handler = soak.CheckedHandler(handler, m0 * (1.0 + 1e-9), stats, target=10)
    sim.set_wall("platen", velocity=(0.0, 0.0, -soak.PLATEN_SPEED))
    with pytest.raises(Exception) as info:  # the event loop may wrap the handler's error
        sim.run(setup.compression / soak.PLATEN_SPEED, progress=False)
    failure = soak.mass_balance_failure(info.value)
    assert failure is not None and "mass error" in str(failure)
    assert stats["events"] == 1
    assert np.abs(stats["mass_error"][0]) == pytest.approx(1e-9, rel=1e-3)


def test_command_exits_non_zero_on_failure(soak, monkeypatch, capsys):
    monkeypatch.setattr(soak, "TOLERANCE", -1.0)  # every event fails
    assert soak.main(["--events", "5", "--no-progress", "--warm-up-events", "1"]) == 1
    assert "MASS BALANCE FAILED" in capsys.readouterr().err
