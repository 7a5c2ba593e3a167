"""Parser of the LIGGGHTS benchmark (studies/benchmarks/liggghts_rate.py) on a captured log.

No LIGGGHTS needed: the excerpt in tests/data is cut from a real ``bed.in`` log of
LIGGGHTS-PUBLIC 3.8.0 (Debian package).
"""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXCERPT = (Path(__file__).parent / "data" / "liggghts_log_excerpt.txt").read_text()


def _load():
    path = ROOT / "studies" / "benchmarks" / "liggghts_rate.py"
    spec = importlib.util.spec_from_file_location("liggghts_rate", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


lr = _load()


def test_parse_loop_times_finds_each_phase_with_its_announced_steps():
    runs = lr.parse_loop_times(EXCERPT)
    assert [r["phase"] for r in runs] == ["A", "B", "C"]
    # the step counts the input announces in its PHASE_X_BEGIN prints
    announced = {
        m.group(1): int(m.group(2))
        for m in re.finditer(r"^PHASE_([A-C])_BEGIN \w+ steps (\d+)", EXCERPT, re.MULTILINE)
    }
    assert {r["phase"]: r["steps"] for r in runs} == announced
    assert all(r["atoms"] == 300 and r["procs"] == 1 for r in runs)
    assert all(r["loop_time"] > 0 for r in runs)
    # loop time agrees with the CPU column of the last thermo line before it (same run, to 1e-4 s)
    for r in runs:
        head = EXCERPT[: EXCERPT.index(f"Loop time of {r['loop_time']:g}")]
        last_thermo = [ln for ln in head.splitlines() if re.match(r"^\s+\d+\s+300\s", ln)][-1]
        assert float(last_thermo.split()[-1]) == pytest.approx(r["loop_time"], abs=1e-4)


def test_phase_rates_are_atoms_times_steps_over_loop_time():
    runs = lr.parse_loop_times(EXCERPT)
    rates = lr.phase_rates(runs)
    b, c = runs[1], runs[2]
    assert rates["settle_particle_steps_per_s"] * b["loop_time"] == pytest.approx(
        b["atoms"] * b["steps"], rel=1e-12
    )
    assert rates["compress_particle_steps_per_s"] * c["loop_time"] == pytest.approx(
        c["atoms"] * c["steps"], rel=1e-12
    )


def test_phase_rates_refuses_a_log_without_compression():
    cut = EXCERPT[: EXCERPT.index("PHASE_C_BEGIN")]
    with pytest.raises(RuntimeError, match="compression"):
        lr.phase_rates(lr.parse_loop_times(cut))


def test_parse_without_phase_markers_and_version():
    text = "Loop time of 1.5e-01 on 1 procs for 1000 steps with 1 atoms\n"
    assert lr.parse_loop_times(text) == [
        {"loop_time": 0.15, "procs": 1, "steps": 1000, "atoms": 1, "phase": None,
         "sections": {}}
    ]
    assert lr.parse_version(EXCERPT) == "LIGGGHTS-PUBLIC 3.8.0"
    assert lr.parse_version(text) is None


def test_missing_binary_gives_install_hint(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(RuntimeError, match="apt-get install -y liggghts"):
        lr.find_binary()


def test_reference_dir_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(lr.ENV_REFERENCE, str(tmp_path))
    with pytest.raises(RuntimeError, match="bed.in"):
        lr.find_reference_dir()
    (tmp_path / "bed.in").write_text("")
    (tmp_path / "platen.stl").write_text("")
    assert lr.find_reference_dir() == tmp_path


@pytest.mark.parametrize("name, procs", [("liggghts_tiles30k_1rank.log", 1),
                                         ("liggghts_tiles30k_2ranks.log", 2)])
def test_time_breakdown_adds_up_to_the_loop_time(name, procs):
    """Screen output of ``tiles30k.in -var NSTEP 2000`` (LIGGGHTS 3.8, Debian), as captured."""
    text = (Path(__file__).parent / "data" / name).read_text()
    loops = lr.parse_loop_times(text)
    assert [r["procs"] for r in loops] == [procs, procs]
    for r in loops:
        assert set(r["sections"]) == {"pair", "neigh", "comm", "outpt", "other"}
        # six printed digits each: the five sections sum to the loop time within rounding
        assert sum(r["sections"].values()) == pytest.approx(r["loop_time"], rel=1e-5)


def test_time_breakdown_of_the_bed_excerpt_has_only_what_it_prints():
    runs = lr.parse_loop_times(EXCERPT)
    assert [set(r["sections"]) for r in runs] == [{"pair"}] * 3
    assert runs[1]["sections"]["pair"] == pytest.approx(6.26906)
