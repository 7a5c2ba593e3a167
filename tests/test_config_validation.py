"""Configurations are validated before any work starts: kinds, ranges, cross-key rules, names.

Every fault names its key as ``[section] key``; all faults of a file come in one error, one
line each, under the file name. The study name is the only part of an output path that comes
from a configuration, so ``../x`` is refused (through ``load_config`` and the command line).
"""

import copy
import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from multiscale import cli
from multiscale.config import BUILTIN, SCHEMA, load_config, validate
from multiscale.errors import MultiscaleError
from multiscale.materials import MATERIALS


def _toml(value) -> str:
    """A TOML literal for a Python value (enough for these tests)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def _write(path: Path, sections: dict) -> Path:
    lines = []
    for section, values in sections.items():
        lines.append(f"[{section}]")
        lines += [f"{json.dumps(k) if '.' in k else k} = {_toml(v)}" for k, v in values.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _faults(path, quick=False) -> list[str]:
    with pytest.raises(MultiscaleError) as info:
        load_config(path, quick=quick)
    text = str(info.value)
    first, *lines = text.splitlines()
    assert first.startswith(f"{path}: "), text
    return [line.strip() for line in lines]


def _override(tmp_path, key, value):
    section, _, name = key.partition(".")
    return _write(tmp_path / "study.toml", {section: {name: value}})


def test_builtin_configurations_are_valid():
    for name, config in BUILTIN.items():
        assert validate(copy.deepcopy(config)) == [], name
        quick = load_config(name, quick=True)
        assert validate(copy.deepcopy(quick)) == []
        assert quick["study"]["quick"] is True


def test_schema_lists_every_key_of_the_builtin_configuration():
    keys = {f"{s}.{k}" for s, values in BUILTIN["peppercorn"].items() if s != "quick"
            for k in values}
    assert keys == set(SCHEMA)
    assert set(BUILTIN["peppercorn"]["quick"]) <= set(SCHEMA)


def test_criteria_match_the_engine():
    from dem.breakage import CRITERIA

    config = copy.deepcopy(BUILTIN["peppercorn"])
    for criterion in CRITERIA:
        config["bed"]["criterion"] = criterion
        assert validate(copy.deepcopy(config)) == []
    config["bed"]["criterion"] = "median"
    assert any("[bed] criterion" in f for f in validate(config))


BAD = [
    ("study.name", "../x", "plain file name"),
    ("study.name", "..", "plain file name"),
    ("study.name", ".hidden", "plain file name"),
    ("study.name", "a/b", "plain file name"),
    ("study.name", "a\\b", "plain file name"),
    ("study.name", "", "plain file name"),
    ("study.name", "x" * 101, "plain file name"),
    ("study.name", 3, "must be a string"),
    ("study.material", "granite", "one of"),
    ("study.seed", -1, ">= 0"),
    ("study.seed", 1.5, "integer"),
    ("study.seed", True, "integer"),
    ("study.recordings", "  ", "empty"),
    ("fit.strength_form", "gamma", "one of"),
    ("fit.strength_method", "bayes", "one of"),
    ("fit.n_boot", -1, ">= 0"),
    ("fit.n_boot", False, "integer"),
    ("single.n_particles", 0, ">= 1"),
    ("single.platen_speed_m_s", 0.0, "> 0"),
    ("single.platen_speed_m_s", "fast", "number"),
    ("bed.n_particles", 300.0, "integer"),
    ("bed.n_particles", 0, ">= 1"),
    ("bed.d_min_mm", 0.0, "> 0"),
    ("bed.d_min_mm", 6.0, None),  # above d_max: the fault is d_max's (0 < d_min <= d_max)
    ("bed.d_max_mm", 3.0, "[bed] d_min_mm"),
    ("bed.die_diameter_mm", 5.15, "[bed] d_max_mm"),
    ("bed.compression_mm", 0, "> 0"),
    ("bed.platen_speed_m_s", -0.05, "> 0"),
    ("bed.compression_reference", "top", "one of"),
    ("bed.time_step_s", 0.0, "> 0"),
    ("bed.time_step_s", math.inf, "finite"),
    ("bed.time_step_s", math.nan, "finite"),
    ("bed.output_interval_s", 1e-6, "[bed] time_step_s"),
    ("bed.checkpoint_interval_s", -0.01, ">= 0"),
    ("bed.smallest_fragment_mm", 0.0, "> 0"),
    ("bed.smallest_fragment_mm", 3.34, "particle sizes"),
    ("bed.criterion", "median", "one of"),
    ("bed.secondary_breakage", 1, "true or false"),
    ("bed.fragment_strength_exponent", -1.0, ">= 0"),
    ("bed.fragment_strength_exponent", math.nan, "finite"),
    ("bed.speed_limit_m_s", 0, "> 0"),
    ("contact.density_kg_m3", 0.0, "> 0"),
    ("contact.restitution_particle", 0.0, "(0, 1]"),
    ("contact.restitution_wall", 1.5, "(0, 1]"),
    ("contact.friction_particle", -0.1, ">= 0"),
    ("contact.friction_wall", -math.inf, "finite"),
    ("sieve.apertures_mm", [], "at least one"),
    ("sieve.apertures_mm", [0.0, 1.0], "positive"),
    ("sieve.apertures_mm", [1.0, 1.0], "strictly increasing"),
    ("sieve.apertures_mm", [2.0, 1.0], "strictly increasing"),
    ("sieve.apertures_mm", [1.0, math.nan], "finite"),
    ("sieve.apertures_mm", [1.0, "2"], "list of numbers"),
    ("sieve.apertures_mm", 1.18, "list of numbers"),
    ("pbm.n_stages", 0, ">= 1"),
]


@pytest.mark.parametrize(("key", "value", "fragment"), BAD,
                         ids=[f"{k}={v!r}"[:40] for k, v, _ in BAD])
def test_one_fault_one_line_naming_the_key(tmp_path, key, value, fragment):
    path = _override(tmp_path, key, value)
    faults = _faults(path)
    assert len(faults) == 1, faults
    if fragment is None:  # the cross-key rule reports the other side of the pair
        assert faults[0].startswith("[bed] d_max_mm:"), faults
        return
    section, _, name = key.partition(".")
    assert faults[0].startswith(f"[{section}] {name}:"), faults
    assert fragment in faults[0], faults


def test_all_faults_of_a_file_in_one_error(tmp_path):
    path = _write(tmp_path / "many.toml", {
        "study": {"name": "../x", "seed": -3},
        "bed": {"n_particles": True, "time_step_s": math.nan, "n_partikles": 3},
        "sieve": {"apertures_mm": [3.0, 2.0]},
        "colour": {"red": 1},
    })
    faults = _faults(path)
    for label in ("[study] name", "[study] seed", "[bed] n_particles", "[bed] time_step_s",
                  "[bed] n_partikles", "[sieve] apertures_mm", "[colour]"):
        assert sum(f.startswith(label) for f in faults) == 1, (label, faults)
    assert len(faults) == 7


def test_numbers_may_be_integers_and_come_back_as_floats(tmp_path):
    path = _write(tmp_path / "ints.toml", {
        "bed": {"die_diameter_mm": 40, "compression_mm": 5, "speed_limit_m_s": 50},
        "sieve": {"apertures_mm": [1, 2, 4]},
    })
    config = load_config(path)
    assert config["bed"]["die_diameter_mm"] == 40.0
    assert isinstance(config["bed"]["die_diameter_mm"], float)
    assert all(isinstance(a, float) for a in config["sieve"]["apertures_mm"])
    assert isinstance(config["bed"]["n_particles"], int)


@pytest.mark.parametrize("name", ["peppercorn", "run-2.v1", "A_b", "x" * 100])
def test_safe_names_pass(tmp_path, name):
    assert load_config(_override(tmp_path, "study.name", name))["study"]["name"] == name


def test_quick_overrides_are_validated_once_applied(tmp_path):
    path = _write(tmp_path / "q.toml", {"quick": {"bed.n_particles": 0, "fit.n_boot": 10}})
    faults = _faults(path)
    assert len(faults) == 1 and faults[0].startswith("[bed] n_particles:"), faults
    assert "[quick]" in faults[0]
    # a combination only the overrides make impossible: d_min above the quick d_max
    path = _write(tmp_path / "q.toml", {"quick": {"bed.d_max_mm": 3.0}})
    assert [f[:15] for f in _faults(path, quick=True)] == ["[bed] d_max_mm:"]
    path = _write(tmp_path / "q.toml", {"quick": {"bed.n_partikles": 5, "quick.x": 1}})
    faults = _faults(path)
    assert len(faults) == 2 and all(f.startswith("[quick]") for f in faults), faults
    good = _write(tmp_path / "q.toml", {"quick": {"bed.die_diameter_mm": 30}})
    assert load_config(good, quick=True)["bed"]["die_diameter_mm"] == 30.0
    assert load_config(good)["bed"]["die_diameter_mm"] == 40.0


def test_a_material_without_defaults_must_give_every_key(tmp_path):
    assert "cane_sugar" in MATERIALS and "cane_sugar" not in BUILTIN
    path = _write(tmp_path / "sugar.toml", {"study": {"material": "cane_sugar"}})
    faults = _faults(path)
    assert len(faults) == len(SCHEMA) - 1 and all("missing" in f for f in faults)
    full = copy.deepcopy(BUILTIN["peppercorn"])
    full["study"].update(material="cane_sugar", name="sugar")
    config = load_config(_write(tmp_path / "sugar.toml", full))
    assert config["study"]["material"] == "cane_sugar"
    assert validate(copy.deepcopy(config)) == []


def test_study_argument_must_be_builtin_or_an_existing_toml(tmp_path):
    for bad in ("../x", "pepercorn", tmp_path / "missing.toml", tmp_path):
        with pytest.raises(MultiscaleError, match="neither a built-in study"):
            load_config(bad)
    other = tmp_path / "study.txt"
    other.write_text('[study]\nname = "x"\n')
    with pytest.raises(MultiscaleError, match=r"existing \.toml file"):
        load_config(other)


def test_output_name_outside_the_folder_is_refused_by_the_command_line(tmp_path, monkeypatch,
                                                                       capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["study", "../x"]) == 2
    assert "neither a built-in study" in capsys.readouterr().err
    path = _override(tmp_path, "study.name", "../x")
    assert cli.main(["study", str(path), "--quick"]) == 2
    err = capsys.readouterr().err
    assert "[study] name" in err and "../x" in err and str(path) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study.toml"]  # nothing written
    assert not (tmp_path.parent / "x").exists()


_WRONG = {
    "int": st.one_of(st.booleans(), st.floats(allow_nan=False), st.text(max_size=3)),
    "number": st.one_of(st.booleans(), st.text(max_size=3), st.just(math.nan),
                        st.just(math.inf), st.lists(st.floats(0, 1), max_size=2)),
    "str": st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans()),
    "bool": st.one_of(st.integers(0, 1), st.text(max_size=3), st.floats(allow_nan=False)),
    "numbers": st.one_of(st.floats(allow_nan=False), st.text(max_size=3),
                         st.lists(st.booleans(), min_size=1, max_size=3),
                         st.lists(st.just(math.inf), min_size=1, max_size=2)),
}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_value_of_the_wrong_kind_is_refused_naming_its_key(data):
    key = data.draw(st.sampled_from(sorted(SCHEMA)))
    value = data.draw(_WRONG[SCHEMA[key][0]])
    config = copy.deepcopy(BUILTIN["peppercorn"])
    section, _, name = key.partition(".")
    config[section][name] = value
    faults = validate(config)
    assert len(faults) == 1 and faults[0].startswith(f"[{section}] {name}:"), (key, faults)
