"""Archives: netCDF4 groups read back identical; an interrupted write leaves nothing behind."""

import os

import numpy as np
import pytest
import xarray as xr

from multiscale import archive
from multiscale.errors import MultiscaleError


def _groups():
    rng = np.random.default_rng(0)
    sieve = xr.Dataset(
        {"mass_fraction": (("source", "aperture"), rng.random((3, 4)),
                           {"units": "1", "long_name": "mass fraction retained"})},
        coords={"source": ("source", ["experiment", "dem", "pbm"]),
                "aperture": ("aperture", np.array([4.75, 3.35, 1.7, 0.0]) * 1e-3,
                             {"units": "m", "long_name": "sieve aperture"})},
        attrs={"reference": "experiment"})
    events = xr.Dataset(
        {"fragment_diameters": ("fragment", rng.random(7) * 1e-3, {"units": "m"}),
         "fragment_offset": ("event_edge", np.array([0, 3, 7]), {"units": "1"}),
         "broken": ("event", np.array([True, False]), {"units": "1"})},
        attrs={"seed": 3, "secondary": 1})
    return {"comparison/sieve": sieve, "dem/bed_0": events}


def test_round_trip_identical(tmp_path):
    groups = _groups()
    path = archive.write_archive(groups, tmp_path / "run.nc", archive.provenance({"k": 1}, 7))
    back, attrs = archive.read_archive(path)
    assert set(back) == set(groups)
    for name, ds in groups.items():
        xr.testing.assert_identical(back[name], ds)
    assert attrs["seed"] == 7 and attrs["configuration"] == '{"k": 1}'
    # also readable group by group and as a tree
    xr.testing.assert_identical(archive.read_dataset(path, group="comparison/sieve"),
                                groups["comparison/sieve"])
    with xr.open_datatree(path) as tree:
        assert "comparison" in tree.children


def test_interrupted_write_leaves_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "run.nc"
    archive.write_archive(_groups(), path)
    before = path.read_bytes()

    def broken(self, target, *args, **kwargs):
        with open(target, "wb") as fh:
            fh.write(b"half a file")
        raise KeyboardInterrupt  # the user pressed Ctrl-C mid-write

    monkeypatch.setattr(xr.DataTree, "to_netcdf", broken)
    with pytest.raises(KeyboardInterrupt):
        archive.write_archive(_groups(), path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["run.nc"]


def test_attributes_become_storable_and_missing_file_is_an_error(tmp_path):
    ds = xr.Dataset({"x": ("i", [1.0, 2.0])},
                    attrs={"flag": True, "none": None, "cfg": {"a": [1, 2]}, "p": tmp_path})
    path = archive.write_dataset(ds, tmp_path / "one.nc")
    back = archive.read_dataset(path)
    assert back.attrs["flag"] == 1 and back.attrs["none"] == "none"
    assert back.attrs["cfg"] == '{"a": [1, 2]}' and back.attrs["p"] == str(tmp_path)
    with pytest.raises(MultiscaleError, match="no such archive"):
        archive.read_archive(tmp_path / "missing.nc")


def test_damaged_archive_data_are_refused_not_returned(tmp_path):
    """Every numeric array carries a Fletcher-32 checksum: one flipped bit in the stored
    numbers (found in the file by their bytes) makes reading fail with the package's error."""
    groups = _groups()
    path = archive.write_archive(groups, tmp_path / "a.nc", {"seed": 1})
    raw = bytearray(path.read_bytes())
    numbers = groups["comparison/sieve"]["mass_fraction"].values.tobytes()
    at = raw.find(numbers)
    assert at > 0
    raw[at + 13] ^= 0x10
    damaged = tmp_path / "damaged.nc"
    damaged.write_bytes(raw)
    with pytest.raises(MultiscaleError, match="damaged.nc"):
        archive.read_archive(damaged)
    one = archive.write_dataset(groups["comparison/sieve"], tmp_path / "one.nc")
    raw = bytearray(one.read_bytes())
    raw[raw.find(numbers) + 13] ^= 0x10
    one.write_bytes(raw)
    with pytest.raises(MultiscaleError, match="one.nc"):
        archive.read_dataset(one)
