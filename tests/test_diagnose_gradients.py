"""Analytic derivatives and batched evaluations of the diagnosis's likelihoods.

The components' ``loglik_grad`` is compared with central differences of their ``loglik``
at points inside the parameter ranges (the sieve's table and clip are piecewise linear: a
central difference across a kink would be neither one-sided derivative, so the points sit
away from the nodes); fits with and without the analytic gradient reach the same maximum;
the curves' ``loglik_many`` gives the bits of one evaluation at a time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from multiscale.diagnose import fitting
from multiscale.diagnose.covariates import identifier
from multiscale.diagnose.locate import dirichlet_multinomial_grad, dirichlet_multinomial_loglik
from multiscale.diagnose.run import build_components
from multiscale.diagnose.sieve import SieveComponent
from multiscale.recordings import read_recording_folder

PEPPERCORN = Path(__file__).resolve().parents[1] / "multiscale" / "data" / "recordings" / \
    "peppercorn"


@pytest.fixture(scope="module")
def components():
    return {c.kind: c for c in build_components(read_recording_folder(PEPPERCORN))}


def _central(comp, base, ext, mech, k, rel=1e-6):
    x = np.concatenate([base, ext])
    h = rel * max(abs(x[k]), 1e-3)
    up, down = x.copy(), x.copy()
    up[k] += h
    down[k] -= h
    nb = base.size
    return (comp.loglik(up[:nb], up[nb:], mech) - comp.loglik(down[:nb], down[nb:], mech)) \
        / (2 * h)


def _with_depth(comp: SieveComponent) -> SieveComponent:
    """The peppercorn beds as if sampled at three depths (Janssen's law applies)."""
    sim = object.__new__(SieveComponent)
    sim.__dict__.update(comp.__dict__)
    sim.depth = np.linspace(2e-3, 1.5e-2, comp.n_units)
    return sim


@pytest.mark.parametrize("mech, ext", [
    (None, []), ("secondary_breakage", [0.3]), ("fines_truncation", [2e-4]),
    ("secondary_breakage + fines_truncation", [0.2, 2e-4]), ("wall_friction", [0.4]),
])
@pytest.mark.parametrize("b", [1.7, 5.3])
def test_sieve_gradient_equals_central_differences(components, mech, ext, b):
    comp = components["sieve"]
    if mech == "wall_friction":
        comp = _with_depth(comp)
    base = np.array([0.02, 150.0, b])  # stress multiplier, concentration, strength shape
    ext = np.array(ext, dtype=float)
    grad = comp.loglik_grad(base, ext, mech)
    assert grad.shape == (comp.n_units, base.size + ext.size)
    names = [p.name for p in comp.base_parameters] + (mech or "").split(" + ")
    for k in range(base.size + ext.size):
        if names[k] == "fines_truncation":  # the cut rebuilds the PBM grid: no derivative
            assert np.all(np.isnan(grad[:, k]))
            continue
        fd = _central(comp, base, ext, mech, k)
        assert np.all(np.isfinite(grad[:, k]))
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_sieve_gradient_at_the_shape_bounds_is_one_sided(components):
    comp = components["sieve"]
    for b, step in ((0.8, 1e-5), (40.0, -1e-5)):
        base = np.array([0.02, 150.0, b])
        g = comp.loglik_grad(base, np.zeros(0), None)[:, 2].sum()
        moved = base.copy()
        moved[2] += step
        fd = (comp.loglik(moved, np.zeros(0), None).sum()
              - comp.loglik(base, np.zeros(0), None).sum()) / step
        assert g != 0.0 and abs(g - fd) <= 1e-3 * abs(fd)


@pytest.mark.parametrize("parameter", ["c", "dmax_ratio"])
def test_sieve_gradient_is_none_when_breakage_varies_between_tests(components, parameter):
    mech = identifier("sieve", parameter, "moisture", "power")
    assert components["sieve"].loglik_grad(np.array([0.02, 150.0, 3.0]), np.array([0.5]),
                                           mech) is None


def test_dirichlet_gradient_equals_central_differences():
    rng = np.random.default_rng(4)
    counts = rng.dirichlet(np.ones(6), size=3) * 1000
    p0 = rng.dirichlet(np.ones(6), size=3)
    p0[1, 2] = 0.0  # below the floor: no derivative there
    direction = rng.normal(size=(3, 6))
    d_probs, d_a = dirichlet_multinomial_grad(counts, p0, 80.0)
    assert d_probs[1, 2] == 0.0
    direction[1, 2] = 0.0
    h = 1e-7
    fd = (dirichlet_multinomial_loglik(counts, p0 + h * direction, 80.0)
          - dirichlet_multinomial_loglik(counts, p0 - h * direction, 80.0)) / (2 * h)
    np.testing.assert_allclose(np.sum(d_probs * direction, axis=1), fd, rtol=1e-6)
    fd_a = (dirichlet_multinomial_loglik(counts, p0, 80.0 + 1e-4)
            - dirichlet_multinomial_loglik(counts, p0, 80.0 - 1e-4)) / 2e-4
    np.testing.assert_allclose(d_a, fd_a, rtol=1e-6)


@pytest.mark.parametrize("kind, mech", [
    ("sieve", None), ("sieve", "secondary_breakage"), ("sieve", "fines_truncation"),
    ("crushing", None), ("crushing", "size_effect"), ("crushing", "non_breaking_fraction"),
    ("fragments", None), ("fragments", "bimodal_breakage"),
])
def test_fit_with_gradient_reaches_the_finite_difference_maximum(components, kind, mech,
                                                                  monkeypatch):
    comp = _crushing(components, "logistic") if kind == "crushing" else components[kind]
    with_grad = fitting.fit(comp, mech)
    monkeypatch.setattr(type(comp), "loglik_grad", lambda self, b, e, m: None)
    without = fitting.fit(comp, mech)
    # the same maximum, or a higher one: SLSQP with forward differences stops short on the
    # flat ridge of a concentration at its bound, by an amount that depends on the machine's
    # last bits (peppercorn, secondary breakage: 1.3e-3 on one machine, 2.1e-2 on another, where
    # the gradient fit reached the bound and forward differences stopped at a fifth of it)
    assert with_grad.loglik >= without.loglik - 1e-9 * abs(without.loglik)
    # and a higher maximum is a real one: the log-likelihood of the parameters it reports
    total = float(np.sum(comp.loglik(with_grad.base, with_grad.ext, mech)))
    assert total == pytest.approx(with_grad.loglik, rel=1e-12)


def test_curves_many_yield_pressures_at_once_equal_one_at_a_time(components):
    base = components["curves"]
    sim = base.simulate(None, np.random.default_rng(3), np.array([1e8]),
                        "elastoplastic_contact")
    p_ys = np.concatenate([np.geomspace(1e6, 1e10, 41), [np.inf]])
    for comp in (base, sim):
        exts = [np.array([p]) for p in p_ys]
        many = comp.loglik_many([np.zeros(0)] * p_ys.size, exts, "elastoplastic_contact")
        fresh = comp.subset(range(comp.n_units))  # nothing kept from the call above
        for row, e in zip(many, exts, strict=True):
            assert np.array_equal(row, fresh.loglik(np.zeros(0), e, "elastoplastic_contact"))


def test_fit_with_loglik_many_equals_fit_without(components, monkeypatch):
    from multiscale.diagnose.curves import CurvesComponent

    comp = components["curves"].simulate(None, np.random.default_rng(4), np.array([2e8]),
                                         "elastoplastic_contact")
    fast = fitting.fit(comp, "elastoplastic_contact")
    monkeypatch.delattr(CurvesComponent, "loglik_many")
    slow = fitting.fit(comp.subset(range(comp.n_units)), "elastoplastic_contact")
    assert fast.loglik == slow.loglik and np.array_equal(fast.ext, slow.ext)


def _crushing(components, form):
    from multiscale.diagnose.crushing import CrushingComponent

    c = components["crushing"]
    broken = c.broken.copy()
    broken[::5] = False  # some tests stopped unbroken: the censored terms too
    cov = {"moisture": np.linspace(0.01, 0.05, c.n_units)}
    return CrushingComponent(c.force, c.diameter, broken.astype(int), cov, form,
                             {"moisture": ("1", "moisture")})


@pytest.mark.parametrize("form", ["logistic", "weibull"])
@pytest.mark.parametrize("mech, ext", [
    (None, []), ("size_effect", [0.4]), ("non_breaking_fraction", [0.2]),
    ("size_effect + non_breaking_fraction", [-0.3, 0.1]),
    (identifier("crushing", "b", "moisture", "power"), [0.3]),
])
def test_crushing_gradient_equals_central_differences(components, form, mech, ext):
    comp = _crushing(components, form)
    base = comp.base_start() * np.array([1.1, 0.9])
    ext = np.array(ext, dtype=float)
    grad = comp.loglik_grad(base, ext, mech)
    assert grad.shape == (comp.n_units, 2 + ext.size)
    for k in range(2 + ext.size):
        if mech and "moisture" in mech and k == 2:  # a covariate exponent: no derivative
            assert np.all(np.isnan(grad[:, k]))
            continue
        fd = _central(comp, base, ext, mech, k)
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def test_crushing_gradient_is_none_for_fatigue_and_lognormal(components):
    comp = _crushing(components, "logistic")
    assert comp.loglik_grad(comp.base_start(), np.array([0.1]), "fatigue") is None
    comp = _crushing(components, "lognormal")
    assert comp.loglik_grad(np.array([50.0, 0.5]), np.zeros(0), None) is None


@pytest.mark.parametrize("mech, base, ext", [
    (None, [2.3], []), (None, [3.0], []), ("bimodal_breakage", [2.3], [0.2, 0.7]),
    ("bimodal_breakage", [1.5], [0.35, 3.0]),  # c_f - 4 = -1: the logarithmic integral
])
def test_fragments_gradient_equals_central_differences(components, mech, base, ext):
    comp = components["fragments"]
    base, ext = np.array(base), np.array(ext)
    grad = comp.loglik_grad(base, ext, mech)
    assert grad.shape == (comp.n_units, 1 + ext.size)
    for k in range(1 + ext.size):
        fd = _central(comp, base, ext, mech, k)
        np.testing.assert_allclose(grad[:, k], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())
