"""Recording readers and writers: SI conversion, faults named by file and line, fuzzing."""

from __future__ import annotations

import os
import string
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import given
from hypothesis import strategies as st

from multiscale.errors import MultiscaleError, RecordingError
from multiscale.recordings import (
    builtin_recordings,
    read_bed_curve,
    read_crushing,
    read_curves,
    read_fragments,
    read_recording,
    read_recording_folder,
    read_sieve,
    write_csv,
    write_netcdf,
)

CRUSHING = """# material: peppercorn
# apparatus: TA XTPlus
particle_id,diameter_mm,crushing_force_N,broken,preload_N,depth_mm
1,4.10,55.20,1,0.5,1
2,4.20,60.10,1,,2
3,4.30,12.00,0,1.5,3
4,3.90,70.00,1,2.0,4
"""

SIEVE = """test_id,stage,aperture_mm,mass_g,layer
1,before,4.75,10,1
1,before,3.35,5,1
1,before,0,0.1,1
1,after,4.75,8,1
1,after,3.35,6,1
1,after,0,1.1,1
2,before,4.75,9,2
2,before,3.35,5,2
2,before,2.36,0.5,2
2,before,0,0.2,2
"""


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def fault(excinfo) -> RecordingError:
    err = excinfo.value
    assert isinstance(err, RecordingError)
    return err


def test_crushing_si_units_metadata_and_covariates(tmp_path):
    ds = read_crushing(write(tmp_path, "crushing.csv", CRUSHING))
    assert ds.sizes["test"] == 4
    np.testing.assert_allclose(ds.diameter, [4.1e-3, 4.2e-3, 4.3e-3, 3.9e-3])
    np.testing.assert_allclose(ds.crushing_force, [55.2, 60.1, 12.0, 70.0])
    assert ds.broken.dtype == np.int8 and ds.broken.values.tolist() == [1, 1, 0, 1]
    np.testing.assert_allclose(ds.depth, [1e-3, 2e-3, 3e-3, 4e-3])
    assert np.isnan(ds.preload.values[1])
    assert ds.attrs["material"] == "peppercorn" and ds.attrs["apparatus"] == "TA XTPlus"
    for name, var in ds.variables.items():
        assert "units" in var.attrs and "long_name" in var.attrs, name
    assert ds.diameter.units == "m" and ds.crushing_force.units == "N"
    assert ds.depth.attrs["file_column"] == "depth_mm"


@pytest.mark.parametrize(
    ("diameter_col", "force_col", "scale_d", "scale_f"),
    [("diameter_um", "crushing_force_mN", 1e-6, 1e-3), ("diameter_m", "crushing_force_kN", 1, 1e3)],
)
def test_required_columns_in_any_unit(tmp_path, diameter_col, force_col, scale_d, scale_f):
    text = f"particle_id,{diameter_col},{force_col}\n1,2,3\n2,4,5\n3,6,7\n"
    ds = read_crushing(write(tmp_path, "c.csv", text))
    np.testing.assert_allclose(ds.diameter, np.array([2, 4, 6]) * scale_d)
    np.testing.assert_allclose(ds.crushing_force, np.array([3, 5, 7]) * scale_f)
    assert ds.broken.values.tolist() == [1, 1, 1]


def test_speed_and_time_suffixes(tmp_path):
    text = (
        "time_ms,displacement_um,force_mN,loading_rate_mm_min,diameter_mm\n"
        "0,0,0,60,2\n1,1,1,60,2\n2,2,3,60,2\n"
    )
    ds = read_curves(write(tmp_path, "curves.csv", text))
    np.testing.assert_allclose(ds.time, [0, 1e-3, 2e-3])
    np.testing.assert_allclose(ds.displacement, [0, 1e-6, 2e-6])
    np.testing.assert_allclose(ds.force, [0, 1e-3, 3e-3])
    np.testing.assert_allclose(ds.loading_rate, 1e-3)  # 60 mm/min = 1 mm/s
    assert ds.loading_rate.units == "m s-1"
    # one curve without a label column: labelled "0" (labels are text)
    assert ds.particle_id.dtype.kind == "U" and (ds.particle_id == "0").all()


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        # a suffix that is no unit symbol makes a covariate of that name: diameter missing
        ("particle_id,diameter_furlong,crushing_force_N\n1,2,3\n", 1, "missing column"),
        ("particle_id,diameter_mm,crushing_force_lb\n1,2,3\n", 1, "crushing_force"),
        ("particle_id,diameter (zorks),crushing_force_N\n1,2,3\n", 1, "'zorks'"),
        ("particle_id,diameter_N,crushing_force_N\n1,2,3\n", 1, "is a force"),
        ("particle_id,crushing_force_N\n1,3\n", 1, "missing column"),
        ("particle_id,diameter_mm,diameter_um,crushing_force_N\n1,2,3,4\n", 1, "same quantity"),
        ("particle_id,diameter_mm,crushing_force_N\n1,2,-3\n2,2,3\n3,2,3\n", 2, "negative force"),
        ("particle_id,diameter_mm,crushing_force_N\n1,2,3\n2,2,NaN\n3,2,3\n", 3, "finite"),
        ("particle_id,diameter_mm,crushing_force_N\n1,2,3\n2,2,\n", 3, "empty"),
        ("particle_id,diameter_mm,crushing_force_N\n1,2,3\n2,2,4\n1,2,5\n", 4, "duplicate"),
        ("particle_id,diameter_mm,crushing_force_N\n1,2,3\n2,2,4\n", None, "too few tests"),
        ("particle_id,diameter_mm,crushing_force_N\n1,0,3\n2,2,4\n3,1,1\n", 2, "positive"),
        ("particle_id,diameter_mm,crushing_force_N\n,1,3\n", 2, "empty label"),
        ("particle_id,diameter_mm,crushing_force_N\n1,2\n", 2, "fields"),
        ("particle_id,diameter_mm,crushing_force_N,broken\n1,2,3,2\n", 2, "1/0, Y/N"),
        ("particle_id,diameter_mm,crushing_force_N,broken\n1,2,3,maybe\n", 2, "1/0, Y/N"),
        ("# only metadata\n", None, "no header"),
    ],
)
def test_crushing_faults_name_file_line_and_fault(tmp_path, text, line, words):
    path = write(tmp_path, "crushing.csv", text)
    with pytest.raises(RecordingError) as excinfo:
        read_crushing(path)
    err = fault(excinfo)
    assert err.path == str(path) and err.line == line
    assert words in err.fault
    assert str(path) in str(err)


def test_crushing_text_labels_inch_pound_force_and_word_flags(tmp_path):
    """Labels are text in order of appearance (never int, never sorted); ``_in`` and
    ``_lbf`` are unit symbols; broken flags may be written Y/N, yes/no, true/false."""
    text = ("particle_id,diameter_in,crushing_force_lbf,broken\n"
            "1.5,1,1,Y\nB-2,2,2,no\n007,0.5,3,true\n10,1,4,N\n2,1,5,yes\n3,1,6,FALSE\n"
            "4,1,7,1\n")
    ds = read_crushing(write(tmp_path, "crushing.csv", text))
    assert ds.particle_id.dtype.kind == "U"
    assert ds.particle_id.values.tolist() == ["1.5", "B-2", "007", "10", "2", "3", "4"]
    np.testing.assert_allclose(ds.diameter, np.array([1, 2, 0.5, 1, 1, 1, 1]) * 0.0254,
                               rtol=1e-12)
    np.testing.assert_allclose(ds.crushing_force, np.arange(1, 8) * 4.4482216152605,
                               rtol=1e-9)
    assert ds.broken.values.tolist() == [1, 0, 1, 0, 1, 0, 1]


def test_too_few_broken_counts_only_broken(tmp_path):
    text = "particle_id,diameter_mm,crushing_force_N,broken\n1,2,3,1\n2,2,4,0\n3,2,5,1\n"
    with pytest.raises(RecordingError, match="too few tests"):
        read_crushing(write(tmp_path, "c.csv", text))
    assert read_crushing(write(tmp_path, "c.csv", text), min_tests=2).sizes["test"] == 3


def test_curves_faults(tmp_path):
    base = "particle_id,time_s,displacement_mm,force_N,diameter_mm\n"
    with pytest.raises(RecordingError) as e:
        read_curves(write(tmp_path, "curves.csv", base + "1,0,0,0,2\n1,0,0.1,1,2\n"))
    assert fault(e).line == 3 and "increase" in fault(e).fault
    with pytest.raises(RecordingError) as e:
        read_curves(write(tmp_path, "curves.csv", base + "1,0,0,0,2\n1,1,0.1,1,3\n"))
    assert fault(e).line == 3 and "changes" in fault(e).fault
    # tare noise below zero is accepted, NaN is not
    ds = read_curves(write(tmp_path, "curves.csv", base + "1,0,0,-0.01,2\n1,1,0.1,1,2\n"))
    assert ds.force.values[0] == pytest.approx(-0.01)
    with pytest.raises(RecordingError, match="finite"):
        read_curves(write(tmp_path, "curves.csv", base + "1,0,0,nan,2\n1,1,0.1,1,2\n"))
    # several curves interleaved: time increases within each
    ds = read_curves(write(tmp_path, "curves.csv", base + "1,0,0,0,2\n2,0,0,0,3\n1,1,1,1,2\n"))
    assert ds.sizes["sample"] == 3


def test_fragments_reader(tmp_path):
    text = (
        "particle_id,parent_diameter_mm,fragment_size_um\n"
        "1,4.3,3000\n1,4.3,2000\n2,4.0,1000\n2,4.0,500\n2,4.0,100\n"
    )
    ds = read_fragments(write(tmp_path, "fragments.csv", text))
    np.testing.assert_allclose(ds.fragment_size, [3e-3, 2e-3, 1e-3, 5e-4, 1e-4])
    assert ds.parent_diameter.units == "m"
    bad = text + "1,4.4,100\n"
    with pytest.raises(RecordingError) as e:
        read_fragments(write(tmp_path, "fragments.csv", bad))
    assert fault(e).line == 7
    with pytest.raises(RecordingError, match="too few fragments"):
        read_fragments(write(tmp_path, "f.csv", text + "3,1,0.5\n"))


def test_sieve_grid_descending_with_pan_last(tmp_path):
    ds = read_sieve(write(tmp_path, "sieve.csv", SIEVE))
    assert ds.mass_retained.dims == ("test", "stage", "aperture")
    np.testing.assert_allclose(ds.aperture, [4.75e-3, 3.35e-3, 2.36e-3, 0.0])
    assert ds.stage.values.tolist() == ["before", "after"]
    np.testing.assert_allclose(
        ds.mass_retained.sel(test="1", stage="after"), [8e-3, 6e-3, np.nan, 1.1e-3]
    )
    assert ds.test.values.tolist() == ["1", "2"]  # text labels, in order of appearance
    assert np.isnan(ds.mass_retained.sel(test="2", stage="after")).all()
    np.testing.assert_allclose(ds.layer.sel(stage="before"), [1, 2])


def test_sieve_ascending_file_and_numeric_stages(tmp_path):
    text = "test_id,stage,aperture_mm,mass_g\n1,0,0,1\n1,0,2.36,2\n1,2.5,0,3\n1,2.5,2.36,4\n"
    ds = read_sieve(write(tmp_path, "sieve.csv", text))
    np.testing.assert_allclose(ds.aperture, [2.36e-3, 0])
    assert ds.stage.values.tolist() == ["0", "2.5"]
    np.testing.assert_allclose(ds.mass_retained.sel(stage="2.5").squeeze(), [4e-3, 3e-3])


@pytest.mark.parametrize(
    ("rows", "line", "words"),
    [
        ("1,before,4.75,1\n1,before,3.35,1\n1,before,4.0,1\n", 4, "monotonic"),
        ("1,before,4.75,1\n1,before,3.35,1\n1,after,0,1\n1,after,3.35,1\n", 5, "monotonic"),
        ("1,before,4.75,1\n1,before,4.75,2\n", 3, "duplicate"),
        ("1,before,4.75,1\n1,during,3.35,1\n", 3, "stage"),
        ("1,before,-1,1\n", 2, "negative aperture"),
        ("1,before,1,-1\n", 2, "negative mass"),
    ],
)
def test_sieve_faults(tmp_path, rows, line, words):
    path = write(tmp_path, "sieve.csv", "test_id,stage,aperture_mm,mass_g\n" + rows)
    with pytest.raises(RecordingError) as e:
        read_sieve(path)
    assert fault(e).line == line and words in fault(e).fault


def test_sieve_covariate_must_be_constant_per_block(tmp_path):
    text = "test_id,stage,aperture_mm,mass_g,depth_mm\n1,after,2,1,5\n1,after,1,1,6\n"
    with pytest.raises(RecordingError) as e:
        read_sieve(write(tmp_path, "sieve.csv", text))
    assert fault(e).line == 3


def test_bed_curve(tmp_path):
    text = "test_id,displacement_mm,force_kN,base_force_N\n1,0,0,0\n1,0.5,0.2,150\n"
    ds = read_bed_curve(write(tmp_path, "bed_curve.csv", text))
    np.testing.assert_allclose(ds.force, [0, 200])
    np.testing.assert_allclose(ds.base_force, [0, 150])


@pytest.mark.parametrize(
    ("kind", "text"),
    [
        ("crushing", CRUSHING),
        ("sieve", SIEVE),
        ("fragments", "particle_id,parent_diameter_mm,fragment_size_mm\n1,4,3\n1,4,2.5\n"),
        (
            "curves",
            "particle_id,time_s,displacement_mm,force_N,diameter_mm\n1,0,0,0,4\n1,0.1,0.1,0.5,4\n",
        ),
        ("bed_curve", "test_id,displacement_mm,force_N\n1,0,0\n1,1,20\n"),
    ],
)
def test_csv_and_netcdf_round_trip(tmp_path, kind, text):
    original = read_recording(write(tmp_path, f"{kind}.csv", text))
    write_csv(original, tmp_path / "out.csv")
    again = read_recording(tmp_path / "out.csv", kind)
    drop = {"source_file"}
    assert {k: v for k, v in again.attrs.items() if k not in drop} == {
        k: v for k, v in original.attrs.items() if k not in drop
    }
    xr.testing.assert_allclose(again, original, rtol=1e-11)
    write_netcdf(original, tmp_path / "out.nc")
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    with xr.open_dataset(tmp_path / "out.nc") as back:
        xr.testing.assert_identical(back.load(), original)


def test_netcdf_write_is_atomic(tmp_path):
    ds = read_crushing(write(tmp_path, "crushing.csv", CRUSHING))
    target = tmp_path / "archive.nc"
    target.write_bytes(b"previous")
    bad = ds.assign_attrs(bad={"a": 1})  # netCDF cannot store a dict attribute
    with pytest.raises((TypeError, ValueError)):
        write_netcdf(bad, target)
    assert target.read_bytes() == b"previous"
    assert sorted(os.listdir(tmp_path)) == ["archive.nc", "crushing.csv"]


def test_folder_and_setup(tmp_path):
    write(tmp_path, "crushing.csv", CRUSHING)
    write(tmp_path, "sieve.csv", SIEVE)
    write(tmp_path, "recording.toml",
          'material = "peppercorn"\n[setup]\ndie_diameter_mm = 40\nhumidity_pct = 45\n')
    out = read_recording_folder(tmp_path)
    assert set(out) == {"crushing", "sieve", "setup", "report"}
    assert {(Path(f["file"]).name, f["kind"], f["used"]) for f in out["report"]["files"]} == {
        ("crushing.csv", "crushing", True), ("sieve.csv", "sieve", True)}
    # a key no computation reads is kept and listed, never fatal
    assert out["report"]["setup"]["unused_keys"] == {"setup.humidity_pct": 45}
    assert out["setup"]["setup"]["humidity_pct"] == 45
    assert out["setup"]["setup"]["die_diameter_mm"] == 40
    write(tmp_path, "recording.toml", "material = \n")
    with pytest.raises(RecordingError, match="TOML"):
        read_recording_folder(tmp_path)
    with pytest.raises(RecordingError):
        read_recording_folder(tmp_path / "nope")


def test_conflicting_sieve_tables_of_a_folder_name_the_folder_and_both_files(tmp_path):
    """Two sieve tables disagreeing on a test's masses: the fault is between files, so the
    error names the folder (no line) and both files; found by tests/test_fuzz_shapes.py."""
    write(tmp_path, "f0 sieve.csv", "test,s >31.5 (mm),22.4 < s < 31.5 (mm)\nA0,0.00,100.00\n")
    write(tmp_path, "f1 sieve.csv", "test,s >31.5 (mm),22.4 < s < 31.5 (mm),16 < s < 22.4 (mm)"
          "\nA0,0.00,0.00,100.00\n")
    with pytest.raises(RecordingError) as info:
        read_recording_folder(tmp_path)
    e = info.value
    assert (e.path, e.line) == (str(tmp_path), None)
    assert "f0 sieve.csv, f1 sieve.csv overlap with different values" in e.fault
    assert "mass_retained" in e.fault and "compat=" not in e.fault


def test_builtin_unknown_material():
    with pytest.raises(MultiscaleError, match="no built-in"):
        builtin_recordings("gravel")


# ----------------------------------------------------------------------------- fuzzing

READERS = [read_crushing, read_curves, read_fragments, read_sieve, read_bed_curve]
VALID = {
    read_crushing: CRUSHING,
    read_sieve: SIEVE,
    read_fragments: "particle_id,parent_diameter_mm,fragment_size_mm\n1,4,3\n1,4,2.5\n"
    "2,3,1\n2,3,1\n",
    read_curves: "particle_id,time_s,displacement_mm,force_N,diameter_mm\n1,0,0,0,4\n1,0.1,0.1,"
    "0.5,4\n2,0,0,0,3\n2,0.2,0.3,2,3\n",
    read_bed_curve: "test_id,displacement_mm,force_N,base_force_N\n1,0,0,0\n1,1,20,19\n",
}


def only_own_errors(reader, path):
    try:
        reader(path)
    except RecordingError as err:
        assert err.fault and err.path == str(path)
        # lines as the reader (and any editor) counts them: CR, LF and CRLF all end a line
        raw = path.read_bytes().replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        assert err.line is None or 1 <= err.line <= raw.count(b"\n") + 1
        where = f"{path}, line {err.line}: " if err.line is not None else f"{path}: "
        assert str(err).startswith(where) and "\n" not in str(err)


@given(data=st.binary(max_size=400), which=st.sampled_from(READERS))
def test_fuzz_random_bytes(tmp_path_factory, data, which):
    path = tmp_path_factory.mktemp("fuzz") / "f.csv"
    path.write_bytes(data)
    only_own_errors(which, path)


CELL = st.one_of(
    st.text(alphabet=string.printable, max_size=8),
    st.sampled_from(
        [
            "nan",
            "inf",
            "-inf",
            "-1",
            "0",
            "1e400",
            "1e20",
            "before",
            "after",
            "",
            '"',
            "9" * 30,
            "-0",
            "1_0",
            "0x10",
            "١",
            "\u00a0",
        ]
    ),
)


@given(which=st.sampled_from(READERS), data=st.data())
def test_fuzz_permuted_and_corrupted(tmp_path_factory, which, data):
    lines = [line for line in VALID[which].splitlines() if not line.startswith("#")]
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    order = data.draw(st.permutations(range(len(header))))
    header = [header[i] for i in order]
    rows = [[r[i] for i in order] for r in rows]
    for _ in range(data.draw(st.integers(0, 3))):
        i = data.draw(st.integers(0, len(rows)))
        j = data.draw(st.integers(0, len(header) - 1))
        target = header if i == len(rows) else rows[i]
        target[j] = data.draw(CELL)
    if data.draw(st.booleans()):
        rows = data.draw(st.permutations(rows))
    text = "\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n"
    path = tmp_path_factory.mktemp("fuzz") / "f.csv"
    path.write_text(text, encoding="utf-8")
    only_own_errors(which, path)


@given(which=st.sampled_from(READERS), data=st.data())
def test_fuzz_column_permutation_keeps_values(tmp_path_factory, which, data):
    lines = [line for line in VALID[which].splitlines() if not line.startswith("#")]
    header = lines[0].split(",")
    order = data.draw(st.permutations(range(len(header))))
    text = "\n".join(",".join(line.split(",")[i] for i in order) for line in lines) + "\n"
    folder = tmp_path_factory.mktemp("perm")
    (folder / "a.csv").write_text(VALID[which], encoding="utf-8")
    (folder / "b.csv").write_text(text, encoding="utf-8")
    a, b = which(folder / "a.csv"), which(folder / "b.csv")
    for name in a.data_vars:
        xr.testing.assert_identical(a[name], b[name])


# ----------------------------------------------------------------------------- built-in data

# literal paper values: Table 2 size (mm); Table 3 max, min, mean, median, sd (N);
# Table 5 c min, max, mean; fragment counts from the text; Table 6 E (Pa)
PAPER = {
    "mustard_seed": ((1.6, 2.6), (36.11, 5.91, 21.68, 20.83, 4.47), None, None, None),
    "peppercorn": (
        (3.4, 5.4),
        (123.56, 12.31, 61.10, 56.45, 26.36),
        (4.05, 13.99, 6.38),
        (3, 5),
        0.54e9,
    ),
    "cane_sugar": (
        (0.8, 2.2),
        (57.25, 1.13, 15.16, 14.09, 9.11),
        (1.82, 4.03, 2.71),
        (21, 65),
        4.99e9,
    ),
    "cake_decoration": (
        (1.2, 2.0),
        (40.82, 5.23, 22.45, 22.29, 6.73),
        (2.81, 9.06, 4.54),
        (8, 111),
        2.66e9,
    ),
}


@pytest.mark.parametrize("material", sorted(PAPER))
def test_builtin_crushing_reproduces_tables_2_and_3(material):
    size, table3, *_ = PAPER[material]
    rec = read_recording_folder(builtin_recordings(material))
    ds = rec["crushing"]
    assert "not measurements" in ds.attrs["provenance"]
    assert rec["setup"]["reconstructed"] is True and rec["setup"]["material"] == material
    f = ds.crushing_force.values
    assert f.size == 100 and (ds.broken == 1).all()
    stats = (f.max(), f.min(), f.mean(), np.median(f), f.std(ddof=1))
    for got, want in zip(stats, table3, strict=True):
        assert abs(got - want) < 0.005 + 1e-9  # equal at the printed precision
    d_mm = ds.diameter.values * 1e3
    assert d_mm.min() == pytest.approx(size[0]) and d_mm.max() == pytest.approx(size[1])


@pytest.mark.parametrize("material", ["peppercorn", "cane_sugar", "cake_decoration"])
def test_builtin_fragments_reproduce_table_5_and_counts(material):
    from multiscale.comminution.breakage import fit_c

    _, _, table5, counts, _ = PAPER[material]
    ds = read_fragments(builtin_recordings(material) / "fragments.csv")
    assert "not measurements" in ds.attrs["provenance"]
    ids = np.unique(ds.particle_id)
    assert ids.size == 10
    c, n, n90 = [], [], []
    for pid in ids:
        sizes = ds.fragment_size.values[ds.particle_id.values == pid]
        c.append(fit_c(sizes)[0])
        n.append(sizes.size)
        m = np.sort(sizes**3)[::-1]
        n90.append(int(np.searchsorted(np.cumsum(m) / m.sum(), 0.9 - 1e-12)) + 1)
    assert round(min(c), 2) == table5[0] and round(max(c), 2) == table5[1]
    assert round(float(np.mean(c)), 2) == table5[2]
    assert min(n) == counts[0] and max(n) == counts[1]
    if material == "cane_sugar":  # 3 to 10 fragments carry 90 % of the mass
        assert min(n90) >= 3 and max(n90) <= 10
    parent = ds.parent_diameter.values
    rel_sum = [
        np.sum(
            (
                ds.fragment_size.values[ds.particle_id.values == p]
                / parent[ds.particle_id.values == p][0]
            )
            ** 3
        )
        for p in ids
    ]
    assert min(rel_sum) > 1.0  # Eq 6 sums above unity for non-spherical fragments


@pytest.mark.parametrize("material", sorted(PAPER))
def test_builtin_curves_break_at_the_crushing_force(material):
    from multiscale.curves import analyse_curves

    rec = read_recording_folder(builtin_recordings(material))
    out = analyse_curves(rec["curves"])
    crushing = rec["crushing"].set_xindex("particle_id")
    expect = crushing.crushing_force.sel(particle_id=out.particle_id.values).values
    np.testing.assert_allclose(out.crushing_force, expect, rtol=1e-12)
    assert (out.sudden_drop == (material != "mustard_seed")).all()
    if PAPER[material][4]:
        np.testing.assert_allclose(out.E, PAPER[material][4], rtol=0.05)


@pytest.fixture(scope="module")
def reconstruction():
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "studies" / "reconstruct_recordings.py"
    spec = importlib.util.spec_from_file_location("reconstruct_recordings", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reconstruction_is_deterministic(tmp_path, reconstruction):
    reconstruction.main(tmp_path)
    for material in PAPER:
        shipped = builtin_recordings(material)
        # the reconstruction's files (the synthetic bed recording beside them has its own script)
        names = sorted(p.name for p in (tmp_path / material).iterdir())
        assert names
        for name in names:
            assert (tmp_path / material / name).read_bytes() == (shipped / name).read_bytes()


# Table 4 (logistic a in N, b, R^2, least squares), fitted by the paper to the 100 measured
# forces; the reconstruction never uses it, so it is an independent check of the shape.
TABLE4 = {
    "mustard_seed": (21.19, 8.99, 0.9919),
    "peppercorn": (56.44, 3.57, 0.9962),
    "cane_sugar": (13.42, 2.75, 0.9904),
    "cake_decoration": (21.77, 5.71, 0.9971),
}


@pytest.mark.parametrize("material", sorted(TABLE4))
def test_reconstructed_forces_have_a_smooth_s_shaped_distribution(material):
    """A smooth S-curve like the measured one, not a pile-up near the median plus outliers.

    The measured forces gave logistic R^2 > 0.99 (Table 4); a reconstruction concentrated at
    the median with a few far values to reach max/min/sd gives R^2 ~ 0.96 and b far above
    Table 4. Table 4's a and b must lie in the bootstrap 95 % interval of our fit.
    """
    from multiscale.comminution.strength import fit_strength

    a, b, _ = TABLE4[material]
    ds = read_recording_folder(builtin_recordings(material))["crushing"]
    fit = fit_strength(
        ds.crushing_force.values, method="lsq", n_boot=200, rng=np.random.default_rng(0)
    )
    assert fit.r2 > 0.985
    lo, hi = fit.intervals["a"]
    assert lo <= a <= hi
    lo, hi = fit.intervals["b"]
    assert lo <= b <= hi


def test_reconstruct_forces_hits_table_3_for_any_seed(reconstruction):
    """The five statistics are exact (0.01 N) whatever the jitter, and the order is smooth."""
    for material, spec in reconstruction.MATERIALS.items():
        for seed in range(5):
            f = reconstruction.reconstruct_forces(np.random.default_rng(seed), spec["table3"])
            got = reconstruction.force_statistics(f)
            assert [round(v, 2) for v in got] == [round(v, 2) for v in spec["table3"]], material
            np.testing.assert_allclose(f * 100, np.round(f * 100), atol=1e-6)  # 0.01 N steps
            gaps = np.diff(np.sort(f))
            # no pile-up: 10 consecutive sorted values span more than 0.05 sd (at the mode of a
            # normal, 10 of 100 span 0.1 sqrt(2 pi) = 0.25 sd; the peaked shape had ~0.01)
            assert np.min(np.convolve(gaps, np.ones(9), "valid")) > 0.05 * spec["table3"][4]


def test_reconstruction_tables_match_package_tables(reconstruction):
    import tomllib
    from pathlib import Path

    import multiscale

    path = Path(multiscale.__file__).parent / "data" / "paper_tables.toml"
    tables = tomllib.loads(path.read_text(encoding="utf-8"))["materials"]
    for material, spec in reconstruction.MATERIALS.items():
        t = tables[material]
        assert tuple(t["size_mm"]) == spec["size_mm"]
        f = t["crushing_force_N"]
        assert (f["maximum"], f["minimum"], f["mean"], f["median"], f["std"]) == spec["table3"]
        if spec["fragments"]:
            b = t["breakage"]
            assert (b["c_min"], b["c_max"], b["c_mean"]) == spec["fragments"]["c"]
            assert tuple(t["fragment_count"]) == spec["fragments"]["count"]
            assert t["elastic"]["youngs_modulus_GPa"] == spec["E_GPa"]


@given(data=st.data())
def test_sieve_round_trip_random_grids(tmp_path_factory, data):
    from multiscale.sieves import DEFAULT_APERTURES

    n_test = data.draw(st.integers(1, 3))
    stages = data.draw(st.sampled_from([["before", "after"], ["0", "2.5", "5"], ["after"]]))
    keep = data.draw(st.lists(st.booleans(), min_size=9, max_size=9))
    apertures = np.array([a for a, k in zip(DEFAULT_APERTURES, keep, strict=True) if k] or [0.0])
    shape = (n_test, len(stages), apertures.size)
    mass = data.draw(
        st.lists(st.floats(0, 10), min_size=int(np.prod(shape)), max_size=int(np.prod(shape)))
    )
    mass = np.array(mass).reshape(shape) * 1e-3
    holes = data.draw(st.lists(st.booleans(), min_size=mass.size, max_size=mass.size))
    mass[np.array(holes).reshape(shape)] = np.nan
    mass[0] = np.nan_to_num(mass[0])  # the first test has every stage and sieve
    mass[:, :, 0] = np.nan_to_num(mass[:, :, 0])  # every (test, stage) has a row
    ds = xr.Dataset(
        {"mass_retained": (("test", "stage", "aperture"), mass, {"units": "kg"})},
        coords={"test": np.arange(1, n_test + 1), "stage": stages, "aperture": apertures},
        attrs={"recording_kind": "sieve", "material": "peppercorn"},
    )
    path = tmp_path_factory.mktemp("sieve") / "sieve.csv"
    write_csv(ds, path)
    back = read_sieve(path)
    assert back.stage.values.tolist() == stages
    np.testing.assert_allclose(back.aperture, apertures)
    np.testing.assert_allclose(back.mass_retained, mass, rtol=1e-11, atol=1e-15)
