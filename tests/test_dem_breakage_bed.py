"""Break events in a bed: the LIGGGHTS 300-sphere packing compressed with (weakened)
peppercorn strengths through ``compress_packing(breakage=...)`` - mass balance, containment,
no energy from nowhere, determinism, the Dataset (event log, n_broken) and netCDF."""

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from dem.breakage import BreakageModel
from dem.contact import ContactModel
from dem.results import write_netcdf
from dem.scenarios import compress_packing, load_packing, single_particle
from multiscale.comminution.strength import Logistic
from multiscale.materials import get_material
from multiscale.sieves import sieve_analysis

DATA = Path(__file__).parent / "data" / "liggghts"
RADIUS = 0.020
PEPPER = get_material("peppercorn")


def _run(seed=3, compression=4.0e-3):
    pk = load_packing(DATA / "settled_bed_seed49979687.csv")
    # a weaker strength (a = 15 N instead of 56 N) so that a short compression breaks many
    model = BreakageModel(Logistic(15.0, PEPPER.logistic_b), PEPPER.breakage(), d_min=1e-3,
                          seed=seed)
    ds = compress_packing(pk, compression=compression, margin=0.0,
                          contact=ContactModel(particle=PEPPER.elastic()), breakage=model)
    return ds, pk


@pytest.fixture(scope="module")
def runs():
    return _run(), _run()


def test_bed_breakage_conserves_mass_and_contains_fragments(runs):
    ds, pk = runs[0]
    n_events = ds.sizes["event"]
    assert n_events >= 10
    assert np.any(ds.parent_generation.values == 0)
    # mass: particles + fines reservoir = initial mass = the packing's mass
    total = float(ds.mass.sum()) + float(ds.fines_mass_total)
    assert total == pytest.approx(float(ds.initial_mass), rel=1e-12)
    assert float(ds.initial_mass) == pytest.approx(float(pk["mass"].sum()), rel=1e-15)
    assert float(ds.fines_mass.sum()) == pytest.approx(float(ds.fines_mass_total), rel=1e-12)
    # containment: inside the cylinder, above the base, below the platen
    x, r = ds.position.values, ds.diameter.values / 2
    assert np.all(np.hypot(x[:, 0], x[:, 1]) + r < RADIUS + 0.1 * r)
    assert np.all(x[:, 2] - r > -0.1 * r)
    z_platen = ds.attrs["platen_start_z_m"] - float(ds.platen_displacement[-1])
    assert np.all(x[:, 2] + r < z_platen + 0.1 * r)
    # no energy from nowhere: kinetic energy never exceeds the work the platen has done (plus
    # the initial kinetic energy). When a load-bearing particle breaks, its neighbours spring
    # into the gap with the strain energy of their other contacts (~1 mJ), so speeds of order
    # 1 m/s are physical; fragments themselves start with at most 0.5 m/s (release bound)
    disp, force = ds.platen_displacement.values, ds.platen_force.values
    work = np.concatenate([[0.0], np.cumsum(0.5 * (force[1:] + force[:-1]) * np.diff(disp))])
    ke = ds.kinetic_energy.values
    assert np.all(ke <= ke[0] + work + 1e-9)
    assert float(np.max(np.linalg.norm(ds.velocity.values, axis=1))) < 5.0
    release = 0.5 * ds.parent_mass.values * ds.attrs["breakage_release_speed_m_s"] ** 2
    assert np.all(ds.elastic_energy_after.values <= release * (1 + 1e-9))
    # kinetic energy: an event changes it only through the parent's spin,
    # 1/2 w (I_fragments - I_parent) w, I_fragments <= m_p R^2 = 2.5 I_parent
    dke = ds.kinetic_energy_after.values - ds.kinetic_energy_before.values
    assert np.all(np.abs(dke) <= 1.5 * ds.parent_kinetic_energy.values)
    # sieve analysis: the same mass before and after, fines in the pan
    before = sieve_analysis(2 * pk["radius"], pk["mass"])
    after = sieve_analysis(ds.diameter.values, ds.mass.values,
                           fines_mass=float(ds.fines_mass_total))
    assert float(after.mass_retained.sum()) == pytest.approx(
        float(before.mass_retained.sum()), rel=1e-12)
    assert float(after.mass_retained.values[-1]) >= float(ds.fines_mass_total)


def test_bed_breakage_dataset(runs, tmp_path):
    ds, _ = runs[0]
    nb = ds.n_broken.values
    assert np.all(np.diff(nb) >= 0) and nb[0] == 0 and nb[-1] == ds.sizes["event"]
    off = ds.fragment_offset.values
    assert off[0] == 0 and off[-1] == ds.sizes["fragment"]
    assert np.array_equal(np.diff(off), ds.n_fragments.values)
    assert np.all(ds.fragment_diameters.values >= 1e-3 * (1 - 1e-12))
    for name, var in ds.variables.items():
        assert "units" in var.attrs and "long_name" in var.attrs, name
    back = xr.open_dataset(write_netcdf(ds, tmp_path / "bed.nc"))
    np.testing.assert_array_equal(back.fragment_diameters.values, ds.fragment_diameters.values)
    back.close()


def test_bed_breakage_is_deterministic(runs):
    (a, _), (b, _) = runs
    assert a.sizes["event"] == b.sizes["event"] > 0
    for name in a.data_vars:
        assert np.array_equal(a[name].values, b[name].values), name


def test_single_particle_scenario_with_breakage():
    model = BreakageModel(PEPPER.strength(), PEPPER.breakage(), seed=4)
    ds = single_particle(contact=ContactModel(particle=PEPPER.elastic()), travel=0.6e-3,
                         breakage=model, output_every=5)
    assert ds.sizes["event"] >= 1
    assert ds.parent_generation.values[0] == 0
    s, f = float(ds.parent_strength[0]), float(ds.break_force[0])
    assert s <= f <= 1.01 * s
    # the platen force drops at the break (Fig 3-like curve)
    t_b = float(ds.event_time[0])
    before = ds.platen_force.values[ds.time.values < t_b]
    after = ds.platen_force.values[ds.time.values > t_b + 2e-5]
    assert before.max() == pytest.approx(s, rel=0.05)
    assert after[:5].max() < 0.5 * s
    assert ds.n_broken.values[-1] == ds.sizes["event"]
