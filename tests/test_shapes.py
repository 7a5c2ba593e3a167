"""Recordings in the shapes labs keep them (tests/data/shapes/*/truth.json) and a real public
data set (Rae et al. 2020, Malsburg granite) read by the folder reader as they are.

Each ``truth.json`` states, per file, the kind it must be recognised as, its separator and
decimal mark, its labels and SI values at given (label, stage, aperture, index); a case
``"expect": "refuse"`` must be refused with a clear error or reported as not used.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from multiscale.errors import RecordingError
from multiscale.recordings import read_recording_folder

SHAPES = Path(__file__).parent / "data" / "shapes"
CASES = sorted(p.parent.name for p in SHAPES.glob("*/truth.json"))
MALSBURG = Path(__file__).parent / "data" / "rae2020" / "malsburg_granite"
DELIMITER = {",": "comma", ";": "semicolon", "\t": "tab", "\\t": "tab", "xlsx": "xlsx"}
DECIMAL = {".": "point", ",": "comma"}
LABEL = {"crushing": "particle_id", "curves": "particle_id", "fragments": "particle_id",
         "bed_curve": "test_id", "size_distribution": "test_id", "sieve": "test"}


def truth(case: str) -> dict:
    return json.loads((SHAPES / case / "truth.json").read_text(encoding="utf-8"))


def where(folder: Path, name: str) -> tuple[str, str | None]:
    """The report's file and sheet of a truth name (``recording.xlsx#crushing``: a sheet)."""
    file, _, sheet = name.partition("#")
    return str(folder / file), sheet or None


def where_text(folder: Path, name: str) -> str:
    """The name of a table in messages and ``report["kinds"]``."""
    file, sheet = where(folder, name)
    return f"{file} [sheet {sheet}]" if sheet else file


def table_files(spec: dict) -> dict:
    return {name: f for name, f in spec["files"].items() if name != "recording.toml"}


@pytest.fixture(scope="module")
def folders():
    """Each case's folder read once (the readers are deterministic)."""
    out = {}
    for case in CASES:
        if truth(case)["expect"] == "read":
            out[case] = read_recording_folder(SHAPES / case)
    return out


def entry_of(report: dict, folder: Path, name: str) -> dict:
    entries = [e for e in report["files"] if (e["file"], e.get("sheet")) == where(folder, name)
               or e["file"] == where_text(folder, name)]
    assert len(entries) == 1, (name, [e["file"] for e in report["files"]])
    return entries[0]


def variable(ds, quantity: str):
    """A quantity by its name, or a covariate by its file column (``Height``, ``σ``)."""
    if quantity in ds.variables:
        return ds[quantity]
    by_column = [v for v in ds.variables.values() if v.attrs.get("file_column") == quantity]
    if by_column:
        return by_column[0]
    # a header whose unit came from a units row: "Height" + "(mm)" -> file column
    # "Height (mm)", variable "height"
    words = "_".join(w for w in re.split(r"[^0-9a-zA-Zα-ωΑ-Ω]+",
                                         re.sub(r"\s*[(\[].*$", "", quantity).lower()) if w)
    assert words in ds.variables, (quantity, list(ds.variables))
    return ds[words]


def value_at(ds, kind: str, check: dict) -> float:
    """The SI value a check names: the ``index``-th row of its label (and stage)."""
    labels = ds[LABEL[kind]].values.astype(str)
    rows = labels == check["label"]
    if check.get("stage") is not None and "stage" in ds.coords and kind != "sieve":
        rows &= ds["stage"].values.astype(str) == check["stage"]
    idx = np.flatnonzero(rows)
    assert idx.size, (check, sorted(set(labels.tolist())))
    var = variable(ds, check["quantity"])
    return float(var.values[idx[check["index"] or 0]])


def sieve_value(ds, check: dict) -> float:
    """``mass_fraction_retained`` (mass on the aperture over the test's classes plus its
    unreported mass) or ``unreported_fraction`` of a (test, stage)."""
    block = ds.sel(test=check["label"], stage=check["stage"])
    mass = block["mass_retained"].values
    unreported = float(block["mass_unreported"].values) if "mass_unreported" in ds else 0.0
    unreported = 0.0 if math.isnan(unreported) else unreported
    total = float(np.nansum(mass)) + unreported
    if check["quantity"] == "unreported_fraction":
        return unreported / total
    assert check["quantity"] == "mass_fraction_retained", check
    at = np.flatnonzero(np.isclose(ds["aperture"].values, check["aperture_m"], rtol=1e-9,
                                   atol=0))
    assert at.size == 1, (check["aperture_m"], ds["aperture"].values)
    return float(mass[at[0]]) / total


def read_cases():
    return [c for c in CASES if truth(c)["expect"] == "read"]


def file_params(expect: str = "read"):
    return [pytest.param(c, name, id=f"{c}/{name}") for c in CASES
            if truth(c)["expect"] == expect for name in table_files(truth(c))]


# ----------------------------------------------------------------------------- shapes


def test_every_shape_has_a_truth():
    assert CASES and {p.name for p in SHAPES.iterdir() if p.is_dir()} == set(CASES)


@pytest.mark.parametrize(("case", "name"), file_params())
def test_file_is_recognised_as_its_kind(folders, case, name):
    folder, spec = SHAPES / case, table_files(truth(case))[name]
    report = folders[case]["report"]
    entry = entry_of(report, folder, name)
    if spec["kind"] == "ignore":
        assert entry["used"] is False, entry
        assert all(where_text(folder, name) not in files for files in report["kinds"].values())
        return
    assert entry["used"] is True, entry
    assert entry["kind"] == spec["kind"], entry.get("reason")
    assert entry["delimiter"] == DELIMITER[spec["delimiter"]]
    assert entry["decimal"] == DECIMAL[spec["decimal"]]
    assert entry["n_rows"] == spec["n_rows"]
    if spec.get("values"):
        assert entry["values"] == spec["values"]
    if spec.get("basis"):
        assert entry["basis"] == spec["basis"]
        assert folders[case][spec["kind"]].attrs["basis"] == spec["basis"]
    if spec.get("stage") and spec["kind"] == "sieve":
        assert entry["stages"] == [spec["stage"]]


@pytest.mark.parametrize(("case", "name"), [p for p in file_params()
                                            if table_files(truth(p.values[0]))[p.values[1]]
                                            ["kind"] != "ignore"])
def test_labels_are_the_files_text_labels(folders, case, name):
    folder, spec = SHAPES / case, table_files(truth(case))[name]
    entry = entry_of(folders[case]["report"], folder, name)
    labels = spec["labels"]
    assert entry["labels"]["n"] == len(labels)
    assert entry["labels"]["examples"] == labels[: len(entry["labels"]["examples"])]
    ds = folders[case][spec["kind"]]
    found = ds[LABEL[spec["kind"]]].values
    assert found.dtype.kind == "U"
    found = list(dict.fromkeys(found.tolist()))
    if len(folders[case]["report"]["kinds"][spec["kind"]]) == 1:
        assert found == labels  # in the order of first appearance, never sorted
    else:
        assert set(labels) <= set(found)


@pytest.mark.parametrize(("case", "name"), file_params())
def test_values_are_the_truths_si_values(folders, case, name):
    spec = table_files(truth(case))[name]
    if spec["kind"] == "ignore":
        return
    ds = folders[case][spec["kind"]]
    got = []
    for check in spec.get("checks", []):
        value = sieve_value(ds, check) if spec["kind"] == "sieve" else value_at(
            ds, spec["kind"], check)
        got.append((check["quantity"], check["label"], check.get("stage"),
                    check.get("aperture_m"), check.get("index"), value, check["value_si"]))
    wrong = [g for g in got if not math.isclose(g[5], g[6], rel_tol=1e-6, abs_tol=1e-15)]
    assert not wrong, wrong


@pytest.mark.parametrize(("case", "name"), [p for p in file_params() if "uncertainty" in
                                            table_files(truth(p.values[0]))[p.values[1]]])
def test_uncertainty_column_in_the_unit_of_its_quantity(folders, case, name):
    spec = table_files(truth(case))[name]
    u = spec["uncertainty"]
    ds = folders[case][spec["kind"]]
    for check in u["checks"]:
        value = value_at(ds, spec["kind"], {"quantity": u["column"], "label": check["label"],
                                            "index": 0})
        assert value == pytest.approx(check["value_si"], rel=1e-6), (u, check)


@pytest.mark.parametrize(("case", "name"), [p for p in file_params() if "join" in
                                            table_files(truth(p.values[0]))[p.values[1]]
                                            .get("diameter", "")])
def test_curve_diameter_is_joined_from_the_crushing_table(folders, case, name):
    spec = table_files(truth(case))[name]
    curves, crushing = folders[case]["curves"], folders[case]["crushing"]
    lookup = dict(zip(crushing.particle_id.values.tolist(), crushing.diameter.values.tolist(),
                      strict=True))
    ids = curves.particle_id.values
    for label in spec["labels"]:
        assert label in lookup, (label, sorted(lookup))
        np.testing.assert_allclose(curves.diameter.values[ids == label], lookup[label],
                                   rtol=1e-12)
    assert curves.diameter.attrs.get("joined_from")


@pytest.mark.parametrize("case", read_cases())
def test_recording_toml_is_the_setup_not_a_table(folders, case):
    folder = SHAPES / case
    report = folders[case]["report"]
    assert all(Path(e["file"]).name != "recording.toml" for e in report["files"])
    if (folder / "recording.toml").exists():
        assert report["setup"]["file"] == str(folder / "recording.toml")
        assert folders[case]["setup"]


@pytest.mark.parametrize("case", [c for c in CASES if truth(c)["expect"] == "refuse"])
def test_ambiguous_files_are_refused_or_not_used(tmp_path, case):
    """An ambiguous decimal mark is refused naming the file and the decimal mark; a table
    that fits two kinds equally is reported as not used, naming the candidates."""
    spec = truth(case)
    with pytest.raises(RecordingError) as whole:
        read_recording_folder(SHAPES / case)
    assert str(SHAPES / case) in str(whole.value)
    for name, f in table_files(spec).items():
        alone = tmp_path / name.removesuffix(".csv")
        alone.mkdir()
        shutil.copy(SHAPES / case / name, alone / name)
        if f["decimal"] == "ambiguous":
            with pytest.raises(RecordingError) as err:
                read_recording_folder(alone)
            message = str(err.value)
            assert str(alone / name) in message
            assert "decimal" in message and "thousands" in message
            assert f'[file."{name}"]' in message  # the hint: state it in recording.toml
        elif f["kind"] == "ambiguous":
            out = read_recording_folder(alone)
            entry = entry_of(out["report"], alone, name)
            assert entry["used"] is False
            assert set(f["candidate_kinds"]) <= set(entry["candidates"])
            assert not set(f["candidate_kinds"]) & set(out)
            assert any("not used" in w and name in w for w in out["report"]["warnings"])
            # recording.toml settles it
            (alone / "recording.toml").write_text(f'[file."{name}"]\nkind = "bed_curve"\n')
            out = read_recording_folder(alone)
            assert out["bed_curve"].test_id.values.tolist().count(f["labels"][0]) > 0
            assert list(dict.fromkeys(out["bed_curve"].test_id.values.tolist())) == f["labels"]


# ----------------------------------------------------------------------------- Malsburg granite


@pytest.fixture(scope="module")
def malsburg():
    return read_recording_folder(MALSBURG)


def rows_of(path: Path) -> list[dict]:
    lines = [t for t in path.read_text(encoding="utf-8").splitlines() if not t.startswith("#")]
    return list(csv.DictReader(lines))


def test_malsburg_files_are_recognised(malsburg):
    report = malsburg["report"]
    kinds = {Path(e["file"]).name: (e["kind"], e["used"]) for e in report["files"]}
    assert kinds == {"strength_tests.csv": ("crushing", True), "sieve_wide.csv": ("sieve", True)}
    sieve = entry_of(report, MALSBURG, "sieve_wide.csv")
    assert sieve["shape"] == "wide" and sieve["values"] == "percent_retained"


def test_malsburg_strength_tests(malsburg):
    rows = rows_of(MALSBURG / "strength_tests.csv")
    ds = malsburg["crushing"]
    assert ds.sizes["test"] == 21 == len(rows)
    assert ds.particle_id.dtype.kind == "U"
    assert ds.particle_id.values.tolist() == [r["specimen"] for r in rows]
    assert ds.particle_id.values[0] == "MbG-QS-002"
    np.testing.assert_allclose(ds.diameter, [float(r["diameter_mm"]) * 1e-3 for r in rows],
                               rtol=1e-12)
    np.testing.assert_allclose(ds.crushing_force, [float(r["peak_force_N"]) for r in rows],
                               rtol=1e-12)
    assert {r["failed"] for r in rows} == {"Y"}
    assert ds.broken.values.tolist() == [1] * 21
    assert ds.strain_rate.attrs["units"] == "s-1"
    np.testing.assert_allclose(ds.strain_rate, [float(r["strain_rate_1_s"]) for r in rows],
                               rtol=1e-12)
    np.testing.assert_allclose(ds.length, [float(r["length_mm"]) * 1e-3 for r in rows],
                               rtol=1e-12)
    assert ds.method.values.tolist() == [r["method"] for r in rows]


APERTURES_MM = [16, 6.3, 2, 1, 0.63, 0.4, 0.2, 0.125]


def test_malsburg_wide_sieve_table(malsburg):
    rows = rows_of(MALSBURG / "sieve_wide.csv")
    classes = [h for h in rows[0] if "s" in h and "(mm)" in h]
    assert len(classes) == 8
    ds = malsburg["sieve"]
    assert ds.test.values.tolist() == [r["specimen"] for r in rows]
    assert ds.sizes["test"] == 16
    assert ds.stage.values.tolist() == ["after"]
    np.testing.assert_allclose(ds.aperture, np.array(APERTURES_MM) * 1e-3, rtol=1e-12)
    assert ds.mass_retained.attrs["units"] == "kg"
    for r in rows:
        recovered = float(r["mass_recovered_g"]) * 1e-3
        expect = [float(r[c]) / 100 * recovered for c in classes]
        np.testing.assert_allclose(ds.mass_retained.sel(test=r["specimen"], stage="after"),
                                   expect, rtol=1e-9, atol=1e-15)
        # the classes as given (they sum to 100 % within rounding), nothing renormalised
        got = ds.mass_retained.sel(test=r["specimen"], stage="after").sum().item()
        total = sum(float(r[c]) for c in classes) / 100
        assert 0.98 < total < 1.01  # the data: 98.29 % (MbG-SHPB-015) to 100.57 %
        assert got == pytest.approx(total * recovered, rel=1e-9)
        if "mass_unreported" in ds:
            unreported = ds.mass_unreported.sel(test=r["specimen"], stage="after").item()
            assert unreported == pytest.approx(max(0.0, 1 - total) * recovered, rel=1e-9,
                                               abs=1e-15)


def test_malsburg_diagnosis_runs(malsburg):
    from multiscale.diagnose import diagnose

    report = diagnose(MALSBURG, n_boot=3)
    assert report is not None
    assert report.understanding is not None
    assert {Path(e["file"]).name for e in report.understanding["files"]} == {
        "strength_tests.csv", "sieve_wide.csv"}
