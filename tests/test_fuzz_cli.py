"""Every entry point of ``multiscale`` fed garbage: exit code 0 with a result, or exit code 2
and one line ``multiscale: error: ...`` on stderr naming the file; never a traceback.

``fit strength|breakage|curve FILE``, ``show ARCHIVE``, ``diagnose DIR`` and ``study
FILE.toml``. ``study`` and ``diagnose`` are only given inputs that fail while reading (a
guard makes the test fail instead of starting a real run).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_fuzz_readers import (
    BAD_NUMBERS,
    HUGE,
    LABELS,
    REQUIRED,
    REQUIRED_NUMBERS,
    SETUP,
    UNITS,
    VALID,
    fuzz,
    join,
    split,
    write,
)

import multiscale.study
from multiscale.archive import write_archive, write_dataset
from multiscale.cli import main
from multiscale.curves import synthetic_curve


def _curves_text() -> str:
    """Two texture-analyser curves (60 samples each) that ``fit curve`` analyses."""
    rng = np.random.default_rng(20261212)
    rows = ["particle_id,time_s,displacement_mm,force_N,diameter_mm"]
    for pid, (d, force) in enumerate([(4.1e-3, 50.0), (3.8e-3, 42.0)], 1):
        t, x, f = synthetic_curve(rng, d, 0.54e9, force, rate=20.0)
        rows += [f"{pid},{a:.6g},{b * 1e3:.6g},{c:.6g},{d * 1e3:.6g}" for a, b, c in zip(
            t, x, f, strict=True)]
    return "\n".join(rows) + "\n"


FIT = {  # sub-command -> (file kind, valid text)
    "strength": ("crushing", VALID["crushing"]),
    "breakage": ("fragments", VALID["fragments"]),
    "curve": ("curves", _curves_text()),
}


def run(capsys, argv) -> tuple[int, str, str]:
    """``main(argv)``: any exception other than the package's own escapes and fails the test."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return code, out, err


def refused(code: int, err: str, path, *, one_line: bool = True) -> str:
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert lines and lines[0].startswith("multiscale: error: "), err
    assert str(path) in lines[0], err
    if one_line:
        assert len(lines) == 1, err
    return lines[0]


def result_or_refused(code: int, out: str, err: str, path) -> None:
    if code == 0:
        assert out.strip() and not err.strip(), (out, err)
        if out.startswith("{"):
            strict_json(out)
    else:
        refused(code, err, path)


# ----------------------------------------------------------------------------- garbage


def must_fail(kind: str, text: str, data, in_folder: bool = False) -> bytes:
    """A mutation of a valid file that every reader must refuse. ``in_folder``: only those a
    folder reader must refuse too (a file without a kind's required columns is not
    recognised as that kind there: reported "not used", not refused)."""
    meta, header, rows = split(text)
    hows = ["separator", "cell", "label", "unit", "duplicate", "missing", "nul", "empty",
            "header only"]
    if in_folder:
        hows = [h for h in hows if h not in ("unit", "missing")]
    how = data.draw(st.sampled_from(hows))
    if how == "separator":  # ; and tab are read (test_fuzz_readers); | is refused
        return text.replace(",", "|").encode()
    if how == "nul":
        return text.replace("\n", "\n\x00", 1).encode()
    if how == "empty":
        return b""
    if how == "header only":
        return join(meta, header, []).encode()
    if how == "label":  # any text is a label, a blank one is a fault
        rows[data.draw(st.integers(0, len(rows) - 1))][header.index(LABELS[kind])] = ""
    elif how == "cell":
        r = data.draw(st.integers(0, len(rows) - 1))
        c = header.index(data.draw(st.sampled_from(REQUIRED_NUMBERS[kind])))
        rows[r][c] = data.draw(st.sampled_from([b for b in BAD_NUMBERS if "," not in b]))
    elif how == "unit":  # a required quantity: no unit symbol (then missing) or a wrong one
        c = header.index(data.draw(st.sampled_from([h for h in REQUIRED[kind]
                                                    if UNITS.search(h)])))
        header[c] = UNITS.sub("_" + data.draw(st.sampled_from(["furlong", "MM", "lb", "N_m"])),
                              header[c])
    elif how == "duplicate":
        c = data.draw(st.integers(0, len(header) - 1))
        header.append(header[c])
        for row in rows:
            row.append(row[c])
    else:
        c = header.index(data.draw(st.sampled_from(REQUIRED[kind])))
        header.pop(c)
        for row in rows:
            row.pop(c)
    return join(meta, header, rows).encode()


def any_garbage(kind: str, text: str, data) -> bytes:
    """A mutation that may or may not leave a readable file."""
    if data.draw(st.booleans()):
        return must_fail(kind, text, data)
    meta, header, rows = split(text)
    raw = text.encode()
    how = data.draw(st.sampled_from(["huge", "bom", "crlf", "truncate", "junk", "cell",
                                     "separator", "utf16", "units row"]))
    if how == "separator":
        return text.replace(",", data.draw(st.sampled_from([";", "\t"]))).encode()
    if how == "utf16":
        return text.encode(data.draw(st.sampled_from(["utf-16", "utf-16-le"])))
    if how == "units row":
        units = [m.group(1) if (m := UNITS.search(h)) else "" for h in header]
        return join(meta, header, [units] + rows).encode()
    if how == "bom":
        return b"\xef\xbb\xbf" + raw
    if how == "crlf":
        return raw.replace(b"\n", b"\r\n")
    if how == "truncate":
        return raw[: data.draw(st.integers(len(raw) // 2, len(raw) - 1))]
    if how == "junk":
        at = data.draw(st.integers(0, len(raw)))
        return raw[:at] + data.draw(st.binary(min_size=1, max_size=8)) + raw[at:]
    r = data.draw(st.integers(0, len(rows) - 1))
    c = data.draw(st.integers(0, len(header) - 1))
    cells = HUGE if how == "huge" else ["0", "-0", "1e-9", "1e9", "-5", "", "x"]
    rows[r][c] = data.draw(st.sampled_from(cells))
    return join(meta, header, rows).encode()


# ----------------------------------------------------------------------------- fit


@pytest.mark.parametrize("what", sorted(FIT))
def test_fit_valid_file_exits_0(tmp_path, capsys, what):
    kind, text = FIT[what]
    path = write(tmp_path, f"{kind}.csv", text)
    code, out, err = run(capsys, ["fit", what, path, "--json"])
    assert code == 0 and out.startswith("{") and not err


def strict_json(text: str):
    def refuse(constant):
        raise AssertionError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_fit_json_is_standard_json(tmp_path, capsys):
    """One curve: its spread is undefined; ``--json`` printed a bare NaN (not JSON)."""
    _, text = FIT["curve"]
    meta, header, rows = split(text)
    path = write(tmp_path, "curves.csv", join(meta, header, [r for r in rows if r[0] == "1"]))
    code, out, _ = run(capsys, ["fit", "curve", path, "--json"])
    assert code == 0 and strict_json(out)["E_std"] is None


@pytest.mark.parametrize("what", sorted(FIT))
@fuzz(25)
@given(data=st.data())
def test_fit_refuses_garbage_in_one_line_naming_the_file(tmp_path_factory, capsys, what, data):
    kind, text = FIT[what]
    path = write(tmp_path_factory.mktemp(what), f"{kind}.csv", must_fail(kind, text, data))
    refused(*run(capsys, ["fit", what, path])[::2], path)


@pytest.mark.parametrize("what", sorted(FIT))
@fuzz(25)
@given(data=st.data())
def test_fit_any_garbage_gives_a_result_or_one_error_line(tmp_path_factory, capsys, what, data):
    kind, text = FIT[what]
    path = write(tmp_path_factory.mktemp(what), f"{kind}.csv", any_garbage(kind, text, data))
    extra = data.draw(st.sampled_from([[], ["--json"], ["--form", "all"], ["--method", "lsq"]]))
    if what != "strength":
        extra = [e for e in extra if e == "--json"]
    result_or_refused(*run(capsys, ["fit", what, path, *extra]), path)


@pytest.mark.parametrize("what", sorted(FIT))
def test_fit_folder_missing_path_and_wrong_kind(tmp_path, capsys, what):
    kind, _ = FIT[what]
    refused(*run(capsys, ["fit", what, tmp_path])[::2], tmp_path)
    refused(*run(capsys, ["fit", what, tmp_path / "absent.csv"])[::2], tmp_path / "absent.csv")
    other = next(k for k in VALID if k != kind and k not in ("bed_curve",))
    path = write(tmp_path, "other.csv", VALID[other])
    line = refused(*run(capsys, ["fit", what, path])[::2], path)
    assert "missing column" in line


@pytest.mark.parametrize("what", sorted(FIT))
@pytest.mark.parametrize("option", ["--output", "--plot"])
def test_fit_output_to_a_folder_or_under_a_file_is_refused(tmp_path, capsys, what, option):
    """Found by this fuzzing: ``--output DIR`` ended in an IsADirectoryError traceback."""
    kind, text = FIT[what]
    path = write(tmp_path, f"{kind}.csv", text)
    refused(*run(capsys, ["fit", what, path, option, tmp_path])[::2], tmp_path)
    under = path / "out.nc"
    refused(*run(capsys, ["fit", what, path, option, under])[::2], under)


def test_fit_degenerate_data_is_refused_naming_the_file(tmp_path, capsys):
    """Readable files that no fit can use: the fit's fault also names the file."""
    path = write(tmp_path, "crushing.csv", "particle_id,diameter_mm,crushing_force_N\n"
                 "1,4,0\n2,4,0\n3,4,0\n")
    refused(*run(capsys, ["fit", "strength", path])[::2], path)
    path = write(tmp_path, "curves.csv", "time_s,displacement_mm,force_N\n0,0,0\n1,0.1,1\n")
    line = refused(*run(capsys, ["fit", "curve", path])[::2], path)
    assert "particle curves" in line  # a file without a label column: its stem is the label


# ----------------------------------------------------------------------------- show


@pytest.fixture(scope="module")
def archives(tmp_path_factory):
    folder = tmp_path_factory.mktemp("archives")
    import xarray as xr

    ds = xr.Dataset({"force": ("sample", np.linspace(0.0, 5.0, 40), {"units": "N"})})
    write_archive({"dem": ds}, folder / "archive.nc", {"title": "fuzz"})
    write_dataset(ds, folder / "plain.nc")
    return {p.name: p.read_bytes() for p in folder.glob("*.nc")}


def test_show_missing_path_and_folder(tmp_path, capsys):
    refused(*run(capsys, ["show", tmp_path / "absent.nc"])[::2], tmp_path / "absent.nc")
    refused(*run(capsys, ["show", tmp_path])[::2], tmp_path)


@pytest.mark.parametrize("content", ["empty", "text", "truncated"])
def test_show_garbage_archive_is_refused(tmp_path, capsys, archives, content):
    """An OSError of netCDF4 escaped here until archive.py 2946165."""
    raw = {"empty": b"", "text": b"a,b\n1,2\n", "truncated": archives["archive.nc"][:3000]}
    path = write(tmp_path, "bad.nc", raw[content])
    refused(*run(capsys, ["show", path, "--figures", tmp_path / "fig"])[::2], path)


@pytest.mark.parametrize("case", ["summary_numbers", "comparison/sieve_fig13",
                                  "recordings/crushing"])
def test_show_foreign_archive_is_refused(tmp_path, capsys, case):
    """A readable netCDF that is not a study archive (summary_numbers not JSON, a known group
    without its variables) is refused naming the file, not a JSONDecodeError/KeyError."""
    import xarray as xr

    ds = xr.Dataset({"force": ("sample", np.linspace(0.0, 5.0, 40), {"units": "N"})})
    attrs = {"title": "foreign"}
    if case == "summary_numbers":
        groups, attrs["summary_numbers"] = {"dem": ds}, "{not json"
    else:
        groups = {case: ds}
    path = write_archive(groups, tmp_path / "foreign.nc", attrs)
    result_or_refused(*run(capsys, ["show", path, "--figures", tmp_path / "fig"]), path)


# ----------------------------------------------------------------------------- diagnose


def valid_folder(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for kind, text in VALID.items():
        (folder / f"{kind}.csv").write_text(text)
    (folder / "recording.toml").write_text(SETUP)
    return folder


@pytest.fixture
def no_diagnosis(monkeypatch):
    """Reading must fail first: a diagnosis that starts is a test failure, not a long run."""
    import multiscale.diagnose.run as run_module

    def started(*args, **kwargs):
        raise AssertionError("the diagnosis started: the garbage was read as valid")

    monkeypatch.setattr(run_module, "diagnose_components", started)


@pytest.mark.parametrize("kind", sorted(VALID))
@fuzz(10)
@given(data=st.data())
def test_diagnose_refuses_a_garbage_recording(tmp_path_factory, capsys, no_diagnosis, kind,
                                              data):
    folder = valid_folder(tmp_path_factory.mktemp("rec"))
    path = write(folder, f"{kind}.csv", must_fail(kind, VALID[kind], data, in_folder=True))
    refused(*run(capsys, ["diagnose", folder])[::2], path)


@pytest.mark.parametrize("kind", sorted(VALID))
def test_folder_does_not_use_a_file_without_its_kinds_columns(tmp_path, kind):
    """File names are free: a file lacking its required columns is no recording of that kind;
    the folder reports it as not used instead of refusing the folder."""
    from multiscale.recordings import read_recording_folder

    folder = valid_folder(tmp_path)
    meta, header, rows = split(VALID[kind])
    c = header.index(next(h for h in REQUIRED[kind] if UNITS.search(h)))
    header[c] = UNITS.sub("_furlong", header[c])
    path = write(folder, f"{kind}.csv", join(meta, header, rows))
    out = read_recording_folder(folder)
    entry = next(f for f in out["report"]["files"] if f["file"] == str(path))
    assert entry["used"] is False and entry["kind"] != kind
    assert kind not in out["report"]["kinds"]
    assert any(str(path) in w and "not used" in w for w in out["report"]["warnings"])


@pytest.mark.parametrize("setup", ["material_properties = 3", 'apparatus = "TA XTPlus"'])
def test_diagnose_keeps_text_where_a_table_is_expected(tmp_path, capsys, no_diagnosis, setup):
    """Free text where recording.toml expects a table is its description (a warning): the
    folder is read and the diagnosis starts (the guard stops it)."""
    from multiscale.recordings import read_recording_folder

    folder = tmp_path / "rec"
    folder.mkdir()
    (folder / "crushing.csv").write_text(VALID["crushing"])
    write(folder, "recording.toml", setup + "\n")
    key = setup.split(" =")[0]
    out = read_recording_folder(folder)
    assert set(out["setup"][key]) == {"description"}
    assert any(key in w and "description" in w for w in out["report"]["warnings"])
    with pytest.raises(AssertionError, match="the diagnosis started"):
        main(["diagnose", str(folder)])
    capsys.readouterr()


def test_diagnose_names_the_file_of_a_curve_too_short_to_analyse(tmp_path, capsys,
                                                                  no_diagnosis):
    """The valid folder's curves have 3 samples each: the refusal must name curves.csv (as
    ``fit curve`` does), not only say ``analyse_curve: need ... >= 5``."""
    folder = valid_folder(tmp_path)
    refused(*run(capsys, ["diagnose", folder])[::2], folder / "curves.csv")


@pytest.mark.parametrize(
    "setup",
    ["die_diameter_mm = nan", 'die_diameter_mm = "40 mm"', "poisson_ratio = 2",
     "[bed\nn_particles = 3", "bed_height_mm = [1, 2]"],
)
def test_diagnose_refuses_a_garbage_recording_toml(tmp_path, capsys, no_diagnosis, setup):
    folder = valid_folder(tmp_path)
    path = write(folder, "recording.toml", setup + "\n")
    line = refused(*run(capsys, ["diagnose", folder])[::2], path)
    assert ", line 1:" in line


@pytest.mark.parametrize("content", ["empty", "text", "truncated"])
def test_diagnose_refuses_a_garbage_simulation(tmp_path, capsys, archives, no_diagnosis,
                                               content):
    folder = valid_folder(tmp_path / "rec")
    raw = {"empty": b"", "text": b"a,b\n1,2\n", "truncated": archives["archive.nc"][:3000]}
    path = write(tmp_path, "sim.nc", raw[content])
    refused(*run(capsys, ["diagnose", folder, "--simulation", path])[::2], path)


def test_diagnose_output_to_a_folder_is_refused(tmp_path, capsys, no_diagnosis):
    folder = valid_folder(tmp_path / "rec")
    refused(*run(capsys, ["diagnose", folder, "--output", tmp_path])[::2], tmp_path)


def test_diagnose_folder_faults(tmp_path, capsys, no_diagnosis):
    refused(*run(capsys, ["diagnose", tmp_path / "absent"])[::2], tmp_path / "absent")
    path = write(tmp_path, "file.csv", VALID["crushing"])
    refused(*run(capsys, ["diagnose", path])[::2], path)
    empty = tmp_path / "empty"
    empty.mkdir()
    line = refused(*run(capsys, ["diagnose", empty])[::2], empty)
    assert "no recording files" in line


# ----------------------------------------------------------------------------- study


@pytest.fixture
def no_study(monkeypatch):
    """Config loading must fail first: a study that starts its stages fails the test."""

    def started(*args, **kwargs):
        raise AssertionError("the study started: the garbage configuration was accepted")

    monkeypatch.setattr(multiscale.study, "_run_stages", started)


STUDY_GARBAGE = {
    "syntax": b"[study\nname = 'x'\n",
    "utf16": "[study]\nname = 'x'\n".encode("utf-16"),
    "binary": bytes(range(256)),
    "nul": b"[study]\x00\n",
    "bad value": b"[study]\nmaterial = 3\n",
    "nan": b"[study]\nseed = nan\n",
    "table as value": b"study = 3\n",
}


@pytest.mark.parametrize("name", sorted(STUDY_GARBAGE))
def test_study_refuses_a_garbage_toml(tmp_path, capsys, no_study, name):
    path = write(tmp_path, "my.toml", STUDY_GARBAGE[name])
    code, _, err = run(capsys, ["study", path, "--output", tmp_path / "out"])
    # the configuration lists all its faults, one per line under the first
    refused(code, err, path, one_line=False)


def test_study_refuses_missing_folder_and_other_suffix(tmp_path, capsys, no_study):
    for path in (tmp_path / "absent.toml", tmp_path, write(tmp_path, "s.csv", "a,b\n")):
        code, _, err = run(capsys, ["study", path, "--output", tmp_path / "out"])
        refused(code, err, path)
    (tmp_path / "dir.toml").mkdir()
    code, _, err = run(capsys, ["study", tmp_path / "dir.toml", "--output", tmp_path / "out"])
    refused(code, err, tmp_path / "dir.toml")
