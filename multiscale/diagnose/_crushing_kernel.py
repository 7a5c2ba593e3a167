"""Compiled log-likelihood of crushing tests under the log-logistic and Weibull strengths, and
its derivatives in ``ln s`` and ``b`` (:class:`multiscale.diagnose.crushing.CrushingComponent`).

A test of force ``F`` with force-scale factor ``s`` and shape ``b`` is at
``t = exp(b ln(F / s / a))`` of the standard distribution (scale 1, shape 1: scipy's ``fisk``
and ``weibull_min`` with ``c = 1``): a broken test scores
``ln p(t) + ln b + (b - 1) ln(F / s / a) - ln a - ln s``, an unbroken one ``ln(1 - P(t))``,
with ``ln p = -2 ln t - 2 ln(1 + 1/t)`` (scipy's formula), ``ln(1 - P) = -ln(1 + t)``
(log-logistic; exact to rounding where scipy's ``ln(1 - 1/(1 + 1/t))`` loses digits as ``t``
grows and is ``-inf`` from ``t = 1e16``) or ``ln p = ln(1 - P) = -t`` (Weibull). With
``grad`` the derivatives per unit change of ``ln s`` and of ``b`` (the component's docstring
of ``loglik_grad``). The likelihood evaluates thousands of times per diagnosis on ~100
tests, where numpy's per-call overheads were most of its cost.

Compiled with :data:`multiscale._jit.JIT_OPTIONS` at the first call; it calls no compiled
code of another module (see :mod:`multiscale._jit`).
"""

from __future__ import annotations

import numpy as np

from multiscale._jit import njit


@njit
def _strength_rows(force, s, a, b, broken, weibull, grad, out, d_log_s, d_b):
    """Each test's log-likelihood into ``out`` (n,) or, with ``grad``, its derivatives into
    ``d_log_s`` and ``d_b`` (n,); ``force``, ``s``, ``b`` (n,), ``broken`` (n,) bool.
    Returns False, with nothing written that the caller may use, where a likelihood's ``t``
    is not inside (0, inf) (the caller's general path handles those: scipy's values at the
    support's ends); the derivatives are the formulas' IEEE values everywhere, as numpy's."""
    for i in range(force.size):
        log_ratio = np.log(force[i] / s[i] / a)
        t = np.exp(b[i] * log_ratio)
        if not grad and not (0.0 < t < np.inf):
            return False
        if grad:
            if weibull:
                tl_pdf = -t
                tl_sf = -t
            else:
                tl_pdf = -2.0 * t / (1.0 + t)
                tl_sf = -t / (1.0 + t)
            if broken[i]:
                d_log_s[i] = -b[i] * (1.0 + tl_pdf)
                d_b[i] = log_ratio * (1.0 + tl_pdf) + 1.0 / b[i]
            else:
                d_log_s[i] = -b[i] * tl_sf
                d_b[i] = log_ratio * tl_sf
            continue
        if broken[i]:
            if weibull:
                logpdf = -t
            else:
                logpdf = -2.0 * np.log(t) - 2.0 * np.log1p(t ** -1.0)
            out[i] = (logpdf + np.log(b[i]) + (b[i] - 1.0) * log_ratio - np.log(a)
                      - np.log(s[i]))
        else:
            out[i] = -t if weibull else -np.log1p(t)
    return True
