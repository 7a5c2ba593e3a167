"""The compiled crushing likelihood (multiscale/diagnose/_crushing_kernel.py) against scipy's
distributions, inside the support and at its ends (where the general path answers)."""

import numpy as np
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
        ref = np.where(broken, dist.logpdf(force / s) - np.log(s), dist.logsf(force / s))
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
