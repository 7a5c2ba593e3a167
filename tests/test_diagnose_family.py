"""The covariate family, forward selection and the strength tails of the diagnosis.

Data are drawn here from the log-logistic strength of the paper's Eq 3 (scipy's ``fisk``),
not from the diagnosis's own simulators.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from multiscale.diagnose.covariates import Covariate, factor, family, physics_name, resolve
from multiscale.diagnose.crushing import CrushingComponent
from multiscale.diagnose.locate import extreme_comparisons
from multiscale.diagnose.run import diagnose_components


def _crushing(rng, n, scale_factor=None, covariates=None, info=None, d=None):
    d = rng.uniform(3.4e-3, 5.4e-3, n) if d is None else d
    f = stats.fisk(c=4.0, scale=50.0).rvs(size=n, random_state=rng)
    if scale_factor is not None:
        f = f * scale_factor
    return CrushingComponent(f, d, np.ones(n, dtype=int), covariates or {}, "logistic",
                             info or {})


def test_family_forms_follow_the_covariate_and_are_nested_at_zero():
    rate = Covariate("strain_rate", np.geomspace(1e-4, 1e2, 30), "s-1", "strain_rate_1_s")
    temperature = Covariate("temperature", np.linspace(-10, 40, 30), "K")
    assert rate.forms() == ("power_log", "power", "exponential")
    assert temperature.forms() == ("exponential",)
    assert Covariate("batch", np.ones(30)).forms() == ()  # constant: nothing to fit
    for cov in (rate, temperature):
        for form in cov.forms():
            np.testing.assert_array_equal(factor(form, cov, 0.0), 1.0)
    members = family("crushing", {"strain_rate": rate, "preload": rate}, ("a", "b"))
    # the catalogue's fatigue owns preload on a; the family keeps preload on b
    assert not any("|a|preload|" in m for m in members)
    assert any("|b|preload|" in m for m in members)
    assert physics_name(rate) == "rate_effect"
    assert physics_name(Covariate("moisture", [0.01, 0.02, 0.05], "1")) == "moisture_effect"
    assert physics_name(Covariate("zeta", [1, 2, 3], "1")) == "covariate_dependence"
    m = resolve("covariate|crushing|a|strain_rate|power_log + size_effect")
    assert [p.name for p in m.parameters] == ["exponent", "size_exponent"]


def test_rate_effect_on_any_rate_column_is_modelled_with_its_covariate():
    rng = np.random.default_rng(11)
    n = 90
    rate = 10 ** rng.uniform(-4, 2, n)
    k = 0.12
    f = 1 + k * np.log10(rate / np.median(rate))
    comp = _crushing(rng, n, f, {"strain_rate": rate}, {"strain_rate": ("s-1",
                                                                        "Strain Rate (/s)")})
    report = diagnose_components([comp], rng_seed=3, n_boot=19)
    assert report.mechanism == "rate_effect"
    named = report.mechanisms[0]
    assert named["parameters"]["covariate"] == "Strain Rate (/s)"
    assert named["parameters"]["parameter"] == "a"
    assert named["delta_aic"] < -2
    if named["parameters"]["form"] == "power_log":
        lo, hi = named["intervals"]["exponent"]
        assert lo <= k <= hi
    pc = report.per_component["crushing"]
    assert pc["located_after"] <= pc["located_before"]


def test_null_with_nuisance_covariates_names_nothing():
    rng = np.random.default_rng(5)
    n = 80
    cov = {"moisture": rng.uniform(0, 0.15, n), "zeta": rng.normal(0, 1, n),
           "strain_rate": 10 ** rng.uniform(-3, 1, n)}
    report = diagnose_components([_crushing(rng, n, None, cov)], rng_seed=1, n_boot=19)
    assert report.mechanism == "none"
    assert report.mechanisms == []


def test_forward_selection_names_two_effects_in_one_component():
    rng = np.random.default_rng(8)
    n = 150
    d = np.exp(rng.normal(np.log(4.2e-3), 0.18, n))
    moisture = rng.uniform(0.0, 0.15, n)
    f = (d / np.median(d)) ** -1.5 * np.exp(-6.0 * (moisture - np.median(moisture)))
    comp = _crushing(rng, n, f, {"moisture": moisture}, {"moisture": ("1", "moisture (%)")},
                     d=d)
    report = diagnose_components([comp], rng_seed=2, n_boot=19)
    names = {m["mechanism"] for m in report.mechanisms}
    assert names == {"size_effect", "moisture_effect"}
    assert len(report.calibration["thresholds"]) >= 2  # recalibrated in the second round
    assert report.fit_after["aic"] < report.fit_before["aic"] - 4


def test_largest_of_n_reproduces_the_papers_peppercorn_tail():
    """Table 3's maximum 123.56 N of 100 peppercorns under Table 4's logistic (a = 56.44 N,
    b = 3.57): P(max <= 123.56 N) = P(123.56)^100 = 0.27 %."""
    dist = stats.fisk(c=3.57, scale=56.44)
    u = np.full(100, 0.5)
    u[0] = dist.cdf(123.56)
    largest = next(c for c in extreme_comparisons(u, "crushing") if "largest" in c.where)
    assert largest.p_value == pytest.approx(2 * dist.cdf(123.56) ** 100, rel=1e-12)
    assert 0.004 < largest.p_value < 0.007
    assert largest.residual < 0  # the maximum is smaller than the logistic tail expects


def test_per_test_breakage_matrices_equal_the_pbm_matrix():
    from multiscale.comminution.breakage import BreakageFunction
    from multiscale.diagnose.sieve import _test_matrices
    from pbm.grid import SizeGrid
    from pbm.matrix import breakage_matrix

    grid = SizeGrid.sieves([16e-3, 6.3e-3, 2e-3, 1e-3, 0.63e-3, 0.2e-3, 0.0])
    c, r = np.array([0.7, 2.0, 5.0]), np.array([0.9, 0.6, 0.4])
    m = _test_matrices(grid.edges, c, r, 8)
    for k in range(3):
        np.testing.assert_allclose(m[k], breakage_matrix(grid, BreakageFunction(c[k], r[k]),
                                                         8), rtol=0, atol=1e-15)
