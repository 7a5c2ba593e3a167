"""The DEM -> PBM link recovers a known force law from synthetic contact records."""

import math

import numpy as np
import pytest
import xarray as xr

from multiscale.coupling import contact_force_statistics
from multiscale.errors import MultiscaleError


def _synthetic(alpha=1.3, exponent=2.0, unloaded=0.1, seed=0, n_particles=300, n_times=40):
    rng = np.random.default_rng(seed)
    die = 0.04
    area = math.pi * die**2 / 4
    t = np.linspace(0.0, 0.1, n_times)
    platen_force = 6000.0 * (t / t[-1]) ** 1.5
    series = xr.Dataset({"platen_force": ("time", platen_force),
                         "displacement": ("time", 0.05 * t)}, coords={"time": t})
    d = rng.uniform(3.3e-3, 5.2e-3, n_particles)
    times = np.repeat(t, n_particles)
    diam = np.tile(d, n_times)
    x = rng.exponential(1.0, times.size) * (rng.random(times.size) >= unloaded) / (1 - unloaded)
    ref = 4.2e-3
    force = alpha * (platen_force.repeat(n_particles) / area) * ref**2 * (diam / ref) ** exponent
    contacts = xr.Dataset({"time": ("record", times), "diameter": ("record", diam),
                           "max_normal_force": ("record", force * x)})
    return contacts, series, die


def test_recovers_load_factor_shape_and_size_exponent():
    contacts, series, die = _synthetic(alpha=1.3, exponent=2.0, unloaded=0.1)
    stats = contact_force_statistics(contacts, series, die, history="snapshot")
    # 10^4 exponential records: the ratio estimator's relative sd is ~1 %
    assert stats.alpha == pytest.approx(1.3, rel=0.04)
    assert stats.size_exponent == pytest.approx(2.0, abs=0.15)
    assert stats.fraction_unloaded == pytest.approx(0.1, abs=0.02)
    # unit mean (zeros included); X = E / 0.9 with prob 0.9, so P(X > y) = 0.9 exp(-0.9 y)
    x = stats.shape.force
    q = stats.shape.probability
    mean = np.trapezoid(x, q)
    assert mean == pytest.approx(1.0, rel=0.02)
    y = 1.8
    assert 1.0 - stats.shape.cdf(y) == pytest.approx(0.9 * math.exp(-0.9 * y), rel=0.1)
    model = stats.force_model()
    assert model.alpha == stats.alpha


def test_detects_a_size_exponent_other_than_two():
    contacts, series, die = _synthetic(exponent=3.0, seed=1)
    stats = contact_force_statistics(contacts, series, die, history="snapshot")
    assert stats.size_exponent == pytest.approx(3.0, abs=0.15)
    ds = stats.dataset
    assert set(ds["alpha"].dims) == {"displacement", "size_class"}
    for name in ds.data_vars:
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs


def test_rejects_records_without_load():
    contacts, series, die = _synthetic()
    series = series.assign(platen_force=series["platen_force"] * 0.0)
    with pytest.raises(MultiscaleError):
        contact_force_statistics(contacts, series, die)


def test_running_maximum_follows_each_particle_and_keeps_the_vanished():
    """Force history = running max per particle; a particle that disappears keeps its X."""
    die = 0.04
    area = math.pi * die**2 / 4
    t = np.array([0.0, 1.0, 2.0, 3.0])
    series = xr.Dataset({"platen_force": ("time", area * np.array([1.0, 2.0, 4.0, 8.0])),
                         "displacement": ("time", t * 1e-3)}, coords={"time": t})
    d = 1e-3
    # particle 0: forces 1, 5, 2, 8 (N); particle 1: 4, 4, then gone (broke)
    times = np.array([0.0, 1.0, 2.0, 3.0, 0.0, 1.0])
    pid = np.array([0, 0, 0, 0, 1, 1])
    force = np.array([1.0, 5.0, 2.0, 8.0, 4.0, 4.0])
    contacts = xr.Dataset({"time": ("record", times), "particle_id": ("record", pid),
                           "diameter": ("record", np.full(6, d)),
                           "max_normal_force": ("record", force)})
    stats = contact_force_statistics(contacts, series, die, min_stress_fraction=0.0)
    # histories: p0 -> 1, 5, 5, 8; p1 -> 4, 4, then X frozen: 4 * 4/2 = 8, 4 * 8/2 = 16
    hist = np.array([1, 5, 5, 8, 4, 4, 8, 16.0])
    sig = np.array([1, 2, 4, 8, 1, 2, 4, 8.0])
    ratio = hist / (sig * d**2)
    assert stats.alpha == pytest.approx(ratio.mean(), rel=1e-12)
    assert stats.shape.force[-1] == pytest.approx(ratio.max() / ratio.mean(), rel=1e-12)
    snap = contact_force_statistics(contacts, series, die, min_stress_fraction=0.0,
                                    history="snapshot")
    assert snap.alpha < stats.alpha
