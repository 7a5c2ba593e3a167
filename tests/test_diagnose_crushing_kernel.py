"""The compiled crushing likelihood (multiscale/diagnose/_crushing_kernel.py) against scipy's
distributions, inside the support and at its ends (where the general path answers)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from multiscale.diagnose.crushing import CrushingComponent


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["logistic", "weibull"]),
       st.integers(2, 120), st.booleans())
def test_crushing_likelihood_equals_scipy(seed, form, n, with_zero):
    rng = np.random.default_rng(seed)
    force = np.exp(rng.normal(np.log(50.0), 0.6, n))
    if with_zero:
        force[0] = 0.0  # t = 0: the general path (scipy at the support's end)
    diameter = rng.uniform(2e-3, 6e-3, n)
    broken = rng.random(n) < 0.8
    comp = CrushingComponent(force, diameter, broken, form=form)
    a, b, k = rng.uniform(20.0, 90.0), rng.uniform(0.5, 8.0), rng.uniform(-1.0, 1.0)
    s = (diameter / comp.d_ref) ** k
    dist = (stats.fisk if form == "logistic" else stats.weibull_min)(c=b, scale=a)
    with np.errstate(divide="ignore"):
        # the log-logistic survival as the logistic's at ln F (fisk's formula loses digits
        # far in the tail: tests/test_diagnose_pvalues.py)
        logsf = (stats.logistic(loc=np.log(a), scale=1.0 / b).logsf(np.log(force / s))
                 if form == "logistic" else dist.logsf(force / s))
        ref = np.where(broken, dist.logpdf(force / s) - np.log(s), logsf)
    got = comp.loglik(np.array([a, b]), np.array([k]), "size_effect")
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    grad = comp.loglik_grad(np.array([a, b]), np.array([k]), "size_effect")
    if not with_zero:  # the derivatives against central differences in (a, b, k),
        # Richardson-extrapolated (error O(h^4): the likelihood of a sharp strength, b ~ 8,
        # curves enough for a plain central difference to be off by 1e-5)
        x = np.array([a, b, k])

        def central(i, h):
            up, dn = x.copy(), x.copy()
            up[i] += h
            dn[i] -= h
            return (comp.loglik(up[:2], up[2:], "size_effect")
                    - comp.loglik(dn[:2], dn[2:], "size_effect")) / (2 * h)

        for i in range(3):
            h = 1e-3 * max(abs(x[i]), 1.0)
            num = (4.0 * central(i, h / 2) - central(i, h)) / 3.0
            np.testing.assert_allclose(grad[:, i], num, rtol=1e-6, atol=1e-8)


def test_an_unbroken_test_far_above_the_scale_scores_its_survival():
    """A test stopped unbroken at 150 times the scale (``t = 150^8 ~ 2.6e17``) on both paths
    (the compiled one, and the general one a test at ``F = 0`` sends the call to): its
    log-likelihood is ``-ln(1 + t)``, finite, where scipy's fisk.logsf is ``-inf``."""
    a, b = 40.0, 8.0
    for force in ([6000.0, 40.0], [6000.0, 0.0]):
        comp = CrushingComponent(np.array(force), np.full(2, 4e-3), np.array([False, True]))
        got = comp.loglik(np.array([a, b]), np.array([0.0]), "size_effect")
        assert got[0] == pytest.approx(-np.log1p((6000.0 / a) ** b), rel=1e-14)
