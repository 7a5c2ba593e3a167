"""Compiled Levenberg-Marquardt fit of the contact point and modulus of force-displacement
curves (:func:`multiscale.diagnose.curves._fit_contact`).

The curves component profiles ``(shift, log E*)`` of every curve at every yield pressure the
diagnosis asks for, thousands of small fits per diagnosis; stacked in numpy their per-step
overheads were most of the cost. This kernel runs the same iteration one curve at a time
(so a curve's fit never depends on the others in its batch):

* the force of a sphere between two platens and its derivatives in the contact shift and
  ``log E*``: Hertz, ``F = 4/3 E* sqrt(R) alpha^1.5``, ``alpha = max(delta - shift, 0) / 2``,
  and above ``alpha_y = (pi p_y / (2 E*))^2 R`` (a finite yield pressure ``p_y``) Thornton's
  ``F = F_y + pi p_y R (alpha - alpha_y)`` (:func:`multiscale.diagnose.curves.contact_force`);
* a step ``(J^T J + lambda diag(J^T J)) s = -J^T r`` from ``lambda = 1e-3``, clipped to the
  bounds (``|shift| <= reach``, ``log E*`` within 2.5 of its start), taken if the residual
  sum of squares does not grow (``lambda / 10``, floor 1e-12) and refused otherwise
  (``lambda x 10``); done when a taken step gains less than 1e-12 of the sum and moves less
  than (1e-12, 1e-9), or when ``lambda`` passes 1e12;
* with ``track``, the largest yield pressure below which a sample of some evaluated point
  would be plastic (:func:`multiscale.diagnose.curves._elastic_below`).

The 2 x 2 step is solved by elimination with partial pivoting (LAPACK's order of operations
for ``np.linalg.solve``: the pivot's reciprocal, then forward and back substitution).

Compiled with :data:`multiscale._jit.JIT_OPTIONS` at the first call; it calls no compiled
code of another module (see :mod:`multiscale._jit`).
"""

from __future__ import annotations

import math

import numpy as np

from multiscale._jit import njit


@njit
def _fit_contact_rows(delta, force, diameter, log_k, yield_pressure, reach, max_iter, track,
                      shift_out, log_k_out, bound_out):
    """Least-squares ``(shift, log E*)`` of ``force ~ F(delta - shift)`` per curve.

    Parameters
    ----------
    delta, force : ndarray, shape (c, n)
        Displacements after the Hertz contact (m) and forces (N) of ``c`` curves.
    diameter, log_k, yield_pressure, reach : ndarray, shape (c,)
        Sphere diameter (m), start of ``log E*``, yield pressure (Pa; ``inf``: Hertz) and
        the contact shift's bound (m) per curve.
    max_iter : int
    track : bool
    shift_out, log_k_out, bound_out : ndarray, shape (c,)
        Filled with the fit and (with ``track``) the elastic bound.
    """
    n_c, n = delta.shape
    f_t = np.empty(n)
    j0_t = np.empty(n)
    j1_t = np.empty(n)
    res = np.empty(n)
    j0 = np.empty(n)
    j1 = np.empty(n)
    for c in range(n_c):
        r = diameter[c] / 2.0
        p_y = yield_pressure[c]
        lo0, hi0 = -reach[c], reach[c]
        lo1, hi1 = log_k[c] - 2.5, log_k[c] + 2.5
        u0, u1 = 0.0, log_k[c]
        lam = 1e-3
        rss = 0.0
        bound = 0.0
        for it in range(max_iter + 1):
            if it == 0:  # the start is evaluated as a step that is always taken
                t0, t1 = u0, u1
            else:
                a00 = 0.0
                a01 = 0.0
                a11 = 0.0
                g0 = 0.0
                g1 = 0.0
                for s in range(n):
                    a00 += j0[s] * j0[s]
                    a01 += j0[s] * j1[s]
                    a11 += j1[s] * j1[s]
                    g0 += j0[s] * res[s]
                    g1 += j1[s] * res[s]
                m00 = a00 + lam * (a00 + 1e-300)
                m11 = a11 + lam * (a11 + 1e-300)
                b0, b1 = -g0, -g1
                # (m00 a01; a01 m11) s = b, partial pivoting
                if abs(a01) > abs(m00):
                    p00, p01, p10, p11, b0, b1 = a01, m11, m00, a01, b1, b0
                else:
                    p00, p01, p10, p11 = m00, a01, a01, m11
                ell = p10 * (1.0 / p00)
                u11 = p11 - ell * p01
                y1 = b1 - ell * b0
                s1 = y1 / u11
                s0 = (b0 - s1 * p01) / p00
                t0 = min(max(u0 + s0, lo0), hi0)
                t1 = min(max(u1 + s1, lo1), hi1)
            k = math.exp(t1)
            sqrt_r = math.sqrt(r)
            coef = 4.0 / 3.0 * k * sqrt_r
            plastic = p_y < np.inf
            ay = fy = 0.0
            if plastic:
                ay = (np.pi * p_y / (2.0 * k)) ** 2 * r
                fy = coef * ay ** 1.5
            rss_t = 0.0
            alpha_max = 0.0
            for s in range(n):
                d = delta[c, s] - t0
                alpha = max(d, 0.0) / 2.0
                alpha_max = max(alpha_max, max(d, 0.0))
                f = coef * alpha ** 1.5
                g_shift = -k * sqrt_r * math.sqrt(alpha)
                g_log = f
                if plastic and alpha > ay:
                    f = fy + np.pi * p_y * r * (alpha - ay)
                    g_shift = -0.5 * np.pi * p_y * r
                    g_log = -2.0 * fy + 2.0 * np.pi * p_y * r * ay
                f_t[s] = f - force[c, s]
                j0_t[s] = g_shift
                j1_t[s] = g_log
                rss_t += f_t[s] * f_t[s]
            if track:
                bound = max(bound, 2.0 * k / np.pi * math.sqrt(alpha_max / 2.0 / r))
            if it == 0 or rss_t <= rss:
                done = it > 0 and rss - rss_t <= 1e-12 * rss and abs(t0 - u0) < 1e-12 and \
                    abs(t1 - u1) < 1e-9
                u0, u1, rss = t0, t1, rss_t
                res[:] = f_t
                j0[:] = j0_t
                j1[:] = j1_t
                if it > 0:
                    lam = max(lam / 10.0, 1e-12)
                if done:
                    break
            else:
                lam *= 10.0
                if lam > 1e12:
                    break
        shift_out[c] = u0
        log_k_out[c] = u1
        bound_out[c] = bound
