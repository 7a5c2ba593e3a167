"""Equivalence function: Hertz impact theory, its inverse, the DEM's elastic impact, selection."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dem.contact import ContactModel
from dem.impact import impact
from dem.material import ElasticMaterial
from multiscale.comminution.equivalence import Equivalence, ImpactSelection
from multiscale.comminution.fatigue import FatigueLaw
from multiscale.comminution.strength import make_strength
from multiscale.errors import MultiscaleError

GLASS = ElasticMaterial(63.0e9, 0.23, 2500.0, "glass")
STAINLESS = ElasticMaterial(193.0e9, 0.29, 7900.0, "stainless")
EQ = Equivalence.from_materials(GLASS, STAINLESS)


def test_force_matches_hertz_written_out():
    """F = 4/3 E* R^1/2 delta^3/2 with delta from energy balance 1/2 m v^2 = 8/15 E* R^1/2
    delta^5/2 (the work of the Hertz force), evaluated by hand for one case."""
    d, v = 60e-6, 120.0
    e_star = 1.0 / ((1 - 0.23**2) / 63e9 + (1 - 0.29**2) / 193e9)
    r = d / 2
    m = 2500.0 * math.pi / 6 * d**3
    delta = (0.5 * m * v**2 / (8.0 / 15.0 * e_star * math.sqrt(r))) ** 0.4
    assert EQ.overlap(d, v) == pytest.approx(delta, rel=1e-12)
    assert EQ.force(d, v) == pytest.approx(4 / 3 * e_star * math.sqrt(r) * delta**1.5,
                                           rel=1e-12)


@given(d=st.floats(1e-6, 1e-2), v=st.floats(0.1, 500.0), angle=st.floats(0.05, math.pi / 2),
       kappa=st.floats(0.0, 1.0))
def test_speed_inverts_force(d, v, angle, kappa):
    eq = EQ.with_tangential_weight(kappa)
    f = eq.force(d, v, angle)
    assert eq.speed(d, f, angle) == pytest.approx(v, rel=1e-9)


@given(d=st.floats(1e-5, 1e-2), v=st.floats(1.0, 300.0))
def test_scaling_laws(d, v):
    """F ~ d^2 v^(6/5); contact time ~ d v^(-1/5)."""
    assert EQ.force(2 * d, v) == pytest.approx(4 * EQ.force(d, v), rel=1e-9)
    assert EQ.force(d, 2 * v) == pytest.approx(2**1.2 * EQ.force(d, v), rel=1e-9)
    assert EQ.contact_time(2 * d, v) == pytest.approx(2 * EQ.contact_time(d, v), rel=1e-9)
    assert EQ.contact_time(d, 2 * v) == pytest.approx(2**-0.2 * EQ.contact_time(d, v),
                                                      rel=1e-9)


def test_angle_and_tangential_weight():
    v, d = 150.0, 50e-6
    assert EQ.normal_speed(v, math.radians(30)) == pytest.approx(75.0)
    assert EQ.force(d, v, math.radians(30)) == pytest.approx(EQ.force(d, 75.0))
    full = EQ.with_tangential_weight(1.0)
    assert full.force(d, v, math.radians(30)) == pytest.approx(EQ.force(d, v))
    half = EQ.with_tangential_weight(0.5)
    assert EQ.force(d, v, 0.3) < half.force(d, v, 0.3) < full.force(d, v, 0.3)


def test_bad_input_is_refused():
    with pytest.raises(MultiscaleError, match="tangential_weight"):
        Equivalence(63e9, 0.23, 2500, tangential_weight=1.5)
    with pytest.raises(MultiscaleError, match="angles"):
        EQ.force(50e-6, 100.0, 2.0)
    with pytest.raises(MultiscaleError, match="diameters"):
        EQ.force(-1.0, 100.0)


@pytest.mark.parametrize("d, v, angle", [(55e-6, 100.0, 90.0), (40e-6, 215.0, 90.0),
                                         (70e-6, 165.0, 40.0)])
def test_dem_elastic_impact_is_the_hertz_limit(d, v, angle):
    """An elastic, frictionless DEM impact peaks at the Hertz equivalent force and rebounds
    with the normal speed it came with; the tangential speed is kept."""
    contact = ContactModel(particle=GLASS, wall=STAINLESS, restitution_pw=1.0, friction_pw=0.0)
    theta = math.radians(angle)
    ds = impact([d], v, theta, contact=contact)
    assert int(ds.impact_complete[0]) == 1
    assert float(ds.first_peak_force[0]) == pytest.approx(float(EQ.force(d, v, theta)),
                                                          rel=2e-3)
    vel = ds.velocity.values[0]
    assert vel[2] == pytest.approx(v * math.sin(theta), rel=2e-3)
    assert vel[0] == pytest.approx(v * math.cos(theta), rel=1e-9)


def test_dem_restitution_in_impact():
    """With restitution e the rebound normal speed is e v_n and the peak is below Hertz."""
    contact = ContactModel(particle=GLASS, wall=STAINLESS, restitution_pw=0.5, friction_pw=0.0)
    ds = impact([50e-6], 120.0, math.pi / 2, contact=contact)
    assert ds.velocity.values[0, 2] == pytest.approx(60.0, rel=5e-3)
    assert float(ds.first_peak_force[0]) < float(EQ.force(50e-6, 120.0))


def test_selection_without_fatigue_uses_the_running_maximum():
    s = ImpactSelection(make_strength("logistic", 1.0, 3.0), EQ)
    d = np.array([30e-6, 60e-6])
    c = s.cumulative(d, [150.0, 100.0, 200.0], [math.pi / 2] * 3)
    np.testing.assert_allclose(c[0], c[1])  # a slower second impact breaks nothing more
    np.testing.assert_allclose(c[2], s.probability(d, 200.0))
    assert np.all(c[2] > c[1])


def test_selection_with_fatigue_matches_direct_simulation():
    """The bisection threshold equals Monte Carlo of the damage law on sampled strengths."""
    strength = make_strength("weibull", 1.0, 2.0)
    law = FatigueLaw(gamma=4.0, alpha=0.6)
    s = ImpactSelection(strength, EQ, law)
    d, speeds = 60e-6, [120.0] * 5
    c = s.cumulative([d], speeds, [math.pi / 2] * 5)[:, 0]
    rng = np.random.default_rng(7)
    sample = strength.sample(rng, 40_000)
    f = np.full(sample.size, float(EQ.force(d, 120.0)))
    damage = np.zeros(sample.size)
    broken = np.zeros(sample.size, dtype=bool)
    for k in range(5):
        damage, now = law.apply(f, sample, damage)
        broken |= now
        se = math.sqrt(c[k] * (1 - c[k]) / sample.size)
        assert abs(broken.mean() - c[k]) < 4 * se + 1e-9
    assert np.all(np.diff(c) > 0)  # damage makes every impact count


def test_dem_and_pbm_share_the_selection(tmp_path):
    """One object, two engines: the fraction of shot particles that the elastic DEM breaks
    in one impact is the ImpactSelection probability at the equivalent force (binomial
    4 sigma); the Dataset goes to netCDF and back."""
    from dem.breakage import BreakageModel
    from dem.results import write_netcdf
    from multiscale.comminution.breakage import BreakageFunction

    strength = make_strength("logistic", 1.0, 3.0)
    d, v, n = 50e-6, 110.0, 150
    contact = ContactModel(particle=GLASS, wall=STAINLESS, restitution_pw=1.0, friction_pw=0.0)
    model = BreakageModel(strength, BreakageFunction(2.0, 0.7), d_min=15e-6, seed=11)
    ds = impact(np.full(n, d), v, math.pi / 2, contact=contact, breakage=model)
    primary = int(np.sum(ds.parent_generation.values == 0))
    p = float(ImpactSelection(strength, EQ).probability(d, v))
    assert 0.2 < p < 0.8
    assert abs(primary / n - p) < 4 * math.sqrt(p * (1 - p) / n)
    import xarray as xr

    path = write_netcdf(ds, tmp_path / "impact.nc")
    with xr.open_dataset(path) as back:
        np.testing.assert_array_equal(back.n_broken.values, ds.n_broken.values)
        assert back.attrs["impact_speed_m_s"] == v
