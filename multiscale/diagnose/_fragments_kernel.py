"""Compiled likelihood of the fragments component and its derivatives.

:class:`multiscale.diagnose.fragments.FragmentsComponent` evaluates its likelihood thousands
of times per diagnosis on a few hundred fragments, where numpy's per-call overheads were
most of the cost (80-100 us a likelihood, 230 us a gradient on the peppercorn folder). One
kernel does both, with the arithmetic of the numpy code it replaced (the module docstring of
:mod:`~multiscale.diagnose.fragments` has the model):

* each fragment ``f`` of particle ``u`` adds ``ln b(x_f) - ln Z_u``,
  ``b(x) = sum_j k_j x^(c_j - 4)``, ``Z_u = sum_j k_j I(c_j - 4, x_det,u)``,
  ``I(p, lo) = int_lo^1 x^p dx`` (``-ln lo`` at ``p = -1``); a value that is not finite
  counts as ``-1e300``;
* with counts, each particle adds the Poisson ``ln P(N_u; mu_u)``,
  ``mu_u = max(Z_u / r^3_u, 1e-12)`` (scipy's ``poisson._logpmf``:
  ``xlogy(N, mu) - lgamma(N + 1) - mu``);
* with ``grad``, the derivatives in each parameter ``i`` with ``dk_j[i]``, ``dc_j[i]`` the
  derivatives of the terms' ``k_j`` and ``c_j``: ``d ln b - d ln Z_u`` per fragment
  (``d b = sum_j (dk_j + k_j ln x dc_j) x^(c_j - 4)``,
  ``d Z = sum_j dk_j I + k_j I'(c_j - 4) dc_j``, ``I' = dI/dp``) and
  ``(N_u / mu_u - 1) dZ_u / r^3_u`` (0 where ``Z_u / r^3_u <= 1e-12``).

Compiled with :data:`multiscale._jit.JIT_OPTIONS` at the first call; it calls no compiled
code of another module (see :mod:`multiscale._jit`).
"""

from __future__ import annotations

import math

import numpy as np

from multiscale._jit import njit


@njit
def _fragments_rows(x, unit, x_det, n_small, r3, k, c, use_counts, grad, dk, dc, integrals,
                    z_buf, dz_buf, out):
    """The fragments' log-likelihood per particle, or its derivatives (module docstring).

    Parameters
    ----------
    x : ndarray, shape (m,)
        Fragment sizes over their particle's largest, in (0, 1].
    unit : ndarray of int, shape (m,)
        Each fragment's particle.
    x_det, n_small, r3 : ndarray, shape (U,)
        Detection limit (as ``x``), number of fragments above it besides the largest, and
        the largest fragment's volume fraction, per particle.
    k, c : ndarray, shape (J,)
        The density's terms, ``b(x) = sum_j k_j x^(c_j - 4)``.
    use_counts, grad : bool
    dk, dc : ndarray, shape (J, P)
        Derivatives of ``k`` and ``c`` in the ``P`` parameters (read with ``grad``).
    integrals, z_buf, dz_buf : ndarray, shape (U, J, 2), (U,) and (U, P)
        Scratch.
    out : ndarray, shape (U, 1) or (U, P) with ``grad``
        Filled.
    """
    n_u = x_det.size
    n_j = k.size
    n_p = dk.shape[1]
    for u in range(n_u):  # I, I' and Z per particle, and Z's derivatives
        log_lo = np.log(x_det[u])
        z = 0.0
        for j in range(n_j):
            p1 = c[j] - 4.0 + 1.0
            if abs(p1) < 1e-9:
                integral, integral_dp = -log_lo, -0.5 * log_lo ** 2
            else:
                q = x_det[u] ** p1
                integral = (1.0 - q) / p1
                integral_dp = -q * log_lo / p1 - (1.0 - q) / p1 ** 2
            integrals[u, j, 0] = integral
            integrals[u, j, 1] = integral_dp
            z += k[j] * integral
        z_buf[u] = z
        if grad:
            for i in range(n_p):
                d = 0.0
                for j in range(n_j):
                    if dk[j, i] != 0.0 or dc[j, i] != 0.0:
                        d += dk[j, i] * integrals[u, j, 0] + k[j] * dc[j, i] * integrals[u, j, 1]
                dz_buf[u, i] = d
    out[:, :] = 0.0
    for f in range(x.size):
        u = unit[f]
        num = 0.0
        for j in range(n_j):
            num += k[j] * x[f] ** (c[j] - 4.0)
        if not grad:
            ld = np.log(num) - np.log(z_buf[u])
            out[u, 0] += ld if np.isfinite(ld) else -1e300
            continue
        log_x = np.log(x[f])
        for i in range(n_p):
            d_num = 0.0
            for j in range(n_j):
                if dk[j, i] != 0.0 or dc[j, i] != 0.0:
                    d_num += (dk[j, i] + k[j] * dc[j, i] * log_x) * x[f] ** (c[j] - 4.0)
            out[u, i] += d_num / num - dz_buf[u, i] / z_buf[u]
    if not use_counts:
        return
    for u in range(n_u):
        mu = z_buf[u] / r3[u]
        if grad:
            weight = (n_small[u] / mu - 1.0) / r3[u] if mu > 1e-12 else 0.0
            for i in range(n_p):
                out[u, i] += weight * dz_buf[u, i]
        else:
            mu = max(mu, 1e-12)
            n = n_small[u]
            out[u, 0] += (n * np.log(mu) if n != 0 else 0.0) - math.lgamma(n + 1.0) - mu
