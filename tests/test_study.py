"""The main job end to end (--quick): archive, figures, summary, `multiscale show`."""

import json

import numpy as np
import pytest
import xarray as xr

from multiscale import archive
from multiscale.cli import main
from multiscale.study import run_study, show_archive


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    return run_study("peppercorn", output=out, quick=True)


def test_quick_study_leaves_archive_figures_and_table(quick_study):
    r = quick_study
    assert r.archive_path.is_file() and r.archive_path.suffix == ".nc"
    for png in r.figures:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    names = {p.name for p in r.figures}
    assert {"fig04_strength.png", "fig06_breakage.png", "fig09_fragments.png",
            "fig11_initial_sizes.png", "fig12_bed.png", "fig13_sieve.png"} <= names
    assert "Table 4" in r.table and "particles broken" in r.table
    groups, attrs = archive.read_archive(r.archive_path)
    for g in ("fits/strength_lsq", "dem/single", "dem/bed_0", "pbm/prediction",
              "comparison/sieve", "comparison/bed_curve", "comparison/broken"):
        assert g in groups
    assert float(groups["comparison/broken"]["n_broken"].sel(source="paper")) == 43
    config = json.loads(attrs["configuration"])
    assert config["study"]["quick"] is True and attrs["seed"] == config["study"]["seed"]
    cmp_ = groups["comparison/sieve"]
    for name in cmp_.data_vars:
        assert "units" in cmp_[name].attrs and "long_name" in cmp_[name].attrs
    # mass fractions of every source sum to one; the DEM conserved the bed's mass
    np.testing.assert_allclose(cmp_["mass_fraction"].sum("aperture"), 1.0, rtol=1e-12)
    bed = groups["dem/bed_0"]
    total = float(bed["mass"].sum() + bed["fines_mass_total"])
    assert total == pytest.approx(float(bed["initial_mass"]), rel=1e-12)
    # single-particle DEM: break force equals the drawn strength within one step's increment
    single = groups["dem/single"]
    assert float(single["relative_error"].max()) < 0.01


def test_archive_reads_back_identical_and_show_redraws(quick_study, tmp_path, capsys):
    groups, _ = archive.read_archive(quick_study.archive_path)
    again = archive.write_archive(groups, tmp_path / "copy.nc")
    back, _ = archive.read_archive(again)
    for name, ds in groups.items():
        xr.testing.assert_identical(back[name], ds)
    text = show_archive(quick_study.archive_path, figures_dir=tmp_path / "figs")
    assert "comparison/sieve" in text and "sieve after compression" in text
    for name in ("fig04_strength.png", "fig06_breakage.png", "fig12_bed.png", "fig13_sieve.png"):
        assert (tmp_path / "figs" / name).is_file()
    assert main(["show", str(quick_study.archive_path), "--figures", str(tmp_path / "f2")]) == 0
    assert "dem_broken" in capsys.readouterr().out
