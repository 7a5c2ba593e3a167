"""Every reader fed generated garbage: a valid result or the package's own error, never a
traceback, and the error names the file and, for a fault on one line, that line.

The garbage is built from a valid file of each kind (DESIGN.md, "Recording formats"): other
separators, byte-order marks, UTF-16, line endings, unknown or mixed units, empty and
header-only files, huge numbers, NaN/Inf/blank cells, duplicated and missing columns, an
Excel units row under the header, truncated lines, binary junk, a folder or a missing path.
``tests/test_recordings.py`` fuzzes random bytes and random cells; these tests know what
each mutation must give (the fault, its line, or the same SI result).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dem.errors import DemInputError
from dem.scenarios import load_packing
from multiscale.archive import read_archive, read_dataset, write_archive, write_dataset
from multiscale.errors import MultiscaleError, RecordingError
from multiscale.recordings import (
    read_bed_curve,
    read_crushing,
    read_curves,
    read_fragments,
    read_netcdf,
    read_recording_folder,
    read_setup,
    read_sieve,
)


def fuzz(n: int):
    """Derandomized (same examples every run), fast enough for the default suite. Function
    fixtures (capsys, monkeypatch) are shared by the examples on purpose: each example reads
    and clears capsys itself, and the monkeypatched guard is the same for all."""
    return settings(
        max_examples=n,
        derandomize=True,
        deadline=None,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.filter_too_much,
            HealthCheck.function_scoped_fixture,
        ],
    )


# ----------------------------------------------------------------------------- valid files

VALID = {
    "crushing": "# material: peppercorn\n# apparatus: TA XTPlus\n"
    "particle_id,diameter_mm,crushing_force_N,broken,preload_N,depth_mm,operator\n"
    "1,4.10,55.20,1,0.5,1,ann\n2,4.20,60.10,1,0.4,2,bob\n3,4.30,12.00,0,1.5,3,ann\n"
    "4,3.90,70.00,1,2.0,4,bob\n5,4.05,41.50,1,0.1,5,ann\n",
    "fragments": "# material: peppercorn\nparticle_id,parent_diameter_mm,fragment_size_mm\n"
    "1,4.2,3.1\n1,4.2,2.5\n1,4.2,1.2\n2,3.9,1.8\n2,3.9,1.1\n",
    "curves": "particle_id,time_s,displacement_mm,force_N,diameter_mm,loading_rate_mm_s\n"
    "1,0,0,0,4.1,1\n1,0.1,0.1,0.5,4.1,1\n1,0.2,0.2,1.6,4.1,1\n"
    "2,0,0,-0.01,3.8,1\n2,0.1,0.1,0.7,3.8,1\n2,0.2,0.2,2.2,3.8,1\n",
    "sieve": "# material: peppercorn\ntest_id,stage,aperture_mm,mass_g,layer,compression_mm\n"
    "1,before,4.75,10,1,5\n1,before,3.35,5,1,5\n1,before,0,0.1,1,5\n"
    "1,after,4.75,8,1,5\n1,after,3.35,6,1,5\n1,after,0,1.1,1,5\n",
    "bed_curve": "test_id,displacement_mm,force_N,base_force_N\n"
    "1,0,0,0\n1,0.5,8,7.5\n1,1,20,19\n2,0,0.02,0\n2,1,18,17\n",
}
READERS = {
    "crushing": read_crushing,
    "fragments": read_fragments,
    "curves": read_curves,
    "sieve": read_sieve,
    "bed_curve": read_bed_curve,
}
#: columns whose cells are required numbers (a NaN/Inf/blank there is an error on its line);
#: ``broken`` is a flag (1/0, Y/N, yes/no, true/false), which none of BAD_NUMBERS is
REQUIRED_NUMBERS = {
    "crushing": ["diameter_mm", "crushing_force_N", "broken"],
    "fragments": ["parent_diameter_mm", "fragment_size_mm"],
    "curves": ["time_s", "displacement_mm", "force_N", "diameter_mm"],
    "sieve": ["aperture_mm", "mass_g"],
    "bed_curve": ["displacement_mm", "force_N", "base_force_N"],
}
#: the label column of each kind: text, any non-blank string is a label
LABELS = {"crushing": "particle_id", "fragments": "particle_id", "curves": "particle_id",
          "sieve": "test_id", "bed_curve": "test_id"}
#: the coordinate the labels end up in
LABEL_COORD = {"crushing": "particle_id", "fragments": "particle_id",
               "curves": "particle_id", "sieve": "test", "bed_curve": "test_id"}
#: columns a reader cannot do without (a sieve table without a stage column is one stage)
REQUIRED = {
    "crushing": ["particle_id", "diameter_mm", "crushing_force_N"],
    "fragments": ["particle_id", "parent_diameter_mm", "fragment_size_mm"],
    "curves": ["time_s", "displacement_mm", "force_N"],
    "sieve": ["test_id", "aperture_mm", "mass_g"],
    "bed_curve": ["test_id", "displacement_mm", "force_N"],
}
#: numeric covariates of the valid files where an empty or "nan" cell is a missing value
COVARIATES = {"crushing": ["preload_N", "depth_mm"], "curves": ["loading_rate_mm_s"]}
#: the required variables of each kind that must come out finite in a valid result
FINITE = {
    "crushing": ["diameter", "crushing_force"],
    "fragments": ["parent_diameter", "fragment_size"],
    "curves": ["time", "displacement", "force"],
    "sieve": [],
    "bed_curve": ["displacement", "force"],
}
#: optional variables: finite when their column is there, absent (or all NaN) otherwise
OPTIONAL = {"curves": ["diameter"], "bed_curve": ["base_force"]}
UNITS = re.compile(r"_(mm|um|m|N|kN|mN|g|kg|mg|s|ms|min|mm_s|m_s|mm_min)$")


def split(text: str):
    """(metadata lines, header fields, rows of fields) of a valid file."""
    lines = text.splitlines()
    meta = [line for line in lines if line.startswith("#")]
    body = [line.split(",") for line in lines if not line.startswith("#")]
    return meta, body[0], body[1:]


def join(meta, header, rows) -> str:
    return "\n".join(meta + [",".join(header)] + [",".join(r) for r in rows]) + "\n"


def header_line(kind: str) -> int:
    return len(split(VALID[kind])[0]) + 1


# ----------------------------------------------------------------------------- oracles


def outcome(reader, path, exc=RecordingError):
    """The reader's result, or its error after checking that the error names the file and a
    line that exists. Any other exception type fails the test (it propagates)."""
    try:
        return reader(path)
    except exc as err:
        message = str(err)
        assert str(path) in message, message
        where = Path(getattr(err, "path", path))  # a folder reader names the file inside
        # lines as the reader counts them: CR, LF and CRLF all end a line
        raw = where.read_bytes().replace(b"\r\n", b"\n").replace(b"\r", b"\n") \
            if where.is_file() else b""
        n_lines = raw.count(b"\n") + 1 if where.is_file() else 0
        line = getattr(err, "line", None)
        if line is None:
            found = re.search(r", line (\d+):", message)
            line = int(found.group(1)) if found else None
        if line is not None:
            assert f"line {line}" in message
            assert 1 <= line <= n_lines, (line, n_lines, message)
        return err


def fails(reader, path, line=None, words=(), exc=RecordingError):
    """The reader must refuse the file, naming it, the line (when given) and ``words``."""
    result = outcome(reader, path, exc)
    assert isinstance(result, exc), f"{path.name} was accepted:\n{path.read_bytes()[:300]!r}"
    message = str(result)
    if line is not None:
        assert f"{path}, line {line}:" in message, message
    for word in words:
        assert word.lower() in message.lower(), (word, message)
    return result


def sane(kind: str, ds: xr.Dataset) -> None:
    """A valid result is in SI with finite required values and no unit column read as text."""
    assert isinstance(ds, xr.Dataset)
    for name in FINITE[kind]:
        assert np.isfinite(ds[name].values).all(), name
    for name in OPTIONAL.get(kind, []):
        if name in ds:
            finite = np.isfinite(ds[name].values)
            assert finite.all() or not finite.any(), name
    for name, var in ds.variables.items():
        column = var.attrs.get("file_column", "")
        if UNITS.search(column):
            assert var.dtype.kind == "f", (name, column, var.dtype)


def same(a: xr.Dataset, b: xr.Dataset) -> None:
    for name in a.variables:
        if name == "source_file":
            continue
        xr.testing.assert_identical(
            a[name].reset_coords(drop=True), b[name].reset_coords(drop=True)
        )


def write(folder, name: str, data: bytes | str):
    path = folder / name
    path.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    return path


KINDS = sorted(VALID)


# ----------------------------------------------------------------------------- encodings


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(
    "encode",
    [
        lambda t: b"\xef\xbb\xbf" + t.encode(),
        lambda t: t.replace("\n", "\r\n").encode(),
        lambda t: t.replace("\n", "\r").encode(),
        lambda t: b"\xef\xbb\xbf" + t.replace("\n", "\r\n").encode(),
        lambda t: t.replace(",", " , ").encode(),
        lambda t: t.replace("\n", "\n\n").encode(),
    ],
    ids=["bom", "crlf", "cr", "bom_crlf", "spaces", "blank_lines"],
)
def test_harmless_encodings_give_the_same_result(tmp_path, kind, encode):
    reference = READERS[kind](write(tmp_path, "a.csv", VALID[kind]))
    result = READERS[kind](write(tmp_path, "b.csv", encode(VALID[kind])))
    same(reference, result)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("codec", ["utf-16", "utf-16-le", "utf-16-be"])
def test_utf16_gives_the_same_result(tmp_path, kind, codec):
    """A spreadsheet's "Unicode text" (UTF-16, with or without a byte-order mark) is decoded."""
    reference = READERS[kind](write(tmp_path, "a.csv", VALID[kind]))
    result = READERS[kind](write(tmp_path, f"{kind}.csv", VALID[kind].encode(codec)))
    same(reference, result)


def test_utf16_that_does_not_decode_is_refused(tmp_path):
    raw = VALID["crushing"].encode("utf-16") + b"\x00\xd8"  # a lone surrogate at the end
    fails(read_crushing, write(tmp_path, "crushing.csv", raw), 1, ["UTF-16"])


def decimal_comma(text: str, sep: str) -> str:
    """The file with ``sep`` between fields and a decimal comma in every number."""
    return "\n".join(line if line.startswith("#") else
                     sep.join(c.replace(".", ",") for c in line.split(","))
                     for line in text.splitlines()) + "\n"


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("sep", [";", "\t"])
@pytest.mark.parametrize("comma", [False, True], ids=["point", "comma"])
def test_semicolon_and_tab_files_give_the_same_result(tmp_path, kind, sep, comma):
    """Separator detected per file; a decimal comma where the separator is not a comma."""
    reference = READERS[kind](write(tmp_path, "a.csv", VALID[kind]))
    text = decimal_comma(VALID[kind], sep) if comma else VALID[kind].replace(",", sep)
    assert ("," in text) == comma
    report: dict = {}
    result = READERS[kind](write(tmp_path, f"{kind}.csv", text), report=report)
    same(reference, result)
    assert report["delimiter"] == {";": "semicolon", "\t": "tab"}[sep]
    assert report["decimal"] == ("comma" if comma else "point")


@pytest.mark.parametrize("kind", KINDS)
def test_other_separators_are_refused_with_a_hint(tmp_path, kind):
    path = write(tmp_path, f"{kind}.csv", VALID[kind].replace(",", "|"))
    fails(READERS[kind], path, header_line(kind), ["'|'", "delimiter", "recording.toml"])


def test_mixed_decimal_marks_are_refused_with_a_hint(tmp_path):
    text = decimal_comma(VALID["crushing"], ";").replace("4,20", "4.20")
    path = write(tmp_path, "crushing.csv", text)
    fails(read_crushing, path, None, ["decimal comma", "decimal point", "[file.\"crushing.csv\"]",
                                      "decimal ="])
    # stating it in recording.toml settles it: decimal commas read, "4.20" still a number
    (tmp_path / "recording.toml").write_text('[file."crushing.csv"]\ndecimal = ","\n')
    out = read_recording_folder(tmp_path)
    np.testing.assert_allclose(out["crushing"].diameter, [4.1e-3, 4.2e-3, 4.3e-3, 3.9e-3,
                                                          4.05e-3], rtol=1e-12)
    np.testing.assert_allclose(out["crushing"].crushing_force, [55.2, 60.1, 12, 70, 41.5])
    assert out["report"]["files"][0]["decimal"] == "comma"


@pytest.mark.parametrize("kind", KINDS)
def test_empty_header_only_folder_and_missing_path(tmp_path, kind):
    reader = READERS[kind]
    fails(reader, write(tmp_path, "empty.csv", b""), None, ["no header"])
    fails(reader, write(tmp_path, "blank.csv", b"\n \n\r\n"), None, ["no header"])
    meta, header, _ = split(VALID[kind])
    fails(reader, write(tmp_path, "header.csv", join(meta, header, [])), None, ["need at least"])
    fails(reader, tmp_path, None, ["cannot read"])
    fails(reader, tmp_path / "nope.csv", None, ["cannot read"])


# ----------------------------------------------------------------------------- cells


BAD_NUMBERS = ["nan", "NaN", "-nan", "inf", "-Infinity", "1e400", "-1e400", "", " ", "1_0",
               "\u0661", "0x10", "1,5", "4.1.2", "--1", "n/a", "#N/A", "#VALUE!"]


@pytest.mark.parametrize("kind", KINDS)
@fuzz(30)
@given(data=st.data())
def test_any_non_blank_label_is_text_blank_is_refused(tmp_path_factory, kind, data):
    """Labels are text: ``nan``, ``1,5``, ``#N/A`` are labels; a blank one is a fault."""
    meta, header, rows = split(VALID[kind])
    column = LABELS[kind]
    r = data.draw(st.integers(0, len(rows) - 1))
    cell = data.draw(st.sampled_from(BAD_NUMBERS + ["MbG-QS-002", "pepper 17", "007"]))
    rows[r][header.index(column)] = f'"{cell}"' if "," in cell else cell
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", join(meta, header, rows))
    if not cell.strip():
        fails(READERS[kind], path, header_line(kind) + 1 + r, [column, "empty label"])
        return
    if kind == "fragments":  # the row now makes its own particle of one fragment
        fails(READERS[kind], path, None, ["too few fragments"])
        return
    ds = READERS[kind](path)
    labels = ds[LABEL_COORD[kind]].values
    assert labels.dtype.kind == "U"
    assert cell in labels.tolist()
    if kind != "sieve":  # one label per row, in the file's order
        expect = [row[header.index(column)] for row in rows]
        expect[r] = cell
        assert labels.tolist() == expect


@pytest.mark.parametrize("kind", KINDS)
@fuzz(50)
@given(data=st.data())
def test_bad_required_number_is_refused_on_its_line(tmp_path_factory, kind, data):
    meta, header, rows = split(VALID[kind])
    column = data.draw(st.sampled_from(REQUIRED_NUMBERS[kind]))
    r = data.draw(st.integers(0, len(rows) - 1))
    cell = data.draw(st.sampled_from(BAD_NUMBERS))
    rows[r][header.index(column)] = f'"{cell}"' if "," in cell else cell
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", join(meta, header, rows))
    fails(READERS[kind], path, header_line(kind) + 1 + r, [column])


@pytest.mark.parametrize("kind", sorted(COVARIATES))
@fuzz(80)
@given(data=st.data())
def test_covariates_missing_is_nan_infinite_or_text_is_refused(tmp_path_factory, kind, data):
    meta, header, rows = split(VALID[kind])
    column = data.draw(st.sampled_from(COVARIATES[kind]))
    r = data.draw(st.integers(0, len(rows) - 1))
    cell = data.draw(st.sampled_from(["", "nan", "NaN", "inf", "-inf", "1e400", "abc", "1_0"]))
    rows[r][header.index(column)] = cell
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", join(meta, header, rows))
    if cell.lower() in ("", "nan"):
        ds = READERS[kind](path)
        name = UNITS.sub("", column)
        values = ds[name].values
        assert np.isnan(values[r]) and np.isfinite(np.delete(values, r)).all()
    else:
        fails(READERS[kind], path, header_line(kind) + 1 + r, [column])


HUGE = ["1e308", "-1e308", "1.7976931348623157e308", "9" * 400, "1e-320", "0." + "0" * 400 + "1"]


@pytest.mark.parametrize("kind", KINDS)
@fuzz(50)
@given(data=st.data())
def test_huge_and_tiny_numbers_give_a_result_or_a_fault(tmp_path_factory, kind, data):
    meta, header, rows = split(VALID[kind])
    c = data.draw(st.integers(0, len(header) - 1))
    r = data.draw(st.integers(0, len(rows) - 1))
    unit = data.draw(st.sampled_from(["", "kN", "kg", "m", "min"]))
    rows[r][c] = data.draw(st.sampled_from(HUGE))
    if unit and UNITS.search(header[c]):
        header[c] = UNITS.sub("_" + unit, header[c])
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", join(meta, header, rows))
    result = outcome(READERS[kind], path)
    if isinstance(result, xr.Dataset):
        sane(kind, result)


# ----------------------------------------------------------------------------- header


#: dimension of the file units of the valid files
SUFFIX_DIMENSION = {"mm": "length", "N": "force", "g": "mass", "s": "time", "mm_s": "speed"}
#: unit symbols a suffix may use (units.SUFFIX_SYMBOLS), with dimension and SI factor
SYMBOL_UNITS = {"in": ("length", 0.0254), "cm": ("length", 0.01),
                "mm_h": ("speed", 1e-3 / 3600), "N_m": ("stiffness", 1.0)}
#: words after an underscore that are no unit symbol: part of the column's name
NOT_SYMBOLS = ["furlong", "inch", "MM", "Mm", "lb", "ft"]
#: required quantities (with a unit) of each kind, by their file column
REQUIRED_QUANTITY = {
    "crushing": {"diameter_mm": "diameter", "crushing_force_N": "crushing_force"},
    "fragments": {"parent_diameter_mm": "parent_diameter", "fragment_size_mm": "fragment_size"},
    "curves": {"time_s": "time", "displacement_mm": "displacement", "force_N": "force"},
    "sieve": {"aperture_mm": "aperture", "mass_g": "mass"},
    "bed_curve": {"displacement_mm": "displacement", "force_N": "force"},
}


@pytest.mark.parametrize("kind", KINDS)
@fuzz(60)
@given(data=st.data())
def test_unit_suffixes_known_wrong_or_no_unit(tmp_path_factory, kind, data):
    """A suffix that is a unit symbol is read in that unit (refused naming the column when
    its dimension is wrong); a word that is no unit symbol is part of the column's name
    (``depth_furlong`` is a covariate named so, ``force_lb`` leaves force missing); no
    suffix on a quantity with a unit is refused naming the column."""
    meta, header, rows = split(VALID[kind])
    folder = tmp_path_factory.mktemp(kind)
    reference = READERS[kind](write(folder, "a.csv", VALID[kind]))
    with_unit = [h for h in header if UNITS.search(h)]
    column = data.draw(st.sampled_from(with_unit))
    unit = data.draw(st.sampled_from([*NOT_SYMBOLS, *SYMBOL_UNITS, ""]))
    suffix = UNITS.search(column).group(1)
    bad = UNITS.sub("_" + unit if unit else "", column)
    header[header.index(column)] = bad
    path = write(folder, f"{kind}.csv", join(meta, header, rows))
    quantity = UNITS.sub("", column)
    required = REQUIRED_QUANTITY[kind].get(column)
    if unit == "":
        fails(READERS[kind], path, header_line(kind), [repr(bad), "needs a unit"])
    elif unit in SYMBOL_UNITS and SYMBOL_UNITS[unit][0] != SUFFIX_DIMENSION[suffix]:
        fails(READERS[kind], path, header_line(kind), [repr(bad), SYMBOL_UNITS[unit][0]])
    elif unit in SYMBOL_UNITS and column == "fragment_size_mm":  # 3.1 cm from a 4.2 mm parent
        fails(READERS[kind], path, header_line(kind) + 1, [f"{bad} =", "parent diameter"])
    elif unit in SYMBOL_UNITS:  # the same quantity in another unit of its dimension
        ds = READERS[kind](path)
        name = "aperture" if quantity == "aperture" else (required or quantity)
        name = "mass_retained" if name == "mass" else name
        file_factor = {"mm": 1e-3, "mm_s": 1e-3}[suffix]
        np.testing.assert_allclose(ds[name].values,
                                   reference[name].values * SYMBOL_UNITS[unit][1] / file_factor,
                                   rtol=1e-12)
    elif required is not None:
        fails(READERS[kind], path, header_line(kind), ["missing column", required])
    else:  # an optional quantity or a covariate: kept as a covariate of the column's name
        ds = READERS[kind](path)
        name = bad.lower()
        assert ds[name].attrs["file_column"] == bad and ds[name].attrs["units"] == "1"
        original = reference[quantity]
        np.testing.assert_allclose(ds[name].values * {"mm": 1e-3, "N": 1.0, "mm_s": 1e-3}[suffix],
                                   original.values, rtol=1e-12)
        assert quantity not in ds or not np.isfinite(ds[quantity].values).any()


@pytest.mark.parametrize("kind", KINDS)
def test_bracket_unit_pint_cannot_read_is_refused_naming_the_column(tmp_path, kind):
    meta, header, rows = split(VALID[kind])
    column = next(h for h in header if UNITS.search(h))
    bad = UNITS.sub("", column) + " (zorks)"
    header[header.index(column)] = bad
    path = write(tmp_path, f"{kind}.csv", join(meta, header, rows))
    fails(READERS[kind], path, header_line(kind), [repr(bad), "'zorks'", "not understood"])


@pytest.mark.parametrize("kind", KINDS)
@fuzz(80)
@given(data=st.data())
def test_duplicated_column_is_refused(tmp_path_factory, kind, data):
    meta, header, rows = split(VALID[kind])
    c = data.draw(st.integers(0, len(header) - 1))
    twin = header[c]
    found = UNITS.search(twin)
    if found and data.draw(st.booleans()):  # the same quantity in another unit
        twin = UNITS.sub("_" + data.draw(st.sampled_from(sorted(FACTORS[found.group(1)]))), twin)
    if data.draw(st.booleans()):
        twin = twin.upper()[0] + twin[1:]
    at = data.draw(st.integers(0, len(header)))
    header.insert(at, twin)
    for row in rows:
        row.insert(at, row[c])
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", join(meta, header, rows))
    fails(READERS[kind], path, header_line(kind), ["same quantity"])


@pytest.mark.parametrize("kind", KINDS)
@fuzz(60)
@given(data=st.data())
def test_missing_required_column_is_refused_naming_it(tmp_path_factory, kind, data):
    meta, header, rows = split(VALID[kind])
    column = data.draw(st.sampled_from(REQUIRED[kind]))
    c = header.index(column)
    header.pop(c)
    for row in rows:
        row.pop(c)
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", join(meta, header, rows))
    fails(READERS[kind], path, header_line(kind), ["missing column", UNITS.sub("", column)])


def test_sieve_without_a_stage_column_is_one_stage(tmp_path):
    """No stage column: every row is one stage ("after"); the valid file's before and after
    stacks then repeat the sieves of one test, refused on the first repeat."""
    meta, header, rows = split(VALID["sieve"])
    c = header.index("stage")
    after = [r[:c] + r[c + 1:] for r in rows if r[c] == "after"]
    ds = read_sieve(write(tmp_path, "a.csv", join(meta, header[:c] + header[c + 1:], after)))
    assert ds.stage.values.tolist() == ["after"]
    np.testing.assert_allclose(ds.mass_retained.sel(test="1", stage="after"),
                               [8e-3, 6e-3, 1.1e-3])
    every = [r[:c] + r[c + 1:] for r in rows]
    path = write(tmp_path, "b.csv", join(meta, header[:c] + header[c + 1:], every))
    fails(read_sieve, path, header_line("sieve") + 4, ["apertures not monotonic"])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("style", ["plain", "parentheses", "brackets"])
def test_excel_units_row_under_the_header_is_joined(tmp_path, kind, style):
    """A units row under a header without units: each unit joined to its column."""
    meta, header, rows = split(VALID[kind])
    reference = READERS[kind](write(tmp_path, "a.csv", VALID[kind]))
    wrap = {"plain": "{}", "parentheses": "({})", "brackets": "[{}]"}[style]
    units = [wrap.format(m.group(1).replace("_", "/")) if (m := UNITS.search(h)) else ""
             for h in header]
    bare = [UNITS.sub("", h) for h in header]
    report: dict = {}
    result = READERS[kind](write(tmp_path, f"{kind}.csv", join(meta, bare, [units] + rows)),
                           report=report)
    assert any("units row" in n for n in report["notes"])
    assert report["n_rows"] == len(rows)  # the units row is no data row
    for name, var in reference.variables.items():
        assert result[name].dims == var.dims
        assert result[name].attrs["units"] == var.attrs["units"], name
        if var.dtype.kind == "f":
            np.testing.assert_allclose(result[name].values, var.values, rtol=1e-12, atol=0)
        else:
            np.testing.assert_array_equal(result[name].values, var.values)
    for _name, var in result.variables.items():  # the file column names the joined unit
        column = var.attrs.get("file_column")
        if column and column in [f"{b} ({u.strip('()[]')})" for b, u in zip(bare, units,
                                                                         strict=True) if u]:
            assert column.endswith(")")
    # a header that already carries its units keeps them; the units row is not read as data
    result = READERS[kind](write(tmp_path, "c.csv", join(meta, header, [units] + rows)))
    same(reference, result)


@pytest.mark.parametrize("kind", KINDS)
@fuzz(60)
@given(data=st.data())
def test_extra_text_column_keeps_the_data(tmp_path_factory, kind, data):
    meta, header, rows = split(VALID[kind])
    folder = tmp_path_factory.mktemp(kind)
    reference = READERS[kind](write(folder, "a.csv", VALID[kind]))
    at = data.draw(st.integers(0, len(header)))
    header.insert(at, "remark")
    cells = st.text(alphabet="abcxyz 0123456789.-", max_size=6)
    constant = data.draw(cells)  # sieve covariates are constant within a (test, stage)
    for row in rows:
        row.insert(at, constant if kind == "sieve" else data.draw(cells))
    result = READERS[kind](write(folder, "b.csv", join(meta, header, rows)))
    for name in reference.data_vars:
        xr.testing.assert_identical(reference[name], result[name])


# ----------------------------------------------------------------------------- structure


@pytest.mark.parametrize("kind", KINDS)
@fuzz(50)
@given(data=st.data())
def test_truncated_or_junk_gives_a_result_or_a_fault_on_a_line(tmp_path_factory, kind, data):
    raw = VALID[kind].encode()
    how = data.draw(st.sampled_from(["truncate", "insert", "overwrite", "field"]))
    if how == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif how == "field":
        lines = raw.decode().splitlines()
        i = data.draw(st.integers(header_line(kind), len(lines) - 1))
        lines[i] += data.draw(st.sampled_from([",", ",1", ",,", '"', ",\"x"]))
        raw = ("\n".join(lines) + "\n").encode()
    else:
        at = data.draw(st.integers(0, len(raw)))
        junk = data.draw(st.binary(min_size=1, max_size=12))
        raw = raw[:at] + junk + raw[at + (len(junk) if how == "overwrite" else 0):]
    path = write(tmp_path_factory.mktemp(kind), f"{kind}.csv", raw)
    result = outcome(READERS[kind], path)
    if isinstance(result, xr.Dataset):
        sane(kind, result)


@pytest.mark.parametrize("kind", KINDS)
def test_one_field_too_many_or_too_few_names_the_line(tmp_path, kind):
    meta, header, rows = split(VALID[kind])
    rows[-1] = rows[-1][:-1]
    path = write(tmp_path, "short.csv", join(meta, header, rows))
    fails(READERS[kind], path, header_line(kind) + len(rows), ["fields where the header"])
    text = VALID[kind].rstrip("\n")
    path = write(tmp_path, "cut.csv", text[: text.rindex(",")])
    fails(READERS[kind], path, header_line(kind) + len(rows), ["fields where the header"])


# ----------------------------------------------------------------------------- units


FACTORS = {
    "mm": {"mm": 1.0, "um": 1e3, "m": 1e-3},
    "N": {"N": 1.0, "kN": 1e-3, "mN": 1e3},
    "g": {"g": 1.0, "kg": 1e-3, "mg": 1e3},
    "s": {"s": 1.0, "ms": 1e3, "min": 1 / 60},
    "mm_s": {"mm_s": 1.0, "m_s": 1e-3, "mm_min": 60.0},
}


@pytest.mark.parametrize("kind", KINDS)
@fuzz(80)
@given(data=st.data())
def test_any_known_units_give_the_same_si_result(tmp_path_factory, kind, data):
    """The file in mm, N, g, s and the same file in m, kN, mg, min (mixed per column)."""
    meta, header, rows = split(VALID[kind])
    for c, column in enumerate(header):
        found = UNITS.search(column)
        if not found:
            continue
        unit = data.draw(st.sampled_from(sorted(FACTORS[found.group(1)])))
        factor = FACTORS[found.group(1)][unit]
        header[c] = UNITS.sub("_" + unit, column)
        for row in rows:
            row[c] = repr(float(row[c]) * factor)
    folder = tmp_path_factory.mktemp(kind)
    a = READERS[kind](write(folder, "a.csv", VALID[kind]))
    b = READERS[kind](write(folder, "b.csv", join(meta, header, rows)))
    for name, var in a.variables.items():
        assert var.dims == b[name].dims and var.attrs["units"] == b[name].attrs["units"]
        if var.dtype.kind == "f":
            np.testing.assert_allclose(b[name].values, var.values, rtol=1e-12, atol=0)
        else:
            np.testing.assert_array_equal(b[name].values, var.values)


# ----------------------------------------------------------------------------- folder, setup


SETUP = """material = "peppercorn"
die_diameter_mm = 40.0
bed_height_mm = 18
compression_mm = 5.0

[apparatus]
probe_speed_mm_s = 1.0
load_cell_N = 294.3

[material_properties]
youngs_modulus_GPa = 0.54
poisson_ratio = 0.252

[bed]
n_particles = 300
compression_reference = "bulk_surface"
"""
SETUP_BAD = [
    ("die_diameter_mm = 40.0", "die_diameter_mm = nan", "die_diameter_mm"),
    ("die_diameter_mm = 40.0", "die_diameter_mm = inf", "die_diameter_mm"),
    ("die_diameter_mm = 40.0", "die_diameter_mm = -40.0", "die_diameter_mm"),
    ("die_diameter_mm = 40.0", 'die_diameter_mm = "forty"', "die_diameter_mm"),
    ("die_diameter_mm = 40.0", "die_diameter_mm = true", "die_diameter_mm"),
    ("bed_height_mm = 18", "bed_height_mm = [18]", "bed_height_mm"),
    ("poisson_ratio = 0.252", "poisson_ratio = 0.7", "poisson_ratio"),
    ("poisson_ratio = 0.252", 'poisson_ratio = "0.25"', "poisson_ratio"),
    ("n_particles = 300", "n_particles = 2.5", "n_particles"),
    ("n_particles = 300", "n_particles = 0", "n_particles"),
    ('material = "peppercorn"', "material = 3", "material"),
    ("youngs_modulus_GPa = 0.54", "youngs_modulus_GPa = 1e400", "youngs_modulus_GPa"),
]


def setup_line(text: str, key: str) -> int:
    return next(i + 1 for i, t in enumerate(text.splitlines()) if t.startswith(key))


@pytest.mark.parametrize(("old", "new", "key"), SETUP_BAD, ids=[b[1][:24] for b in SETUP_BAD])
def test_recording_toml_bad_values_are_refused_on_their_line(tmp_path, old, new, key):
    text = SETUP.replace(old, new)
    path = write(tmp_path, "recording.toml", text)
    err = fails(read_setup, path, setup_line(text, key), [key])
    (tmp_path / "crushing.csv").write_text(VALID["crushing"])
    with pytest.raises(RecordingError) as folder_err:
        read_recording_folder(tmp_path)
    assert str(folder_err.value) == str(err)


def test_recording_toml_keeps_what_no_computation_uses(tmp_path):
    """Unknown keys and values no computation reads are kept (listed as unused), never
    fatal; a value where a table is expected becomes that table's description."""
    from multiscale.recording_files import setup_report

    text = SETUP.replace("load_cell_N = 294.3", 'load_cell_N = "294.3 N"\noperator = "ann"')
    text = text.replace("[material_properties]", "[other]").replace("[apparatus]", "[extra]")
    text = text.replace('material = "peppercorn"', 'material = "peppercorn"\napparatus = '
                        '"TA XTPlus"\nmaterial_properties = 1\napparatus_note = "new load cell"')
    path = write(tmp_path, "recording.toml", text)
    setup, warnings, unused = setup_report(path)
    assert setup["extra"]["load_cell_N"] == "294.3 N"
    assert setup["material_properties"] == {"description": 1}
    assert setup["apparatus"] == {"description": "TA XTPlus"}
    assert setup["other"]["youngs_modulus_GPa"] == 0.54
    assert unused["extra.load_cell_N"] == "294.3 N" and unused["extra.operator"] == "ann"
    assert unused["apparatus_note"] == "new load cell"
    assert "die_diameter_mm" not in unused and "other.poisson_ratio" not in unused
    assert any("material_properties" in w for w in warnings)
    assert any("apparatus" in w and "description" in w for w in warnings)
    assert read_setup(path) == setup
    (tmp_path / "crushing.csv").write_text(VALID["crushing"])
    out = read_recording_folder(tmp_path)
    assert out["setup"] == setup and out["report"]["setup"]["unused_keys"] == unused
    assert set(warnings) <= set(out["report"]["warnings"])
    # a value a computation uses is still checked hard, wherever the table went
    bad = text.replace("youngs_modulus_GPa = 0.54", "youngs_modulus_GPa = -1")
    fails(read_setup, write(tmp_path, "recording.toml", bad),
          setup_line(bad, "youngs_modulus_GPa"), ["youngs_modulus_GPa"])


def test_recording_toml_syntax_bom_and_folder(tmp_path):
    assert read_setup(write(tmp_path, "a.toml", b"\xef\xbb\xbf" + SETUP.encode())) == read_setup(
        write(tmp_path, "b.toml", SETUP)
    )
    text = SETUP.replace("load_cell_N = 294.3", "load_cell_N = = 294.3")
    fails(read_setup, write(tmp_path, "c.toml", text), setup_line(text, "load_cell_N"), ["TOML"])
    fails(read_setup, write(tmp_path, "d.toml", SETUP.encode("utf-16")), None, ["UTF-8"])
    fails(read_setup, tmp_path, None, ["cannot read"])
    folder = tmp_path / "rec"
    (folder / "recording.toml").mkdir(parents=True)
    fails(read_recording_folder, folder, None, ["cannot read"])
    fails(read_recording_folder, tmp_path / "absent", None, ["not a folder"])
    fails(read_recording_folder, write(tmp_path, "file", "x"), None, ["not a folder"])


@fuzz(80)
@given(data=st.data())
def test_recording_toml_random_edits_give_a_setup_or_a_fault(tmp_path_factory, data):
    lines = SETUP.splitlines()
    i = data.draw(st.integers(0, len(lines) - 1))
    edit = data.draw(st.sampled_from(["value", "drop", "junk"]))
    if edit == "value" and "=" in lines[i]:
        key = lines[i].split("=")[0]
        value = data.draw(st.sampled_from(["nan", "-inf", "-1", '"x"', "[]", "{}", "true",
                                           "1979-05-27", "0", "1e308", "'''", "0x10"]))
        lines[i] = f"{key}= {value}"
    elif edit == "drop":
        lines.pop(i)
    else:
        lines.insert(i, data.draw(st.text(alphabet="[]=\"'#.abc 1\t", max_size=10)))
    path = write(tmp_path_factory.mktemp("toml"), "recording.toml", "\n".join(lines) + "\n")
    result = outcome(read_setup, path)
    if isinstance(result, dict):
        for table in ("apparatus", "material_properties", "bed"):
            assert isinstance(result.get(table, {}), dict)
        die = result.get("die_diameter_mm", 40.0)
        assert isinstance(die, int | float) and math.isfinite(die) and die >= 0


@pytest.mark.parametrize("kind", KINDS)
def test_folder_reader_names_the_garbage_file(tmp_path, kind):
    """The diagnose/calibrate folder reader: one bad file among good ones is named."""
    for other, text in VALID.items():
        (tmp_path / f"{other}.csv").write_text(text)
    (tmp_path / "recording.toml").write_text(SETUP)
    assert set(read_recording_folder(tmp_path)) == set(VALID) | {"setup", "report"}
    path = write(tmp_path, f"{kind}.csv", VALID[kind].replace("\n", "\n\x00", 1))
    fails(read_recording_folder, tmp_path, None, [str(path), "NUL"])


# ----------------------------------------------------------------------------- netCDF


@pytest.fixture(scope="module")
def netcdf_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("nc")
    ds = xr.Dataset({"force": ("sample", np.linspace(0, 50, 64), {"units": "N"})},
                    attrs={"title": "t"})
    write_dataset(ds, folder / "nc4.nc")
    ds.to_netcdf(folder / "nc3.nc", format="NETCDF3_64BIT")
    write_archive({"dem": ds, "pbm/sieve": ds}, folder / "archive.nc", {"seed": 1})
    return {p.stem: p.read_bytes() for p in folder.glob("*.nc")}, ds


def garble_netcdf(raw: bytes, data) -> bytes:
    """Garbage from a valid file. Bytes are overwritten only in netCDF-3 files: a few 0xff
    bytes in an HDF5 object header made the HDF5 library loop forever in ``open`` (found by
    this fuzzing, /tmp/hang.nc; not something a Python reader can guard against cheaply)."""
    kinds = ["truncate", "junk", "empty"] + (["flip", "zero"] if raw[:3] == b"CDF" else [])
    how = data.draw(st.sampled_from(kinds))
    if how == "truncate":
        return raw[: data.draw(st.integers(0, len(raw) - 1))]
    if how == "empty":
        return b""
    if how == "junk":
        return data.draw(st.binary(max_size=64)) + raw[: data.draw(st.integers(0, 64))]
    out = bytearray(raw)
    at = data.draw(st.integers(0, len(raw) - 1))
    span = data.draw(st.integers(1, 64))
    out[at: at + span] = (b"\xff" if how == "flip" else b"\x00") * len(out[at: at + span])
    return bytes(out)


@fuzz(60)
@given(data=st.data())
def test_read_netcdf_garbage_gives_a_dataset_or_a_fault(tmp_path_factory, netcdf_files, data):
    files, _ = netcdf_files
    name = data.draw(st.sampled_from(sorted(files)))
    path = write(tmp_path_factory.mktemp("nc"), "x.nc", garble_netcdf(files[name], data))
    result = outcome(read_netcdf, path)
    assert isinstance(result, xr.Dataset | RecordingError)


@pytest.mark.parametrize("fraction", [0.3, 0.6, 0.9, 0.99])
def test_truncated_netcdf3_is_refused_not_read_as_zeros(tmp_path, netcdf_files, fraction):
    files, ds = netcdf_files
    raw = files["nc3"]
    assert read_netcdf(write(tmp_path, "whole.nc", raw))["force"].values.tolist() == (
        ds["force"].values.tolist()
    )
    fails(read_netcdf, write(tmp_path, "cut.nc", raw[: int(len(raw) * fraction)]))


def test_read_netcdf_folder_missing_and_text(tmp_path):
    fails(read_netcdf, tmp_path, None, ["cannot read"])
    fails(read_netcdf, tmp_path / "absent.nc", None, ["cannot read"])
    fails(read_netcdf, write(tmp_path, "t.nc", VALID["crushing"]), None, ["netCDF"])


@pytest.mark.parametrize("reader", [read_archive, read_dataset])
@pytest.mark.parametrize("content", ["empty", "text", "truncated"])
def test_archive_readers_refuse_garbage(tmp_path, netcdf_files, reader, content):
    """Found by this fuzzing (netCDF4's OSError escaped); fixed in archive.py (2946165)."""
    files, _ = netcdf_files
    raw = {"empty": b"", "text": b"a,b\n1,2\n", "truncated": files["archive"][:2000]}[content]
    fails(reader, write(tmp_path, "bad.nc", raw), exc=MultiscaleError)


@pytest.mark.parametrize("reader", [read_archive, read_dataset])
def test_archive_readers_refuse_missing_path(tmp_path, reader):
    fails(reader, tmp_path / "absent.nc", exc=MultiscaleError)
    fails(reader, tmp_path, exc=MultiscaleError)


# ----------------------------------------------------------------------------- packing


PACKING = (
    "id,radius_m,mass_kg,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s\n"
    "1,2.5e-03,7.85e-05,-1.08e-02,7.56e-03,2.49e-03,2.8e-11,2.0e-12,1.6e-11\n"
    "2,2.4e-03,6.51e-05,-5.28e-03,2.44e-04,2.49e-03,8.0e-11,4.7e-11,5.7e-11\n"
    "3,2.3e-03,6.00e-05,2.48e-03,-1.02e-02,2.34e-03,-4.9e-11,6.6e-11,-9.3e-12\n"
)


def test_packing_reads_the_liggghts_reference_and_converts_units(tmp_path):
    reference = Path(__file__).parent / "data" / "liggghts" / "settled_bed_seed49979687.csv"
    pk = load_packing(reference)
    table = np.genfromtxt(reference, delimiter=",", names=True)  # the reader it replaced
    assert pk["x"].shape == (300, 3) and pk["id"].tolist() == table["id"].astype(int).tolist()
    for key, column in (("radius", "radius_m"), ("mass", "mass_kg")):
        np.testing.assert_array_equal(pk[key], table[column])
    np.testing.assert_array_equal(pk["x"][:, 2], table["z_m"])
    np.testing.assert_array_equal(pk["v"][:, 0], table["vx_m_s"])
    a = load_packing(write(tmp_path, "a.csv", PACKING))
    meta, header, rows = split(PACKING)
    header = ["id", "radius_mm", "mass_g", "x_mm", "y_um", "z_m", "vx_mm_s", "vy_m_s", "vz_mm_s"]
    factors = [1, 1e3, 1e3, 1e3, 1e6, 1, 1e3, 1, 1e3]
    rows = [[c if i == 0 else repr(float(c) * f)
             for i, (c, f) in enumerate(zip(r, factors, strict=True))] for r in rows]
    b = load_packing(write(tmp_path, "b.csv", join(meta, header, rows)))
    for key in a:
        np.testing.assert_allclose(b[key], a[key], rtol=1e-12, atol=0)
    assert a["id"].dtype == np.int64 and a["v"].shape == (3, 3)


@pytest.mark.parametrize(
    ("edit", "line", "words"),
    [
        (lambda t: t.replace("radius_m", "radius_furlong"), 1, ["radius_furlong"]),
        (lambda t: t.replace("mass_kg,", ""), 2, ["fields where the header"]),
        (lambda t: t.replace(",mass_kg", ",x_m"), 1, ["same quantity"]),
        (lambda t: t.replace(",vz_m_s", "").replace(",1.6e-11", "").replace(",5.7e-11", "")
         .replace(",-9.3e-12", ""), 1, ["velocity"]),
        (lambda t: t.replace("2.5e-03", "nan"), 2, ["radius_m", "finite"]),
        (lambda t: t.replace("2.5e-03", "-2.5e-03"), 2, ["radius_m", "> 0"]),
        (lambda t: t.replace("6.51e-05", "inf"), 3, ["mass_kg"]),
        (lambda t: t.replace("6.51e-05", ""), 3, ["mass_kg"]),
        (lambda t: t.replace("-1.02e-02", "1e400"), 4, ["y_m"]),
        (lambda t: t.replace("\n3,", "\n2,"), 4, ["duplicate id 2"]),
        (lambda t: t.replace("\n3,", "\n3.5,"), 4, ["id"]),
        (lambda t: t.replace(",", ";"), 1, ["commas"]),
        (lambda t: t.split("\n")[0], None, ["no particles"]),
        (lambda t: "", None, ["empty"]),
        (lambda t: t[:-20], 4, ["fields where the header"]),
        (lambda t: t.replace("\n", "\n\x00", 1), 1, ["UTF-8"]),
        (lambda t: t.encode("utf-16"), 1, ["UTF-16"]),
        (lambda t: t.replace("2.4e-03", '"2.4e-03'), 3, ["malformed"]),
    ],
)
def test_packing_faults_name_file_line_and_fault(tmp_path, edit, line, words):
    path = write(tmp_path, "packing.csv", edit(PACKING))
    err = fails(load_packing, path, line, words, exc=DemInputError)
    assert line is not None or ", line" not in str(err)


def test_packing_folder_and_missing_path(tmp_path):
    fails(load_packing, tmp_path, None, ["cannot read"], exc=DemInputError)
    fails(load_packing, tmp_path / "absent.csv", None, ["cannot read"], exc=DemInputError)


@fuzz(80)
@given(data=st.data())
def test_packing_garbage_gives_a_packing_or_a_dem_fault(tmp_path_factory, data):
    meta, header, rows = split(PACKING)
    how = data.draw(st.sampled_from(["cell", "bytes", "truncate", "header"]))
    raw = PACKING.encode()
    if how == "cell":
        r = data.draw(st.integers(0, len(rows) - 1))
        c = data.draw(st.integers(0, len(header) - 1))
        rows[r][c] = data.draw(st.sampled_from(BAD_NUMBERS + HUGE))
        raw = join(meta, header, rows).encode()
    elif how == "header":
        c = data.draw(st.integers(0, len(header) - 1))
        header[c] = data.draw(st.sampled_from(["", "id", "x_m", "radius", "radius_mm", "Z_M",
                                               "vx_m", "mass_N", "extra"]))
        raw = join(meta, header, rows).encode()
    elif how == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    else:
        at = data.draw(st.integers(0, len(raw)))
        raw = raw[:at] + data.draw(st.binary(min_size=1, max_size=8)) + raw[at:]
    path = write(tmp_path_factory.mktemp("pk"), "packing.csv", raw)
    result = outcome(load_packing, path, DemInputError)
    if isinstance(result, dict):
        n = result["radius"].size
        assert n >= 1 and result["x"].shape == (n, 3) and result["v"].shape == (n, 3)
        assert (result["radius"] > 0).all() and (result["mass"] > 0).all()
        assert np.isfinite(result["x"]).all() and np.isfinite(result["v"]).all()
        assert np.unique(result["id"]).size == n


@pytest.mark.parametrize("size", ["8.5", "4.2e3", "1e308"])
def test_fragment_far_larger_than_its_parent_is_refused(tmp_path, size):
    """Found by the CLI fuzzing: a 1e308 mm fragment gave ``fit breakage`` NaN with exit 0."""
    meta, header, rows = split(VALID["fragments"])
    rows[1][2] = size  # parent 4.2 mm
    path = write(tmp_path, "fragments.csv", join(meta, header, rows))
    fails(read_fragments, path, header_line("fragments") + 2, ["fragment_size_mm", "parent"])
    rows[1][2] = "8.4"  # twice the parent: still read (Feret vs sphere-equivalent diameters)
    ds = read_fragments(write(tmp_path, "ok.csv", join(meta, header, rows)))
    assert ds["fragment_size"].values[1] == pytest.approx(8.4e-3, rel=1e-12)
