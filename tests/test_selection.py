import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import integrate

from multiscale.comminution.selection import (
    ContactForceModel,
    EmpiricalForce,
    ExponentialForce,
    Selection,
    default_alpha,
)
from multiscale.comminution.strength import Logistic, Weibull
from multiscale.errors import MultiscaleError
from pbm import SelectionFunction


def _quad(strength, f_mean, d=None):
    a = float(strength.median(d))
    return integrate.quad(lambda x: np.exp(-x) * strength.cdf(x * f_mean, d), 0, 80,
                          points=[a / f_mean], limit=500, epsabs=1e-13)[0]


def test_default_alpha_formula():
    assert default_alpha(0.6, 6) == pytest.approx(np.pi * (1 + 1/2 + 1/3 + 1/4 + 1/5 + 1/6) / 3.6)


@pytest.mark.parametrize("method", ["direct", "convolution"])
@pytest.mark.parametrize("a,b", [(56.44, 3.57), (21.19, 8.99), (13.42, 2.75)])
def test_matches_numerical_integral(method, a, b):
    strength = Logistic(a, b)
    sel = Selection(strength, method=method)
    d = 4e-3
    for stress in (3e4, 3e5, 1e6, 5e6):
        f_mean = sel.force.mean_force(d, stress)
        tol = 1e-8 if method == "direct" else 2e-6
        assert sel.probability(d, stress) == pytest.approx(_quad(strength, f_mean), abs=tol)


@pytest.mark.parametrize("method", ["direct", "convolution"])
def test_weibull_b1_closed_form(method):
    # exponential force on an exponential (Weibull b = 1) strength: P = t / (1 + t)
    sel = Selection(Weibull(30.0, 1.0), ContactForceModel(alpha=1.7), method=method)
    d = np.geomspace(1e-3, 6e-3, 7)
    t = 1.7 * 2e6 * d**2 / 30.0
    np.testing.assert_allclose(sel.probability(d, 2e6), t / (1 + t), rtol=3e-6)


def test_size_effect_uses_diameter():
    strong_small = Logistic(56.44, 3.57, size_exponent=-1.0, reference_diameter=4e-3)
    sel = Selection(strong_small)
    direct = Selection(strong_small, method="direct")
    d = np.array([2e-3, 4e-3])
    p = sel.probability(d, 1e6)
    np.testing.assert_allclose(p, direct.probability(d, 1e6), atol=2e-6)
    f_mean = sel.force.mean_force(2e-3, 1e6)
    assert p[0] == pytest.approx(_quad(strong_small, f_mean, 2e-3), abs=2e-6)


@given(st.floats(1.0, 200.0), st.floats(1.0, 10.0),
       st.lists(st.floats(0.0, 1e7), min_size=2, max_size=30))
def test_zero_at_zero_stress_and_monotone(a, b, stresses):
    sel = Selection(Logistic(a, b))
    s = np.sort(np.concatenate([[0.0], stresses]))
    p = sel.probability(3e-3, s)
    assert p[0] == 0.0
    assert np.all(np.diff(p) >= -1e-12) and np.all((p >= 0) & (p <= 1))


def test_empirical_shape_from_exponential_samples_close_to_exponential():
    rng = np.random.default_rng(42)
    shape = EmpiricalForce.from_samples(rng.exponential(7.0, size=200_000), n_quantiles=2001)
    strength = Logistic(56.44, 3.57)
    emp = Selection(strength, ContactForceModel(shape=shape))
    exp = Selection(strength, ContactForceModel(shape=ExponentialForce()))
    s = np.geomspace(1e4, 1e7, 20)
    np.testing.assert_allclose(emp.probability(4e-3, s), exp.probability(4e-3, s), atol=5e-3)
    x, w = shape.quadrature()
    assert np.dot(w, x) == pytest.approx(1.0, rel=1e-12)


def test_stage_selection_has_memory():
    sel = Selection(Logistic(56.44, 3.57))
    assert sel.stage_selection(4e-3, 1e6, 1e6) == 0.0
    assert sel.stage_selection(4e-3, 1e6, 5e5) == 0.0
    p0, p1 = sel.probability(4e-3, 1e6), sel.probability(4e-3, 2e6)
    assert sel.stage_selection(4e-3, 1e6, 2e6) == pytest.approx((p1 - p0) / (1 - p0))


def test_is_a_pbm_selection_function_and_validates():
    sel = Selection(Logistic(56.44, 3.57))
    assert isinstance(sel, SelectionFunction)
    with pytest.raises(MultiscaleError):
        sel.probability(-1e-3, 1e5)
    with pytest.raises(MultiscaleError):
        sel.probability(1e-3, -1.0)
    with pytest.raises(MultiscaleError):
        ContactForceModel(alpha=0.0)
    with pytest.raises(MultiscaleError):
        EmpiricalForce([0.0, 0.5, 0.4], [0.0, 1.0, 2.0])


def test_unloaded_particles_never_break_in_either_quadrature():
    """An empirical force table with 30 % zeros (particles carrying no load) caps the selection
    at 0.7 however high the stress, and the convolution agrees with direct quadrature."""
    from multiscale.comminution.selection import ContactForceModel, EmpiricalForce, Selection
    from multiscale.comminution.strength import Logistic

    rng = np.random.default_rng(3)
    forces = np.concatenate([np.zeros(300), rng.exponential(1.0, 700)])
    model = ContactForceModel(alpha=2.0, shape=EmpiricalForce.from_samples(forces))
    d = np.full(4, 4e-3)
    stress = np.array([1e5, 1e6, 3e6, 1e9])
    direct = Selection(Logistic(50.0, 3.5), model, method="direct").probability(d, stress)
    conv = Selection(Logistic(50.0, 3.5), model, method="convolution").probability(d, stress)
    np.testing.assert_allclose(conv, direct, atol=2e-3)
    assert direct[-1] == pytest.approx(0.7, abs=5e-3)
    assert conv[-1] == pytest.approx(0.7, abs=5e-3)
