"""The diagnosis's SLSQP driver (multiscale/diagnose/_slsqp.py) against scipy.optimize.minimize
with method SLSQP: the same points evaluated in the same order and the same end point and
value, bit for bit, on random bounded problems (starts outside the bounds, unbounded sides,
ill-scaled and non-convex objectives, iteration limits)."""

import numpy as np
import scipy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize

from multiscale.diagnose import _slsqp


def _problem(seed: int, n: int):
    """A smooth objective (scaled quadratic, a quartic and a coupling sine) and its
    gradient, logging every point each is evaluated at."""
    rng = np.random.default_rng(seed)
    centre = rng.normal(0.0, 2.0, n)
    scale = np.exp(rng.uniform(-3.0, 3.0, n))
    coupling = rng.normal(0.0, 0.5)
    log: list = []

    def fun(x):
        log.append(("f", x.tobytes()))
        y = x - centre
        return float(np.sum(scale * y * y) + 0.1 * np.sum(y ** 4) + coupling * np.sin(np.sum(x)))

    def jac(x):
        log.append(("g", x.tobytes()))
        y = x - centre
        return 2.0 * scale * y + 0.4 * y ** 3 + coupling * np.cos(np.sum(x))

    return fun, jac, log


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.sampled_from([300, 3]),
       st.sampled_from([1e-10, 1e-6]))
def test_driver_equals_minimize(seed, n, maxiter, ftol):
    rng = np.random.default_rng(seed + 1)
    lo = rng.uniform(-4.0, 0.0, n)
    hi = lo + rng.uniform(0.1, 6.0, n)
    bounds = [(None if rng.random() < 0.2 else float(a), None if rng.random() < 0.2 else float(b))
              for a, b in zip(lo, hi, strict=True)]
    x0 = rng.normal(0.0, 3.0, n)  # often outside the bounds: clipped by both
    fun_a, jac_a, log_a = _problem(seed, n)
    fun_b, jac_b, log_b = _problem(seed, n)
    res = optimize.minimize(fun_a, x0.copy(), method="SLSQP", jac=jac_a, bounds=bounds,
                            options={"ftol": ftol, "maxiter": maxiter})
    x, f = _slsqp.minimize_slsqp(fun_b, jac_b, x0.copy(), bounds, ftol=ftol, maxiter=maxiter)
    assert log_a == log_b
    assert np.array_equal(res.x, x) and res.fun == f


def test_the_direct_path_runs_on_the_scipy_it_was_written_for():
    version = ".".join(scipy.__version__.split(".")[:2])
    assert _slsqp.DIRECT == (version in _slsqp._WRITTEN_FOR and _slsqp._slsqp_step is not None)
