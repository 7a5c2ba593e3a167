"""The bed scenario: the LIGGGHTS packing compressed like LIGGGHTS (spread from nanometre
perturbations), a small bed end-to-end (determinism, containment, Dataset, netCDF, VTK), and the
quasi-static check of the platen speed (slow)."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from dem.contact import ContactModel
from dem.results import write_netcdf
from dem.scenarios import bed, compress_packing, load_packing

DATA = Path(__file__).parent / "data" / "liggghts"
CHECK_MM = np.array([3.0, 4.0, 5.0])


def _liggghts_forces():
    ref = np.genfromtxt(DATA / "bed_force_displacement.csv", delimiter=",", names=True)
    return np.interp(CHECK_MM, ref["displacement_mm"], ref["force_avg50_N"])


def _ensemble(speed=0.05, n_runs=8):
    pk = load_packing(DATA / "settled_bed_seed49979687.csv")
    out = []
    for seed in range(1, n_runs + 1):
        ds = compress_packing(pk, contact=ContactModel(damping="liggghts"), speed=speed,
                              perturbation=1e-9, seed=seed)
        r = np.hypot(ds.position[:, 0], ds.position[:, 1]) + ds.diameter / 2
        assert float(r.max()) < 0.020 + 0.25 * float(ds.diameter.min())  # stays in the cylinder
        out.append(np.interp(CHECK_MM * 1e-3, ds.displacement.values, ds.platen_force.values))
    return np.array(out)


def test_liggghts_curve_inside_our_spread():
    ours = _ensemble()
    ref = _liggghts_forces()
    lo, hi = ours.min(axis=0), ours.max(axis=0)
    assert np.all(lo <= ref) and np.all(ref <= hi), (lo, ref, hi)
    assert abs(ours[:, -1].mean() / ref[-1] - 1) < 0.10


@pytest.mark.slow
def test_half_speed_gives_the_same_curve():
    fast = _ensemble(0.05, 5).mean(axis=0)
    slow = _ensemble(0.025, 5).mean(axis=0)
    assert np.all(np.abs(slow / fast - 1)[1:] < 0.10)  # 4 and 5 mm, within the bed's spread


@pytest.fixture(scope="module")
def small_bed():
    # rolling resistance lets a thin bed come to rest (spheres otherwise roll on the base)
    kw = dict(n_particles=60, seed=11, compression=1e-3, settle_min=0.05, settle_max=0.8,
              settle_ke_ratio=1e-4,
              contact=ContactModel(rolling_friction=0.3))
    return bed(**kw), bed(**kw)


def test_small_bed_is_deterministic_and_contained(small_bed):
    a, b = small_bed
    for name in ("platen_force", "base_force", "kinetic_energy", "position"):
        np.testing.assert_array_equal(a[name].values, b[name].values)
    r = np.hypot(a.position[:, 0], a.position[:, 1]) + a.diameter / 2
    assert float(r.max()) < 0.020 + 0.1 * float(a.diameter.min())
    assert float((a.position[:, 2] - a.diameter / 2).min()) > -0.1 * float(a.diameter.min())
    assert a.attrs["settled"] == 1
    assert a.displacement.max() >= 1e-3
    assert a.platen_force.values[-1] > 0
    # force balance at the end: base carries platen load + weight (quasi-static)
    weight = float(a.mass.sum()) * 9.81
    assert a.base_force.values[-1] == pytest.approx(a.platen_force.values[-1] + weight, rel=0.1)


def test_small_bed_dataset_and_netcdf(small_bed, tmp_path):
    ds = small_bed[0]
    for name, var in ds.variables.items():
        assert "units" in var.attrs and "long_name" in var.attrs, name
    for key in ("seed", "friction_particle_particle", "friction_note", "particle_density_note",
                "packing_fraction", "bed_height_m", "dt_s", "damping_model"):
        assert key in ds.attrs
    # settled and after compression, the same definition (solid volume over cylinder volume up
    # to twice the solid centroid height) stays below random close packing. The bed is part of
    # a monolayer pressed 1 mm past its tallest sphere: a few spheres move, the centroid height
    # (and phi) by well under 1 %, either way (the end is a snapshot of spheres still rattling:
    # phi fell by 2e-4 relative on one machine, not on another), so only that is asserted
    vol = np.pi / 6 * ds.diameter.values**3
    h = 2 * np.sum(vol * ds.position.values[:, 2]) / vol.sum()
    phi_end = vol.sum() / (np.pi * 0.02**2 * h)
    phi_settled = ds.attrs["packing_fraction"]
    assert 0.2 < phi_settled < 0.74 and 0.2 < phi_end < 0.74
    assert phi_end == pytest.approx(phi_settled, rel=1e-2)
    path = write_netcdf(ds, tmp_path / "bed.nc")
    back = xr.load_dataset(path)
    np.testing.assert_array_equal(back.platen_force.values, ds.platen_force.values)
    assert back.attrs["seed"] == 11
