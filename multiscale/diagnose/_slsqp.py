"""SLSQP with an analytic gradient and bounds, without :func:`scipy.optimize.minimize`'s layers.

A diagnosis runs some 800 bounded SLSQP minimisations of a dozen evaluations each. Of a
2.8 s warm peppercorn diagnosis, 0.71 s went to ``minimize``'s set-up and per-evaluation
wrapping (bounds standardised and validated twice, a ``ScalarFunction`` with its copies and
comparisons), not to the likelihoods nor to the SLSQP step itself. :func:`minimize_slsqp`
drives scipy's SLSQP step (``scipy.optimize._slsqplib.slsqp``, the C routine
``_minimize_slsqp`` calls) with what ``_minimize_slsqp`` of scipy 1.17 does for a problem
without constraints and with a callable gradient: the start clipped to the bounds, the
objective and gradient evaluated there, then a loop that evaluates the objective when the
routine asks for it (mode 1) and the gradient when it asks for that (mode -1), each at a
copy of the current point and answered from the last evaluation when the point has not
changed (``ScalarFunction``'s cache). So the iterates, the evaluations and the result are
``minimize``'s, bit for bit (``tests/test_diagnose_slsqp.py``).

The routine is private to scipy: with another scipy version than the one this loop was
written from (or without the routine), :func:`minimize_slsqp` calls ``minimize`` itself.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy
from scipy import optimize

try:  # scipy's own SLSQP step (C, scipy >= 1.16)
    from scipy.optimize._slsqplib import slsqp as _slsqp_step
except ImportError:  # pragma: no cover - another scipy
    _slsqp_step = None

#: The scipy versions whose ``_minimize_slsqp`` this module's loop is (major.minor).
_WRITTEN_FOR = ("1.17",)
DIRECT = _slsqp_step is not None and ".".join(scipy.__version__.split(".")[:2]) in _WRITTEN_FOR


def minimize_slsqp(fun: Callable[[np.ndarray], float], jac: Callable[[np.ndarray], np.ndarray],
                   x0: np.ndarray, bounds: list[tuple[float, float]], ftol: float,
                   maxiter: int) -> tuple[np.ndarray, float]:
    """Minimise ``fun`` over the box ``bounds`` by SLSQP with the gradient ``jac``.

    Parameters
    ----------
    fun, jac : callable
        The objective (a float) and its gradient (shape (n,)) at a point of shape (n,).
    x0 : ndarray, shape (n,)
        Start.
    bounds : list of (lower, upper)
        One pair per parameter (``None`` or infinite: unbounded).
    ftol, maxiter :
        SLSQP's ``ftol`` and ``maxiter`` options.

    Returns
    -------
    x : ndarray, shape (n,)
        The end point, as ``optimize.minimize(..., method="SLSQP").x``.
    f : float
        ``fun`` there (``.fun``).
    """
    if not DIRECT or any(b[0] is not None and b[0] == b[1] for b in bounds):
        # (minimize answers a problem with every parameter fixed by its bounds without SLSQP)
        res = optimize.minimize(fun, x0, method="SLSQP", jac=jac, bounds=bounds,
                                options={"ftol": ftol, "maxiter": maxiter})
        return res.x, res.fun
    x = np.asarray(x0, dtype=float).reshape(-1)
    n = x.size
    lo = np.array([-np.inf if b[0] is None else b[0] for b in bounds], dtype=float)
    hi = np.array([np.inf if b[1] is None else b[1] for b in bounds], dtype=float)
    if lo.size != n or np.any(lo > hi):
        raise ValueError("SLSQP needs one (lower <= upper) pair of bounds per parameter")
    x = np.clip(x, lo, hi)
    xl = np.where(np.isfinite(lo), lo, np.nan)  # the routine marks infinite bounds by nan
    xu = np.where(np.isfinite(hi), hi, np.nan)
    # the last point evaluated and what fun and jac gave there (ScalarFunction's cache)
    at = x.astype(float)
    f = _scalar(fun(np.copy(at)))
    g = np.atleast_1d(jac(np.copy(at)))
    g_at = True
    state = {"acc": ftol, "alpha": 0.0, "f0": 0.0, "gs": 0.0, "h1": 0.0, "h2": 0.0, "h3": 0.0,
             "h4": 0.0, "t": 0.0, "t0": 0.0, "tol": 10.0 * ftol, "exact": 0, "inconsistent": 0,
             "reset": 0, "iter": 0, "itermax": int(maxiter), "line": 0, "m": 0, "meq": 0,
             "mode": 0, "n": n}
    indices = np.zeros(2 * n + 2, dtype=np.int32)
    buffer = np.zeros(max(n * (n + 1) // 2 + 8 * n * n + 35 * n + 28 + 2 * n * (n + 1), 1))
    mult = np.zeros(2 * n + 2)
    con = np.zeros((1, n), order="F")
    con_value = np.zeros(1)
    fx = f
    while True:
        _slsqp_step(state, fx, g, con, con_value, x, mult, xl, xu, buffer, indices)
        mode = state["mode"]
        if mode == 1 or mode == -1:
            if not np.array_equal(x, at):
                at = x.astype(float)
                f = None
                g_at = False
            if mode == 1:
                if f is None:
                    f = _scalar(fun(np.copy(at)))
                fx = f
            else:
                if not g_at:
                    g = np.atleast_1d(jac(np.copy(at)))
                    g_at = True
        else:
            return x, fx


def _scalar(value) -> float:
    """The objective's value as ``ScalarFunction`` keeps it (a scalar, or a size-1 array's
    item)."""
    return value if np.isscalar(value) else np.asarray(value).item()
