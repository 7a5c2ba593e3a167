"""p-values and normal scores of the diagnosis's tests, from :mod:`scipy.special`.

The diagnosis needs a handful of :mod:`scipy.stats` functions: the standard normal's
``cdf``, ``sf``, ``ppf`` and ``isf``, the chi-square's ``logsf`` and ``ppf``, Student's
``t.sf`` and Spearman's rank correlation. Importing :mod:`scipy.stats` costs ~0.4 s on one
core, 8 % of the 5 s a whole diagnosis may take (issue 15). These are the special functions
scipy.stats (1.17) evaluates for them:

* ``norm._cdf = ndtr``, ``norm._ppf = ndtri``;
* ``chi2._sf = chdtrc``, ``chi2._cdf = chdtr``, ``chi2._ppf = 2 gammaincinv(df/2, q)``;
* ``t._sf(x) = stdtr(df, -x)``;
* ``spearmanr``: the Pearson correlation of average ranks, with a two-sided t-test on
  ``n - 2`` degrees of freedom.

So the values are scipy.stats's bit for bit (``tests/test_diagnose_pvalues.py`` holds them
to that).
"""

from __future__ import annotations

import numpy as np
from scipy import special

__all__ = ["chi2_logsf", "chi2_ppf", "norm_cdf", "norm_isf", "norm_ppf", "norm_sf", "spearman",
           "t_sf"]


def norm_cdf(x):
    """Standard normal cdf, ``scipy.stats.norm.cdf``."""
    return special.ndtr(x)


def norm_sf(x):
    """Standard normal survival function ``1 - cdf(x)``, ``scipy.stats.norm.sf``."""
    return special.ndtr(-np.asarray(x, dtype=float))


def norm_ppf(q):
    """Standard normal quantile, ``scipy.stats.norm.ppf``."""
    return special.ndtri(q)


def norm_isf(q):
    """Standard normal upper quantile ``ppf(1 - q)``, ``scipy.stats.norm.isf``."""
    return -special.ndtri(q)


def chi2_logsf(x: float, df: float) -> float:
    """``log P(X > x)`` of a chi-square with ``df`` degrees of freedom,
    ``scipy.stats.chi2.logsf``: 0 at ``x <= 0`` (the support's lower end), ``log sf`` above
    the median and ``log1p(-cdf)`` up to it (scipy 1.17's generic ``_logsf``)."""
    if x <= 0.0:
        return 0.0
    with np.errstate(divide="ignore"):
        if x > 2.0 * special.gammaincinv(df / 2, 0.5):
            return float(np.log(special.chdtrc(df, x)))
        return float(np.log1p(-special.chdtr(df, x)))


def chi2_ppf(q: float, df: float) -> float:
    """Chi-square quantile, ``scipy.stats.chi2.ppf`` (``0 < q < 1``)."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"chi-square quantile level must lie in (0, 1), got {q}")
    return float(2.0 * special.gammaincinv(df / 2, q))


def t_sf(x, df):
    """Student's t survival function, ``scipy.stats.t.sf``."""
    return special.stdtr(df, -np.asarray(x, dtype=float))


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties given their mean rank (``scipy.stats.rankdata``'s ``'average'``); the
    ranks are half-integers, exact whichever way they are computed."""
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    first = np.r_[True, xs[1:] != xs[:-1]]
    group = np.cumsum(first) - 1
    starts = np.r_[np.flatnonzero(first), x.size]  # 0-based start of each tie group
    ranks = np.empty(x.size)
    ranks[order] = 0.5 * (starts[group] + starts[group + 1] + 1)
    return ranks


def spearman(x, y) -> tuple[float, float]:
    """Spearman's rank correlation of ``x`` and ``y`` (shape (n,), finite, n >= 3, neither
    constant) and its two-sided p-value, as ``scipy.stats.spearmanr(x, y)`` computes them.

    Returns
    -------
    rho, p : float
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 3:
        raise ValueError("spearman needs two 1-D arrays of one length >= 3")
    # (n, 2) in Fortran order, the layout of scipy's ranked columns (np.apply_along_axis
    # hands back a transposed buffer): np.corrcoef's product then runs on the same layout
    ranked = np.vstack((_average_ranks(x), _average_ranks(y))).T
    rs = np.corrcoef(ranked, rowvar=False)
    dof = x.size - 2
    with np.errstate(divide="ignore"):
        t = rs * np.sqrt((dof / ((rs + 1.0) * (1.0 - rs))).clip(0))
    p = 2 * special.stdtr(dof, -np.abs(t))
    return float(rs[1, 0]), float(p[1, 0])
