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
