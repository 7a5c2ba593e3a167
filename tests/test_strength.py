"""Strength distributions (paper Table 1, Eqs 1-3) and their fits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from multiscale.comminution import strength as S
from multiscale.comminution.strength import (
    FORMS,
    Logistic,
    Lognormal,
    Weibull,
    compare_forms,
    empirical_probability,
    fit_strength,
    make_strength,
)
from multiscale.errors import MultiscaleError

# Table 4 (logistic a (N), b) and Table 3 (mean, median, std of 100 tests, N) of the paper.
TABLE4 = {"mustard": (21.19, 8.99), "peppercorn": (56.44, 3.57),
          "cane_sugar": (13.42, 2.75), "cake": (21.77, 5.71)}
TABLE3 = {"mustard": (21.68, 20.83, 4.47), "peppercorn": (61.10, 56.45, 26.36),
          "cane_sugar": (15.16, 14.09, 9.11), "cake": (22.45, 22.29, 6.73)}


def _params(form, a, b):
    """A paper-style parameter pair for ``form`` from a force scale ``a`` and shape ``b``."""
    return (math.log(a), 1.0 / b) if form == "lognormal" else (a, b)


def _censored_sample(dist, rng, n, censored_fraction):
    """Type-I censoring: tests stop at the (1 - fraction) quantile of the true distribution."""
    f = dist.sample(rng, n)
    if censored_fraction == 0:
        return f, np.ones(n, dtype=np.int8)
    f_max = dist.ppf(1.0 - censored_fraction)
    return np.minimum(f, f_max), (f <= f_max).astype(np.int8)


@pytest.mark.parametrize("form", FORMS)
def test_matches_scipy_and_equations(form):
    """cdf/pdf/sf/ppf agree with scipy.stats and with the paper's closed forms (Eqs 1-3)."""
    a, b = _params(form, 20.0, 4.0)
    dist = make_strength(form, a, b)
    f = np.geomspace(1.0, 200.0, 50)
    if form == "weibull":
        paper = 1 - np.exp(-((f / a) ** b))
        ref = stats.weibull_min(c=b, scale=a)
    elif form == "lognormal":
        from scipy.special import erf

        paper = 0.5 * (1 + erf((np.log(f) - a) / (b * math.sqrt(2))))
        ref = stats.lognorm(s=b, scale=math.exp(a))
    else:
        paper = 1 - 1 / (1 + (f / a) ** b)
        ref = stats.fisk(c=b, scale=a)
    np.testing.assert_allclose(dist.cdf(f), paper, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dist.pdf(f), ref.pdf(f), rtol=1e-12)
    np.testing.assert_allclose(dist.sf(f), ref.sf(f), rtol=1e-12)
    q = np.linspace(0.01, 0.99, 17)
    np.testing.assert_allclose(dist.cdf(dist.ppf(q)), q, rtol=1e-10)
    # the private ln-F kernels used by the fits are the same distributions
    mu, sigma = dist._mu_sigma()
    z = (np.log(f) - mu) / sigma
    np.testing.assert_allclose(S._z_logpdf(form, z) - math.log(sigma) - np.log(f),
                               ref.logpdf(f), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(S._z_logsf(form, z), ref.logsf(f), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(S._z_cdf(form, z), ref.cdf(f), rtol=1e-10, atol=1e-14)
    # sampling is inversion of the generator's uniforms
    u = np.random.default_rng(5).random(20)
    np.testing.assert_allclose(dist.sample(np.random.default_rng(5), 20), dist.ppf(u), rtol=1e-10)


def test_medians_and_size_effect():
    assert Logistic(21.19, 8.99).median() == pytest.approx(21.19, rel=1e-12)
    assert Weibull(30.0, 2.0).median() == pytest.approx(30.0 * math.log(2) ** 0.5, rel=1e-12)
    assert Lognormal(3.0, 0.5).median() == pytest.approx(math.exp(3.0), rel=1e-12)
    dist = Logistic(50.0, 4.0, size_exponent=-0.7, reference_diameter=4e-3)
    d = np.array([2e-3, 4e-3, 8e-3])
    np.testing.assert_allclose(dist.median(d), 50.0 * (d / 4e-3) ** -0.7, rtol=1e-12)
    # sample medians follow the same law
    rng = np.random.default_rng(3)
    med_small = np.median(dist.sample(rng, 20000, np.full(20000, 2e-3)))
    med_large = np.median(dist.sample(rng, 20000, 8e-3))
    assert med_small / med_large == pytest.approx(4.0**0.7, rel=0.03)
    lnd = Lognormal(3.0, 0.5, size_exponent=1.0, reference_diameter=1e-3)
    assert lnd.median(2e-3) == pytest.approx(2 * math.exp(3.0), rel=1e-12)


def test_empirical_probability_plotting_positions():
    f = np.array([3.0, 1.0, 2.0, 4.0])
    x, p = empirical_probability(f)
    np.testing.assert_array_equal(x, [1, 2, 3, 4])
    np.testing.assert_allclose(p, np.arange(1, 5) / 5)
    _, p = empirical_probability(f, plotting_position="(i-0.5)/n")
    np.testing.assert_allclose(p, (np.arange(1, 5) - 0.5) / 4)
    # Johnson's adjusted ranks with a survivor at 2: increments (n+1-r_prev)/(1+reverse rank)
    x, p = empirical_probability([1.0, 2.0, 3.0, 4.0], [1, 0, 1, 1])
    np.testing.assert_array_equal(x, [1, 3, 4])
    r2 = 1 + (5 - 1) / 3
    np.testing.assert_allclose(p * 5, [1, r2, r2 + (5 - r2) / 2])


@given(
    form=st.sampled_from(FORMS),
    a=st.floats(2.0, 200.0),
    b=st.floats(1.5, 10.0),
    n=st.integers(60, 300),
    censored=st.sampled_from([0.0, 0.1, 0.3]),
    seed=st.integers(0, 2**32 - 1),
)
def test_mle_recovers_parameters(form, a, b, n, censored, seed):
    """The MLE of a censored sample is within 3 bootstrap half-widths of the truth.

    A 95 % percentile interval has half-width ~2 standard errors, so the truth misses
    3 half-widths (~6 SE) with probability ~1e-8: not flaky, but a biased estimator,
    a wrong censored likelihood or collapsed intervals fail it.
    """
    pa, pb = _params(form, a, b)
    truth = make_strength(form, pa, pb)
    rng = np.random.default_rng(seed)
    f, broken = _censored_sample(truth, rng, n, censored)
    fit = fit_strength(f, broken, form=form, n_boot=60, rng=rng)
    assert fit.n_censored == n - broken.sum()
    for name, value in (("a", pa), ("b", pb)):
        lo, hi = fit.intervals[name]
        assert lo < fit.params[name] < hi
        assert abs(fit.params[name] - value) <= 3 * (hi - lo) / 2, (name, fit.params, value)


@given(
    form=st.sampled_from(FORMS),
    a=st.floats(2.0, 200.0),
    b=st.floats(1.5, 10.0),
    n=st.integers(60, 300),
    seed=st.integers(0, 2**32 - 1),
)
def test_lsq_recovers_parameters(form, a, b, n, seed):
    """The paper's least-squares fit: truth within 3 bootstrap half-widths, R^2 high."""
    pa, pb = _params(form, a, b)
    rng = np.random.default_rng(seed)
    f = make_strength(form, pa, pb).sample(rng, n)
    fit = fit_strength(f, form=form, method="lsq", n_boot=60, rng=rng)
    for name, value in (("a", pa), ("b", pb)):
        lo, hi = fit.intervals[name]
        assert abs(fit.params[name] - value) <= 3 * (hi - lo) / 2, (name, fit.params, value)
    # Kolmogorov: sup|ECDF - P| < 1.95/sqrt(n) with prob 0.999, which bounds 1 - R^2 loosely
    assert fit.r2 > 0.9


def test_size_exponent_recovered():
    """k of a(d) = a_ref (d/d_ref)^k is recovered with an interval containing the truth."""
    rng = np.random.default_rng(11)
    truth = Logistic(40.0, 4.0, size_exponent=-1.5, reference_diameter=4e-3)
    d = rng.uniform(2e-3, 6e-3, 400)
    f = truth.sample(rng, 400, d)
    f_max = 60.0
    broken = (f <= f_max).astype(np.int8)
    fit = fit_strength(np.minimum(f, f_max), broken, d, size_effect=True, n_boot=100, rng=rng)
    assert fit.params["reference_diameter"] == pytest.approx(np.median(d))
    lo, hi = fit.intervals["k"]
    assert lo < -1.5 < hi
    assert hi < 0  # the size effect is detected
    # a at d_ref(fit) = truth's scale there
    a_true = truth.scale(fit.params["reference_diameter"])
    assert abs(fit.params["a"] - a_true) <= 3 * np.ptp(fit.intervals["a"]) / 2
    with pytest.raises(MultiscaleError):
        fit_strength(f, size_effect=True)
    with pytest.raises(MultiscaleError):
        fit_strength(f, diameters=d, size_effect=True, method="lsq")


def test_bootstrap_interval_coverage():
    """Coverage of the 95 % percentile intervals over 200 seeded replicates (logistic, n=100,
    20 % censored) lies in [0.85, 0.99) for both a and b.

    Measured ~0.91 over 400 replicates for each form (the percentile bootstrap undercovers a
    little at n = 100); with 200 replicates the binomial sd is 0.02, so 0.85 is 3 sd below
    that and ~5 sd below nominal. Coverage >= 0.99 would say the intervals are too wide.
    """
    truth = Logistic(56.44, 3.57)
    rng = np.random.default_rng(20240601)
    hits = {"a": 0, "b": 0}
    reps = 200
    for _ in range(reps):
        f, broken = _censored_sample(truth, rng, 100, 0.2)
        fit = fit_strength(f, broken, n_boot=100, rng=rng)
        for name, value in (("a", truth.a), ("b", truth.b)):
            lo, hi = fit.intervals[name]
            hits[name] += lo <= value <= hi
    for name in hits:
        assert 0.85 <= hits[name] / reps < 0.99, hits


@pytest.mark.parametrize("material", list(TABLE4))
def test_table4_logistic_consistent_with_table3(material):
    """A logistic with Table 4's (a, b) has median a and reproduces Table 3's statistics.

    Compared: the mean, median and sample standard deviation of 100 tests (the paper's
    sample size). Their sampling distributions under the Table 4 logistic are found from
    2000 seeded replicates of 100 draws; Table 3's value must lie in the central 99 %
    (0.5 %-99.5 % quantiles). The std is well defined: b > 2 for all four materials (the
    log-logistic's variance is finite only for b > 2; cane sugar's b = 2.75 gives a heavy
    tailed sample std, which the replicate quantiles capture).
    Not compared: the min and max of the 100 tests. The logistic's tails do not match
    them for mustard (Table 3 minimum below 99.8 % of replicate minima) and peppercorn
    (maximum below 99.6 % of replicate maxima) -- a finding, not asserted either way.
    """
    a, b = TABLE4[material]
    dist = Logistic(a, b)
    assert dist.median() == pytest.approx(a, rel=1e-12)
    assert dist.cdf(a) == pytest.approx(0.5, abs=1e-14)
    x = dist.sample(np.random.default_rng(7), 2000 * 100).reshape(2000, 100)
    sample_stats = {"mean": x.mean(axis=1), "median": np.median(x, axis=1),
                    "std": x.std(axis=1, ddof=1)}
    for (name, values), table in zip(sample_stats.items(), TABLE3[material], strict=True):
        lo, hi = np.quantile(values, [0.005, 0.995])
        assert lo <= table <= hi, (material, name, table, lo, hi)


@pytest.mark.parametrize("form", FORMS)
def test_aic_selects_true_form_on_large_samples(form):
    pa, pb = _params(form, 30.0, 4.0)
    rng = np.random.default_rng(99)
    f, broken = _censored_sample(make_strength(form, pa, pb), rng, 3000, 0.1)
    fits = compare_forms(f, broken, n_boot=0)
    assert [fit.form for fit in fits][0] == form
    assert fits[0].aic <= fits[1].aic <= fits[2].aic
    assert all(fit.bic - fit.aic == pytest.approx(2 * (math.log(3000) - 2)) for fit in fits)


def test_mle_equals_lsq_roughly_and_loglik_is_maximal():
    """The MLE's log-likelihood is not below that of the LSQ parameters (same data)."""
    rng = np.random.default_rng(1)
    f = Logistic(56.44, 3.57).sample(rng, 100)
    mle = fit_strength(f, n_boot=0)
    lsq = fit_strength(f, method="lsq", n_boot=0)
    assert mle.loglik >= lsq.loglik - 1e-9
    assert lsq.r2 >= mle.r2 - 1e-9  # LSQ maximises R^2 on the plotting positions
    ll = np.sum(stats.fisk(c=mle.params["b"], scale=mle.params["a"]).logpdf(f))
    assert mle.loglik == pytest.approx(ll, rel=1e-10)


@pytest.mark.parametrize(
    "kwargs",
    [dict(forces=[]), dict(forces=[1.0, -2.0, 3.0]), dict(forces=[1.0, np.nan, 3.0]),
     dict(forces=[1.0, 2.0, 3.0], broken=[1, 2, 1]), dict(forces=[1.0, 2.0, 3.0], broken=[0, 0, 1]),
     dict(forces=[1.0, 2.0, 3.0], form="gamma"), dict(forces=[1.0, 2.0, 3.0], method="ls")],
)
def test_bad_input_raises(kwargs):
    with pytest.raises(MultiscaleError):
        fit_strength(**kwargs)


def test_bad_parameters_raise():
    with pytest.raises(MultiscaleError):
        Logistic(-1.0, 2.0)
    with pytest.raises(MultiscaleError):
        Weibull(1.0, 0.0)
    with pytest.raises(MultiscaleError):
        Logistic(1.0, 2.0, size_exponent=1.0)
    Lognormal(-1.0, 0.3)  # a is a mean log-force: may be negative
    with pytest.raises(MultiscaleError):
        Logistic(1.0, 2.0).sample(np.random.default_rng(), -1)
