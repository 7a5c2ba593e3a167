"""Statistics of the locate step: BH control, Dirichlet-multinomial, PIT, residuals."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats

from multiscale.diagnose.locate import (
    benjamini_hochberg,
    class_residuals,
    dirichlet_multinomial_loglik,
    fit_concentration,
    pit_normal_scores,
    trend_comparison,
)


def test_bh_matches_hand_computation():
    p = np.array([0.001, 0.008, 0.039, 0.041, 0.042, 0.06, 0.074, 0.205, 0.212, 0.216])
    # q = 0.05, m = 10: thresholds 0.005, 0.01, 0.015, ...; the largest k with p_(k) <= kq/m
    # is k = 2
    assert benjamini_hochberg(p, 0.05).tolist() == [True, True] + [False] * 8


@given(st.lists(st.floats(0, 1), min_size=1, max_size=40))
def test_bh_rejects_a_prefix_of_the_sorted_p_values(p):
    p = np.array(p)
    r = benjamini_hochberg(p, 0.1)
    if r.any():
        assert p[r].max() <= p[~r].min() if (~r).any() else True


def test_bh_false_discovery_rate_under_the_null():
    rng = np.random.default_rng(1)
    rejections = [benjamini_hochberg(rng.uniform(size=20), 0.05).any() for _ in range(2000)]
    # all nulls true: FDR = FWER = P(any rejection) <= q (with slack for 2000 draws)
    assert np.mean(rejections) < 0.05 + 3 * np.sqrt(0.05 * 0.95 / 2000)


def test_dirichlet_multinomial_tends_to_the_multinomial():
    counts = np.array([[3.0, 5.0, 2.0]])
    p = np.array([0.2, 0.5, 0.3])
    dm = dirichlet_multinomial_loglik(counts, p, 1e9)[0]
    assert np.isclose(dm, stats.multinomial.logpmf(counts[0], 10, p), atol=1e-5)


def test_dirichlet_multinomial_is_a_distribution():
    # all compositions of n = 4 into 3 classes: probabilities sum to one
    p, a = np.array([0.1, 0.6, 0.3]), 2.5
    total = 0.0
    for i in range(5):
        for j in range(5 - i):
            total += np.exp(dirichlet_multinomial_loglik(np.array([[i, j, 4 - i - j]]), p, a)[0])
    assert np.isclose(total, 1.0, atol=1e-12)


def test_concentration_recovered_and_residuals_standard():
    rng = np.random.default_rng(3)
    p = np.array([0.05, 0.15, 0.3, 0.5])
    a_true = 40.0
    frac = rng.dirichlet(a_true * p, size=400)
    counts = frac * 1000
    a_hat = fit_concentration(counts, p)
    assert 30 < a_hat < 52
    # under the model the pooled class residuals are ~ N(0, 1)
    zs = []
    for _ in range(200):
        f = rng.dirichlet(a_true * p, size=20) * 1000
        zs.append(class_residuals(f, p, a_true)[2])
    zs = np.array(zs)
    assert np.all(np.abs(zs.mean(axis=0)) < 0.25)
    assert np.all(np.abs(zs.std(axis=0) - 1) < 0.2)


def test_pit_scores_are_normal_with_censoring():
    rng = np.random.default_rng(4)
    dist = stats.fisk(c=3.5, scale=50.0)
    s = dist.rvs(size=4000, random_state=rng)
    limit = rng.uniform(20, 120, size=s.size)
    censored = s > limit
    force = np.where(censored, limit, s)
    z = pit_normal_scores(dist.cdf(force), censored, rng)
    assert abs(z.mean()) < 0.06 and abs(z.std() - 1) < 0.05
    assert stats.kstest(z, "norm").pvalue > 0.001


def test_trend_comparison_finds_a_trend_and_not_noise():
    rng = np.random.default_rng(5)
    x = rng.uniform(size=100)
    assert trend_comparison(x + rng.normal(0, 0.3, 100), x, "d", "crushing").p_value < 1e-4
    assert trend_comparison(rng.normal(size=100), x, "d", "crushing").p_value > 1e-3
    assert trend_comparison(rng.normal(size=100), np.ones(100), "d", "crushing") is None


def _scipy_dirichlet(x, p, conc):
    """The log-likelihood and its derivatives as numpy and scipy computed them (2026-12-21)."""
    from scipy import special

    from multiscale.diagnose.locate import _FLOOR, dirichlet_counts_term

    raw = np.maximum(p, _FLOOR)
    total = raw.sum(axis=1, keepdims=True)
    pi = raw / total
    a = conc * pi
    sa = a.sum(axis=1, keepdims=True)
    n = x.sum(axis=1, keepdims=True)
    ll = (special.gammaln(sa[:, 0]) - special.gammaln(n[:, 0] + sa[:, 0])
          + (special.gammaln(x + a) - special.gammaln(a)).sum(axis=1)
          + dirichlet_counts_term(x))
    g = (special.digamma(sa) - special.digamma(n + sa) + special.digamma(x + a)
         - special.digamma(a))
    d_conc = (g * pi).sum(axis=1)
    d_probs = np.where(p > _FLOOR, conc * (g - d_conc[:, None]) / total, 0.0)
    return ll, d_probs, d_conc


@given(st.integers(0, 2**32 - 1), st.integers(1, 15), st.integers(2, 14),
       st.floats(-1.0, 4.0), st.floats(0.0, 3.0), st.booleans())
def test_compiled_dirichlet_multinomial_equals_scipy(seed, n, k, log_conc, log_n, empty):
    from multiscale.diagnose.locate import dirichlet_multinomial_grad

    rng = np.random.default_rng(seed)
    x = rng.dirichlet(np.ones(k), size=n) * 10.0 ** log_n
    p = rng.dirichlet(np.full(k, 0.5), size=n)
    if empty:
        p[:, 0] = 0.0  # below the floor: no derivative there
    conc = 10.0 ** log_conc
    ll, d_probs, d_conc = _scipy_dirichlet(x, p, conc)
    # Both sum log-gamma (digamma) values that cancel: each is good to an ulp or two of its
    # own size, so the sums agree to a few ulps of the terms' magnitudes, not of the result.
    from scipy import special

    from multiscale.diagnose.locate import _FLOOR

    pi = np.maximum(p, _FLOOR)
    a = conc * pi / pi.sum(axis=1, keepdims=True)
    sa, n_x = a.sum(axis=1, keepdims=True), x.sum(axis=1, keepdims=True)
    ulp = 8 * np.finfo(float).eps
    size_ll = (np.abs(special.gammaln(sa)) + np.abs(special.gammaln(n_x + sa))
               + np.abs(special.gammaln(x + a)).sum(axis=1, keepdims=True)
               + np.abs(special.gammaln(a)).sum(axis=1, keepdims=True))[:, 0]
    size_g = (np.abs(special.digamma(sa)) + np.abs(special.digamma(n_x + sa))
              + np.abs(special.digamma(x + a)) + np.abs(special.digamma(a)))
    got = dirichlet_multinomial_loglik(x, p, conc)
    assert np.all(np.abs(got - ll) <= ulp * size_ll + 1e-300)
    gp, gc = dirichlet_multinomial_grad(x, p, conc)
    total = pi.sum(axis=1, keepdims=True)
    assert np.all(np.abs(gp - d_probs) <= 2 * ulp * conc * size_g.sum(axis=1, keepdims=True)
                  / total)
    assert np.all(np.abs(gc - d_conc) <= ulp * size_g.sum(axis=1))


def test_compiled_dirichlet_multinomial_keeps_nan_and_broadcasts_a_row():
    x = np.ones((2, 3))
    assert np.isnan(dirichlet_multinomial_loglik(x, np.array([[np.nan, 0.5, 0.5],
                                                             [0.2, 0.3, 0.5]]), 10.0)[0])
    row = np.array([0.2, 0.3, 0.5])
    np.testing.assert_array_equal(dirichlet_multinomial_loglik(x, row, 10.0),
                                  dirichlet_multinomial_loglik(x, np.tile(row, (2, 1)), 10.0))
