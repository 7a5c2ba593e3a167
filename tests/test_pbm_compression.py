import numpy as np
import pytest
import xarray as xr
from hypothesis import given
from hypothesis import strategies as st
from test_pbm_standins import ClosedFormSelection

from pbm import (
    CompressionModel,
    PBMError,
    PowerLawBed,
    SizeGrid,
    StressPath,
    breakage_matrix,
    compress,
    regroup,
    write_netcdf,
)

try:
    from multiscale.comminution.breakage import BreakageFunction
except ImportError:  # the comminution helper's module has not landed yet
    from test_pbm_standins import PowerBreakage as BreakageFunction

from multiscale.comminution.selection import Selection
from multiscale.comminution.strength import Logistic

SIEVES = np.array([5.6, 4.75, 4.0, 3.35, 2.8, 2.36, 1.7, 1.18]) * 1e-3


def _reference_cohorts(feed, b, table, stress, memory):
    """Slow reference: one cohort per birth stage, each with its own running maximum."""
    n_stages, n1 = table.shape
    cohorts = [[feed.copy(), None]]  # mass, running-max stage index (None = untested)
    born_at = [-1]
    out = []
    for n in range(n_stages):
        broken = np.zeros(n1)
        for c, (m, kmax) in enumerate(cohorts):
            if memory:
                seen = [born_at[c]] if born_at[c] >= 0 else []
                k_new = max(seen + [n], key=lambda k: (stress[k], -k)) if kmax is None else (
                    n if stress[n] > stress[kmax] else kmax)
                p_prev = np.zeros(n1) if kmax is None else table[kmax]
                p_now = table[k_new]
                left = 1 - p_prev
                s = np.where(left > 0, (p_now - p_prev) / np.where(left > 0, left, 1), 1.0)
                cohorts[c][1] = k_new
            else:
                s = table[n]
            br = s * m
            cohorts[c][0] = m - br
            broken += br
        cohorts.append([b @ broken, None])
        born_at.append(n)
        out.append(sum(c[0] for c in cohorts))
    return np.array(out)


def _model(grid, c=3.0, r=0.8, k=1e-4, memory=True):
    return CompressionModel(grid, ClosedFormSelection(k), BreakageFunction(c=c, dmax_ratio=r),
                            memory=memory)


paths = st.lists(st.floats(0.0, 5e6), min_size=1, max_size=25)


@given(
    st.floats(2e-3, 1e-2), st.floats(2.0, 50.0), st.integers(1, 40),
    st.floats(0.3, 12.0), st.floats(0.1, 1.0), st.floats(5.0, 150.0), st.floats(1.0, 9.0),
    paths, st.booleans(), st.integers(0, 2**31),
)
def test_mass_conserved(top, ratio, n, c, r, a, b_strength, stresses, memory, seed):
    grid = SizeGrid.geometric(top, top / ratio, n)
    feed = np.random.default_rng(seed).random(n + 1) + 1e-3
    sel = Selection(Logistic(a, b_strength))
    path = StressPath(np.arange(len(stresses)) * 1e-4, stresses)
    res = compress(feed, grid, sel, BreakageFunction(c=c, dmax_ratio=r), path, memory=memory)
    rel = np.abs(res.mass.sum(axis=1) - feed.sum()) / feed.sum()
    assert rel.max() <= 1e-12
    assert np.all(res.mass >= -1e-15 * feed.sum())


def test_zero_load_leaves_feed_unchanged():
    grid = SizeGrid.sieves(SIEVES)
    feed = np.arange(1.0, grid.n_classes + 2)
    res = _model(grid).predict(feed, StressPath(np.linspace(0, 1e-3, 5), np.zeros(5)))
    np.testing.assert_array_equal(res.mass, np.broadcast_to(feed, res.mass.shape))
    assert np.all(res.broken == 0)


def test_single_stage_hand_computed():
    grid = SizeGrid([8e-3, 4e-3, 2e-3])  # two classes + pan
    k, sigma = 2e-1, 3e4
    model = _model(grid, c=2.0, r=1.0, k=k)
    feed = np.array([2.0, 1.0, 0.5])
    res = model.predict(feed, StressPath([1e-3], [sigma]))
    d = grid.diameters[:2]
    s = k * sigma * d**2 / (1 + k * sigma * d**2)
    b = breakage_matrix(grid, BreakageFunction(c=2.0, dmax_ratio=1.0))
    broken = np.array([s[0] * 2.0, s[1] * 1.0, 0.0])
    expect = feed - broken + b @ broken
    np.testing.assert_allclose(res.mass[0], expect, rtol=1e-14)


@given(paths, st.integers(1, 4))
def test_memory_unfragmented_top_class_depends_only_on_peak(stresses, refine):
    # fragments can never stay in the top class (d_max < lower edge): its mass is the
    # feed's survivors, (1 - P(d0, max sigma)) whatever the path and its subdivision.
    grid = SizeGrid([8e-3, 4e-3, 2e-3, 1e-3])
    k = 1e-4
    model = _model(grid, r=0.45, k=k)
    feed = np.array([1.0, 0.0, 0.0, 0.0])
    s = np.repeat(np.asarray(stresses), refine)
    res = model.predict(feed, StressPath(np.arange(s.size) * 1e-4, s))
    t = k * np.maximum.accumulate(s) * grid.diameters[0] ** 2
    np.testing.assert_allclose(res.mass[:, 0], 1.0 / (1.0 + t), rtol=1e-13)


@given(paths, st.booleans(), st.floats(0.2, 1.0))
def test_pools_equal_explicit_birth_cohorts(stresses, memory, r):
    grid = SizeGrid.geometric(8e-3, 0.5e-3, 9)
    model = _model(grid, r=r, k=3e-4, memory=memory)
    feed = np.linspace(1.0, 2.0, grid.n_classes + 1)
    path = StressPath(np.arange(len(stresses)) * 1e-4, stresses)
    res = model.predict(feed, path)
    ref = _reference_cohorts(feed, model.matrix, res.selection, path.stress, memory)
    np.testing.assert_allclose(res.mass, ref, rtol=1e-12, atol=1e-14)


@given(st.lists(st.floats(0.0, 2e6), min_size=2, max_size=20), st.floats(1.0, 5.0))
def test_more_compression_never_coarser(increments, factor):
    grid = SizeGrid.sieves(SIEVES).refine(2)
    feed = grid.bin(np.random.default_rng(3).uniform(3.4e-3, 5.1e-3, 200))
    sel = Selection(Logistic(56.44, 3.57))
    model = CompressionModel(grid, sel, BreakageFunction(c=4.0, dmax_ratio=0.9))
    s = np.cumsum(increments)
    ds = model.predict(feed, StressPath(np.arange(s.size) * 1e-4, s)).to_dataset()
    passing = ds["cumulative_passing"].values
    assert np.all(np.diff(passing, axis=0) >= -1e-14)  # along the path
    ds2 = model.predict(feed, StressPath(np.arange(s.size) * 1e-4, factor * s)).to_dataset()
    assert np.all(ds2["cumulative_passing"].values[-1] >= passing[-1] - 1e-14)  # higher load


def test_memory_off_breaks_again_at_same_stress():
    grid = SizeGrid.sieves(SIEVES)
    feed = grid.bin([5.0e-3] * 10)
    path = StressPath(np.arange(4) * 1e-4, np.full(4, 2e5))
    with_memory = _model(grid, k=1e-3).predict(feed, path).mass
    without = _model(grid, k=1e-3, memory=False).predict(feed, path).mass
    assert without[-1, 1] < with_memory[-1, 1]
    assert np.all(np.diff(without[:, 1]) < 0)


def test_dataset_units_netcdf_and_regroup(tmp_path):
    coarse = SizeGrid.sieves(SIEVES)
    grid = coarse.refine(3)
    feed = grid.bin(np.random.default_rng(0).uniform(3.4e-3, 5.1e-3, 300),
                    np.full(300, 5e-5))
    bed = PowerLawBed(modulus=5e7, exponent=1.5, height=0.02)
    path = StressPath.from_law(bed, np.linspace(0, 5e-3, 30))
    sel = Selection(Logistic(56.44, 3.57))
    res = compress(feed, grid, sel, BreakageFunction(c=6.38, dmax_ratio=0.8), path)
    ds = res.to_dataset(density=1100.0)
    assert set(ds.dims) == {"displacement", "aperture"}
    for name in list(ds.data_vars) + list(ds.coords):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name
    a = ds["aperture"].values
    assert a[-1] == 0 and np.all(np.diff(a) < 0)
    np.testing.assert_allclose(ds["mass_fraction"].sum("aperture"), 1.0, rtol=1e-12)
    assert np.all(ds["n_broken"].values >= 0) and ds["n_broken"].values[-1].sum() > 0
    sv = regroup(ds, SIEVES)
    np.testing.assert_array_equal(sv["aperture"].values, np.concatenate([SIEVES, [0.0]]))
    np.testing.assert_allclose(sv["mass_retained"].sum("aperture"),
                               ds["mass_retained"].sum("aperture"), rtol=1e-13)
    path_nc = tmp_path / "pbm.nc"
    write_netcdf(ds, path_nc)
    back = xr.load_dataset(path_nc)
    xr.testing.assert_allclose(back, ds)
    assert back["mass_fraction"].attrs["units"] == "1"


def test_stress_from_force_and_fitted_law():
    s = np.linspace(0, 5e-3, 400)
    area = np.pi * 0.02**2
    bed = PowerLawBed(modulus=3e7, exponent=2.2, height=0.03)
    force = bed.stress(s) * area
    path = StressPath.from_force(s, force, area, n_stages=50)
    assert path.n_stages == 50
    np.testing.assert_allclose(path.stress, bed.stress(path.displacement), rtol=1e-3, atol=1.0)
    fit = PowerLawBed.fit(s, bed.stress(s), height=0.03)
    assert fit.exponent == pytest.approx(2.2, rel=1e-10)
    assert fit.modulus == pytest.approx(3e7, rel=1e-10)


def test_bad_input_raises_pbm_error():
    grid = SizeGrid.sieves(SIEVES)
    model = _model(grid)
    path = StressPath([0.0, 1e-3], [0.0, 1e5])
    with pytest.raises(PBMError):
        model.predict(np.ones(grid.n_classes), path)  # pan missing
    with pytest.raises(PBMError):
        model.predict(-np.ones(grid.n_classes + 1), path)
    with pytest.raises(PBMError):
        StressPath([0.0, 1e-3], [0.0, -1.0])

    class Decreasing:
        def probability(self, diameter, stress):
            return np.exp(-np.asarray(stress) * np.asarray(diameter) ** 0)

    with pytest.raises(PBMError):
        CompressionModel(grid, Decreasing(), BreakageFunction(c=2.0, dmax_ratio=0.5)).predict(
            np.ones(grid.n_classes + 1), path)
