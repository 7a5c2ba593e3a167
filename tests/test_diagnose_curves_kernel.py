"""The compiled contact fit of the curves component (multiscale/diagnose/_curves_kernel.py):
it recovers the contact point and modulus of noise-free Hertz and Thornton curves, keeps
its bounds, and fits each curve of a batch as it would alone."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from multiscale.diagnose.curves import _fit_contact, contact_force


def _curves(rng, n_curves, n, p_y):
    d = rng.uniform(2e-3, 6e-3, n_curves)
    e_star = np.exp(rng.uniform(np.log(2e9), np.log(2e10), n_curves))
    span = rng.uniform(0.02, 0.08, n_curves) * d
    shift = rng.uniform(-0.1, 0.1, n_curves) * span
    delta = np.stack([np.linspace(-0.1 * s, s, n) for s in span])
    force = np.stack([contact_force(delta[i] - shift[i], d[i], e_star[i], p_y)
                      for i in range(n_curves)])
    return delta, force, d, e_star, shift, span


def _numpy_fit_contact(delta, force, diameter, log_k, yield_pressure, reach, max_iter=60):
    """The iteration as numpy ran it, stacked over curves (curves.py, 2026-12-21)."""
    from multiscale.diagnose.curves import _batch_force, _per_curve

    def jacobian(delta, diameter, log_k, yield_pressure):
        alpha, f, k, r, yp = _batch_force(delta, diameter, log_k, yield_pressure)
        jac = np.empty(delta.shape + (2,))
        jac[..., 0] = -k * np.sqrt(r) * np.sqrt(alpha)
        jac[..., 1] = f
        if yp is not None:
            ay, fy = yp
            p_y = _per_curve(yield_pressure)
            plastic = alpha > ay
            jac[..., 0] = np.where(plastic, -0.5 * np.pi * p_y * r, jac[..., 0])
            jac[..., 1] = np.where(plastic, -2.0 * fy + 2.0 * np.pi * p_y * r * ay,
                                   jac[..., 1])
        return f, jac

    n_c = delta.shape[0]
    u = np.zeros((n_c, 2))
    u[:, 1] = log_k
    lo = np.stack([-reach, log_k - 2.5], axis=1)
    hi = np.stack([reach, log_k + 2.5], axis=1)
    f, jac = jacobian(delta, diameter, u[:, 1], yield_pressure)
    res = f - force
    rss = np.matmul(res[:, None, :], res[:, :, None])[:, 0, 0]
    lam = np.full(n_c, 1e-3)
    active = np.ones(n_c, dtype=bool)
    for _ in range(max_iter):
        a = np.flatnonzero(active)
        if a.size == 0:
            break
        ja, ra = jac[a], res[a]
        jt = ja.transpose(0, 2, 1)
        jtj = np.matmul(jt, ja)
        g = np.matmul(jt, ra[:, :, None])
        damp = np.zeros_like(jtj)
        damp[:, [0, 1], [0, 1]] = np.diagonal(jtj, axis1=1, axis2=2) + 1e-300
        step = np.linalg.solve(jtj + lam[a, None, None] * damp, -g)[:, :, 0]
        ua = u[a]
        trial = np.clip(ua + step, lo[a], hi[a])
        f_t, jac_t = jacobian(delta[a] - trial[:, :1], diameter[a], trial[:, 1],
                              yield_pressure)
        res_t = f_t - force[a]
        rss_t = np.matmul(res_t[:, None, :], res_t[:, :, None])[:, 0, 0]
        rss_a = rss[a]
        better = rss_t <= rss_a
        done = better & (rss_a - rss_t <= 1e-12 * rss_a) & np.all(
            np.abs(trial - ua) < [1e-12, 1e-9], axis=1)
        take = a[better]
        u[take], res[take], jac[take], rss[take] = (trial[better], res_t[better],
                                                     jac_t[better], rss_t[better])
        lam[take] = np.maximum(lam[take] / 10.0, 1e-12)
        worse = a[~better]
        lam[worse] *= 10.0
        active[a[done]] = False
        active[worse[lam[worse] > 1e12]] = False
    return u[:, 0], u[:, 1]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.sampled_from([np.inf, 3e7, 3e8, 3e9]))
def test_contact_fit_equals_the_numpy_iteration(seed, n_curves, p_y):
    """Both stop where a step gains less than 1e-12 of the residual sum of squares. Where
    the curves are mostly elastic (Hertz, 3e9 Pa) they end at the same point to the last
    few digits (over 1 200 fits: 5e-9 in log E*, 3e-9 of the span in the shift). With a
    low yield pressure a curve is nearly linear in the shift and E* together above the
    yield point, E* is barely identified, and the last bits of the 2 x 2 solve and the sums
    decide where along that flat valley each stops: over 1 200 fits log E* differed by up
    to 0.16 at 3e7 Pa and 2e-3 at 3e8 Pa, the shift by up to 4e-7 of the span, the sums of
    squares by up to 2.5e-9 (relative). The sum of squares (the profile likelihood) is what
    the diagnosis scores."""
    rng = np.random.default_rng(seed)
    delta, force, d, e_star, shift, span = _curves(rng, n_curves, 60, p_y)
    force = force + rng.normal(0, 1e-3, force.shape) * force.max()
    start = np.log(e_star) + rng.uniform(-0.5, 0.5, n_curves)
    got = _fit_contact(delta, force, d, start, p_y, 0.2 * span)
    ref = _numpy_fit_contact(delta, force, d, start, p_y, 0.2 * span)
    elastic = p_y >= 3e9
    assert np.all(np.abs(got[0] - ref[0]) <= (1e-8 if elastic else 2e-6) * span)
    if elastic:
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-8)
    for i in range(n_curves):
        def rss(sh, lk, i=i):
            model = contact_force(delta[i] - sh, d[i], np.exp(lk), p_y)
            return np.sum((model - force[i]) ** 2)
        assert rss(got[0][i], got[1][i]) == pytest.approx(rss(ref[0][i], ref[1][i]), rel=1e-8)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5))
def test_contact_fit_recovers_noise_free_hertz_curves(seed, n_curves):
    rng = np.random.default_rng(seed)
    delta, force, d, e_star, shift, span = _curves(rng, n_curves, 60, np.inf)
    start = np.log(e_star) + rng.uniform(-0.5, 0.5, n_curves)  # a start off the truth
    got_shift, got_log_k, bound = _fit_contact(delta, force, d, start, np.inf, 0.2 * span,
                                               max_iter=200, track=True)
    assert np.all(np.abs(got_shift - shift) <= 1e-6 * span)
    np.testing.assert_allclose(got_log_k, np.log(e_star), rtol=0, atol=1e-6)
    assert bound.shape == (n_curves,) and np.all(bound > 0)


def test_contact_fit_keeps_its_bounds_and_fits_each_curve_as_alone():
    rng = np.random.default_rng(1)
    delta, force, d, e_star, shift, span = _curves(rng, 4, 50, 1e8)
    reach = 0.01 * span  # tighter than the true shifts: the fit ends on the bound
    batch = _fit_contact(delta, force, d, np.log(e_star), 1e8, reach)
    assert np.all(np.abs(batch[0]) <= reach)
    for i in range(4):
        alone = _fit_contact(delta[i:i + 1], force[i:i + 1], d[i:i + 1], np.log(e_star[i:i + 1]),
                             1e8, reach[i:i + 1])
        assert alone[0][0] == batch[0][i] and alone[1][0] == batch[1][i]
    with pytest.raises(ValueError):
        _fit_contact(delta, force, d, np.log(e_star), np.ones(3), reach)
