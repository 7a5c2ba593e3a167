"""Where do simulation and recordings disagree?  The statistics of the *locate* step.

Every comparison the diagnosis makes ends up as a :class:`Comparison`: an axis (sieve class,
force range, fragment-size class, a covariate column, a region of a force-displacement
curve), a label, an observed and an expected value, a standardized residual and a two-sided
p-value.  :func:`control_false_discoveries` then marks the significant ones across *all*
comparisons of a diagnosis with the Benjamini-Hochberg procedure (false discovery rate
``q``, default 5 %), which is the multiple-comparison control the report states.

The statistics here are generic; the data-specific parts (what is a unit, which classes)
live in the components of :mod:`multiscale.diagnose.components`.

Compositional data (sieve mass fractions, fragment mass fractions) are scored with a
Dirichlet-multinomial likelihood on pseudo-counts ``n_i * p_ik`` with one concentration
(effective-sample-size) parameter fitted by maximum likelihood:

.. math::  \\log L_i = \\log\\Gamma(A) - \\log\\Gamma(n_i + A)
           + \\sum_k [\\log\\Gamma(x_{ik} + A\\pi_{ik}) - \\log\\Gamma(A\\pi_{ik})]
           + \\log\\Gamma(n_i + 1) - \\sum_k \\log\\Gamma(x_{ik} + 1)

(Mosimann 1962).  Its variance, ``n pi (1 - pi) (n + A) / (1 + A)``, gives the standardized
class residuals.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize, special

from multiscale._jit import njit
from multiscale.diagnose.pvalues import norm_isf, norm_ppf, norm_sf, spearman, t_sf

__all__ = [
    "Comparison",
    "benjamini_hochberg",
    "class_residuals",
    "control_false_discoveries",
    "dirichlet_counts_term",
    "dirichlet_multinomial_loglik",
    "fit_concentration",
    "pit_normal_scores",
    "trend_comparison",
    "uniform_bin_comparisons",
    "unit_mean_comparison",
]

_FLOOR = 1e-12


@dataclass(frozen=True)
class Comparison:
    """One comparison of recordings with the model on one axis.

    Attributes
    ----------
    axis : str
        What is compared along: ``"sieve_class"``, ``"force_range"``, ``"fragment_class"``,
        ``"curve_region"``, or the name of a covariate column (``"diameter"``, ``"layer"``, ...).
    where : str
        Human label of the part (``"< 1.7 mm"``, ``"F in [40, 61] N"``, ``"Region B (late)"``).
    data : str
        Recording kind the comparison comes from (``"crushing"``, ``"sieve"``, ...).
    observed, expected : float
        Observed and model value of the compared statistic (same units, documented per axis).
    residual : float
        Standardized residual (observed - expected) / sd, or the normal score of the p-value
        with the sign of the effect for rank statistics.
    p_value : float
        Two-sided p-value of the residual.
    significant : bool
        Set by :func:`control_false_discoveries`.
    """

    axis: str
    where: str
    data: str
    observed: float
    expected: float
    residual: float
    p_value: float
    significant: bool = False

    def to_dict(self) -> dict:
        """Plain JSON-ready dict."""
        return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in asdict(self).items()}


def _two_sided(z: float) -> float:
    return float(2.0 * norm_sf(abs(z))) if np.isfinite(z) else 1.0


def benjamini_hochberg(p_values: np.ndarray, q: float = 0.05) -> np.ndarray:
    """Benjamini-Hochberg step-up procedure.

    Parameters
    ----------
    p_values : ndarray, shape (m,)
    q : float
        False discovery rate.

    Returns
    -------
    ndarray of bool, shape (m,)
        ``True`` for the rejected (significant) hypotheses.
    """
    p = np.asarray(p_values, dtype=float)
    m = p.size
    if m == 0:
        return np.zeros(0, dtype=bool)
    order = np.argsort(p)
    passed = p[order] <= q * np.arange(1, m + 1) / m
    reject = np.zeros(m, dtype=bool)
    if passed.any():
        last = np.max(np.nonzero(passed)[0])
        reject[order[: last + 1]] = True
    return reject


def control_false_discoveries(
    comparisons: list[Comparison], q: float = 0.05
) -> list[Comparison]:
    """Mark the significant comparisons, Benjamini-Hochberg at FDR ``q`` over all of them."""
    if not comparisons:
        return []
    reject = benjamini_hochberg(np.array([c.p_value for c in comparisons]), q)
    return [
        Comparison(**{**asdict(c), "significant": bool(r)})
        for c, r in zip(comparisons, reject, strict=True)
    ]


# ---------------------------------------------------------------- compositional data
def dirichlet_counts_term(counts: np.ndarray) -> np.ndarray:
    """The part of :func:`dirichlet_multinomial_loglik` that depends on the counts only,
    ``log Gamma(n + 1) - sum_k log Gamma(x_k + 1)`` per unit, shape (n,): a likelihood
    evaluated many times on the same counts computes it once."""
    x = np.atleast_2d(np.asarray(counts, dtype=float))
    return special.gammaln(x.sum(axis=1) + 1.0) - np.sum(special.gammaln(x + 1.0), axis=1)


def _as_counts(counts) -> np.ndarray:
    """``np.atleast_2d(np.asarray(counts, dtype=float))``, the array itself when it is one
    already (a likelihood's counts, thousands of calls)."""
    if type(counts) is np.ndarray and counts.ndim == 2 and counts.dtype == np.float64:
        return counts
    return np.atleast_2d(np.asarray(counts, dtype=float))


def dirichlet_multinomial_loglik(
    counts: np.ndarray, probs: np.ndarray, concentration: float,
    counts_term: np.ndarray | None = None,
) -> np.ndarray:
    """Dirichlet-multinomial log-likelihood of each unit (Mosimann 1962).

    Parameters
    ----------
    counts : ndarray, shape (n, k)
        (Pseudo-)counts per class, non-negative, need not be integers.
    probs : ndarray, shape (n, k) or (k,)
        Model class probabilities; each row sums to 1.
    concentration : float
        Dirichlet concentration ``A > 0`` (large: multinomial; small: overdispersed).
    counts_term : ndarray, shape (n,), optional
        :func:`dirichlet_counts_term` of ``counts``, when already computed (the same bits).

    Returns
    -------
    ndarray, shape (n,)
    """
    x = _as_counts(counts)
    term = dirichlet_counts_term(x) if counts_term is None else counts_term
    out = np.empty(x.shape[0])
    _dm_rows(x, _probs_like(probs, x), float(concentration), _FLOOR,
             np.ascontiguousarray(term, dtype=float), False, np.empty(2 * x.shape[1] + 2), out,
             _NO_ROWS, out)
    return out


def _probs_like(probs, x: np.ndarray) -> np.ndarray:
    """``probs`` as a C-ordered float array of the shape of ``x`` (a row broadcast)."""
    p = np.asarray(probs, dtype=float)
    if p.shape != x.shape:
        p = np.broadcast_to(p, x.shape)
    return p if p.flags.c_contiguous else np.ascontiguousarray(p)


def dirichlet_multinomial_grad(
    counts: np.ndarray, probs: np.ndarray, concentration: float
) -> tuple[np.ndarray, np.ndarray]:
    """Derivatives of :func:`dirichlet_multinomial_loglik` of each unit in its ``probs``
    (as given: before the floor and the renormalisation) and in the concentration.

    With ``pi = max(p, floor) / sum max(p, floor)``, ``a = A pi`` and
    ``g_k = dl/da_k = psi(sum a) - psi(n + sum a) + psi(x_k + a_k) - psi(a_k)``:
    ``dl/dA = sum_k g_k pi_k`` and, through the renormalisation,
    ``dl/dp_k = [p_k > floor] A (g_k - sum_j g_j pi_j) / sum max(p, floor)``.

    Parameters
    ----------
    counts, probs : ndarray, shape (n, k)
    concentration : float

    Returns
    -------
    d_probs : ndarray, shape (n, k)
    d_concentration : ndarray, shape (n,)
    """
    x = _as_counts(counts)
    d_probs = np.empty(x.shape)
    d_conc = np.empty(x.shape[0])
    _dm_rows(x, _probs_like(probs, x), float(concentration), _FLOOR, d_conc, True,
             np.empty(2 * x.shape[1] + 2), d_conc, d_probs, d_conc)
    return d_probs, d_conc


#: a (0, 0) array where a kernel's output is not asked for
_NO_ROWS = np.zeros((0, 0))


@njit
def _dm_rows(x, p, conc, floor, counts_term, grad, psi, loglik, d_probs, d_conc):
    """The Dirichlet-multinomial of each row of ``x`` (n, k) with probabilities ``p``
    (n, k) floored at ``floor`` and renormalised: its log-likelihood into ``loglik`` (n,)
    (:func:`dirichlet_multinomial_loglik`, with the counts' term ``counts_term`` (n,)), or
    with ``grad`` its derivatives into ``d_probs`` (n, k) and ``d_conc`` (n,)
    (:func:`dirichlet_multinomial_grad`; ``loglik`` and ``counts_term`` unused). ``psi``
    (2 k + 2,) is scratch for the digamma arguments. A NaN probability gives NaN, as numpy's
    maximum would.

    The digamma function: the recurrence ``psi(y) = psi(y + 1) - 1/y`` up to ``y >= 10``,
    then its asymptotic series to ``y^-14`` (Abramowitz & Stegun 6.3.18; truncation error
    < 5e-17 there)."""
    n_u, k = x.shape
    for u in range(n_u):
        total = 0.0
        for i in range(k):
            v = p[u, i]
            total += floor if v < floor else v
        sa = 0.0
        n = 0.0
        acc = 0.0
        for i in range(k):
            v = p[u, i]
            a = conc * ((floor if v < floor else v) / total)
            sa += a
            n += x[u, i]
            if grad:
                psi[i] = x[u, i] + a
                psi[k + i] = a
            else:
                acc += math.lgamma(x[u, i] + a) - math.lgamma(a)
        if not grad:
            loglik[u] = math.lgamma(sa) - math.lgamma(n + sa) + acc + counts_term[u]
            continue
        psi[2 * k] = sa
        psi[2 * k + 1] = n + sa
        for m in range(2 * k + 2):  # digamma in place
            y = psi[m]
            shift = 0.0
            while y < 10.0:
                shift -= 1.0 / y
                y += 1.0
            r = 1.0 / (y * y)
            series = r * (1.0 / 12 - r * (1.0 / 120 - r * (1.0 / 252 - r * (
                1.0 / 240 - r * (1.0 / 132 - r * (691.0 / 32760 - r / 12))))))
            psi[m] = shift + math.log(y) - 0.5 / y - series
        base = psi[2 * k] - psi[2 * k + 1]
        dc = 0.0
        for i in range(k):
            v = p[u, i]
            g = base + psi[i] - psi[k + i]
            psi[i] = g
            dc += g * ((floor if v < floor else v) / total)
        d_conc[u] = dc
        for i in range(k):
            d_probs[u, i] = conc * (psi[i] - dc) / total if p[u, i] > floor else 0.0


def fit_concentration(
    counts: np.ndarray, probs: np.ndarray, bounds: tuple[float, float] = (0.05, 1e5)
) -> float:
    """Maximum-likelihood Dirichlet-multinomial concentration for given class probabilities."""

    def nll(log_a: float) -> float:
        return -float(np.sum(dirichlet_multinomial_loglik(counts, probs, np.exp(log_a))))

    res = optimize.minimize_scalar(
        nll, bounds=(np.log(bounds[0]), np.log(bounds[1])), method="bounded",
        options={"xatol": 1e-3},
    )
    return float(np.exp(res.x))


def class_residuals(
    counts: np.ndarray, probs: np.ndarray, concentration: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standardized residual of the pooled mass of each class over all units.

    Returns
    -------
    observed, expected, z : ndarray, shape (k,)
        Observed and expected pooled fraction per class, and the standardized residual under
        the Dirichlet-multinomial variance.
    """
    x = np.atleast_2d(np.asarray(counts, dtype=float))
    pi = np.broadcast_to(np.asarray(probs, dtype=float), x.shape)
    n = x.sum(axis=1, keepdims=True)
    a = float(concentration)
    var = n * pi * (1.0 - pi) * (n + a) / (1.0 + a)
    total = n.sum()
    obs = x.sum(axis=0)
    exp = (n * pi).sum(axis=0)
    sd = np.sqrt(np.maximum(var.sum(axis=0), _FLOOR))
    return obs / total, exp / total, (obs - exp) / sd


# ---------------------------------------------------------------- single-value data
def pit_normal_scores(
    cdf_at_value: np.ndarray, censored: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """Randomized probability-integral-transform normal scores (Dunn & Smyth 1996).

    Parameters
    ----------
    cdf_at_value : ndarray, shape (n,)
        Model cdf at each observed value (a broken test: its crushing force).
    censored : ndarray of bool, shape (n,)
        Right-censored units (not broken at that force): their PIT is drawn uniformly on
        ``(cdf, 1)``.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n,)
        Standard-normal scores under a correct model.
    """
    u = np.asarray(cdf_at_value, dtype=float).copy()
    c = np.asarray(censored, dtype=bool)
    u[c] = u[c] + (1.0 - u[c]) * rng.uniform(size=int(c.sum()))
    return norm_ppf(np.clip(u, 1e-9, 1 - 1e-9))


def uniform_bin_comparisons(
    pit: np.ndarray, labels: list[str], axis: str, data: str
) -> list[Comparison]:
    """Binomial residuals of PIT values falling in ``len(labels)`` equal-probability bins.

    ``pit`` are uniform PIT values (not normal scores); bin ``j`` covers ``[j/m, (j+1)/m)``.
    Observed/expected are counts.
    """
    u = np.asarray(pit, dtype=float)
    m = len(labels)
    n = u.size
    idx = np.minimum((u * m).astype(int), m - 1)
    out = []
    for j, lab in enumerate(labels):
        obs = float(np.sum(idx == j))
        exp = n / m
        z = (obs - exp) / np.sqrt(n * (1 / m) * (1 - 1 / m))
        out.append(Comparison(axis, lab, data, obs, exp, float(z), _two_sided(z)))
    return out


def trend_comparison(
    residual: np.ndarray, covariate: np.ndarray, name: str, data: str, unit: str = ""
) -> Comparison | None:
    """Spearman rank correlation of unit residuals with a covariate column.

    Returns ``None`` when the covariate is constant (nothing to compare).  Observed is the
    rank correlation, expected 0; the residual is the signed normal score of the p-value.
    """
    r = np.asarray(residual, dtype=float)
    x = np.asarray(covariate, dtype=float)
    ok = np.isfinite(r) & np.isfinite(x)
    r, x = r[ok], x[ok]
    if r.size < 4 or np.ptp(x) == 0 or np.ptp(r) == 0:
        return None
    rho, p = spearman(x, r)
    p = float(p) if np.isfinite(p) else 1.0
    z = float(np.sign(rho) * norm_isf(max(p, 1e-300) / 2))
    where = f"trend with {name}" + (f" ({unit})" if unit else "")
    return Comparison(name, where, data, float(rho), 0.0, z, p)


def unit_mean_comparison(
    values: np.ndarray, axis: str, where: str, data: str, sd: float | None = None
) -> Comparison | None:
    """Mean of per-unit standardized residuals against 0 (t-test over units, or z if ``sd``)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return None
    mean = float(v.mean())
    if sd is None:
        s = float(v.std(ddof=1))
        if s == 0:
            return None
        t = mean / (s / np.sqrt(v.size))
        p = float(2 * t_sf(abs(t), v.size - 1))
        z = float(np.sign(t) * norm_isf(max(p, 1e-300) / 2))
    else:
        z = mean / (sd / np.sqrt(v.size))
        p = _two_sided(z)
    return Comparison(axis, where, data, mean, 0.0, z, p)


def extreme_comparisons(u: np.ndarray, data: str, values: np.ndarray | None = None,
                        unit: str = "") -> list[Comparison]:
    """The tails of a fitted distribution: the largest and the smallest of ``n`` uncensored
    units against their distribution under the fit.

    With ``u`` the fitted CDF at each unit's value, ``max u`` has CDF ``t^n`` and ``min u``
    has CDF ``1 - (1 - t)^n``; the p-values are two-sided, the residual the signed normal
    score (positive: the extreme lies further out than the fit expects). Observed is the
    recorded extreme (``values``, in ``unit``), expected the median extreme under the fit
    expressed as a CDF level. (The paper's peppercorns: Table 3's maximum 123.56 N has
    ``P(max <= 123.56) = 0.0027`` for 100 tests under Table 4's logistic.)
    """
    u = np.asarray(u, dtype=float)
    ok = np.isfinite(u)
    if ok.sum() < 5:
        return []
    u = np.clip(u[ok], 1e-300, 1 - 1e-16)
    v = None if values is None else np.asarray(values, dtype=float)[ok]
    n = u.size
    out = []
    for which, i in (("largest", int(np.argmax(u))), ("smallest", int(np.argmin(u)))):
        level = float(u[i])
        cdf = level**n if which == "largest" else 1.0 - (1.0 - level) ** n
        p = float(min(1.0, 2 * min(cdf, 1.0 - cdf)))
        # further out than expected: a large maximum (cdf near 1), a small minimum (near 0)
        sign = (1.0 if cdf > 0.5 else -1.0) * (1.0 if which == "largest" else -1.0)
        z = float(sign * norm_isf(max(p, 1e-300) / 2))
        expected = 0.5 ** (1.0 / n) if which == "largest" else 1.0 - 0.5 ** (1.0 / n)
        observed = float(v[i]) if v is not None else level
        where = f"{which} of {n} tests" + (f" ({observed:.4g} {unit})" if unit else "")
        out.append(Comparison("tail", where, data, observed, expected, z, p))
    return out

