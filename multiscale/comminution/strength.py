"""Strength distribution of single particles: the three forms of the paper's Table 1.

The probability ``P(F)`` that a particle breaks at or below a crushing force ``F`` (N):

* Weibull, Eq (1):    ``P = 1 - exp[-(F/a)^b]``  ->
  ``scipy.stats.weibull_min(c=b, scale=a)``
* lognormal, Eq (2):  ``P = 1/2 [1 + erf((ln F - a)/(b sqrt 2))]``  ->
  ``scipy.stats.lognorm(s=b, scale=exp(a))``
* logistic, Eq (3):   ``P = 1 - 1/(1 + (F/a)^b)``  ->
  ``scipy.stats.fisk(c=b, scale=a)``

Units: ``F`` in newtons. For Weibull and logistic ``a`` is a force (N); for the lognormal
``a`` is the mean of ``ln(F / 1 N)`` (the natural log of the force in newtons) and ``b`` its
standard deviation, so ``exp(a)`` N is the median. ``b`` is dimensionless in all three.

All three are location-scale families in ``y = ln F``: ``z = (y - mu) / sigma`` with
``mu = ln a, sigma = 1/b`` (Weibull: smallest-extreme-value z; logistic: logistic z) or
``mu = a, sigma = b`` (lognormal: normal z). The fits below work in that form.

Size effect (optional): the force scale depends on the particle diameter ``d`` (m) as
``a(d) = a_ref (d / d_ref)^k`` (for the lognormal ``a(d) = a_ref + k ln(d / d_ref)``, the
same law on the force scale ``exp(a)``). ``k = size_exponent``, ``d_ref = reference_diameter``.

Fits (:func:`fit_strength`):

* ``method="lsq"`` -- the paper's fit (Table 4): least squares of ``P(F_i)`` against the
  empirical cumulative breakage probability at the sorted forces, reported with ``R^2``.
  Plotting position ``i/(n+1)`` (Weibull's mean rank) by default: ``E[P(F_(i))] = i/(n+1)``
  exactly for any continuous distribution, so under the true model the residuals in
  probability space have zero mean, the natural target for least squares in ``P``; it never
  reaches 0 or 1. ``(i-0.5)/n`` (Hazen) is available. Right-censored tests are handled by
  Johnson's adjusted ranks (the censored generalisation of both positions).
* ``method="mle"`` -- maximum likelihood with right censoring (``broken == 0``: the particle
  had not broken at the recorded maximum force, so it contributes ``log(1 - P)``), optionally
  with the size exponent ``k``.

Intervals: percentile bootstrap over tests (resampling whole rows, valid with censoring) from
a seeded :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from scipy import optimize, special

from multiscale.errors import MultiscaleError

__all__ = [
    "FORMS",
    "Logistic",
    "Lognormal",
    "StrengthDistribution",
    "StrengthFit",
    "Weibull",
    "compare_forms",
    "empirical_probability",
    "fit_strength",
    "make_strength",
]

FORMS = ("logistic", "weibull", "lognormal")
PLOTTING_POSITIONS = ("i/(n+1)", "(i-0.5)/n")


# --------------------------------------------------------------------------------------
# standardised kernels in z = (ln F - mu) / sigma: log pdf, log sf and their z-derivatives
# --------------------------------------------------------------------------------------
def _z_logpdf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return z - np.exp(z)
    if form == "lognormal":
        return -0.5 * z * z - 0.5 * math.log(2.0 * math.pi)
    return -z - 2.0 * np.logaddexp(0.0, -z)


def _z_logsf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return -np.exp(z)
    if form == "lognormal":
        return special.log_ndtr(-z)
    return -np.logaddexp(0.0, z)


def _z_cdf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return -np.expm1(-np.exp(z))
    if form == "lognormal":
        return special.ndtr(z)
    return special.expit(z)


def _z_dlogpdf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return 1.0 - np.exp(z)
    if form == "lognormal":
        return -z
    return 1.0 - 2.0 * special.expit(z)


def _z_dlogsf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return -np.exp(z)
    if form == "lognormal":
        return -np.exp(-0.5 * z * z - 0.5 * math.log(2.0 * math.pi) - special.log_ndtr(-z))
    return -special.expit(z)


def _z_d2logpdf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return -np.exp(z)
    if form == "lognormal":
        return -np.ones_like(z)
    p = special.expit(z)
    return -2.0 * p * (1.0 - p)


def _z_d2logsf(form: str, z: np.ndarray) -> np.ndarray:
    if form == "weibull":
        return -np.exp(z)
    if form == "lognormal":
        lam = -_z_dlogsf(form, z)  # inverse Mills ratio phi(z)/Phi(-z)
        return -lam * (lam - z)
    p = special.expit(z)
    return -p * (1.0 - p)


def _z_pdf(form: str, z: np.ndarray) -> np.ndarray:
    return np.exp(_z_logpdf(form, z))


# --------------------------------------------------------------------------------------
# distributions
# --------------------------------------------------------------------------------------
def _log_force(force) -> np.ndarray:
    """``ln F`` of forces (N); -inf where ``F <= 0`` (no log of a non-positive force)."""
    f = np.asarray(force, dtype=float)
    pos = f > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(pos, np.log(np.where(pos, f, 1.0)), -np.inf)


@dataclass(frozen=True)
class StrengthDistribution:
    """Base of the three strength distributions (paper Table 1, Eqs 1-3).

    Parameters
    ----------
    a, b : float
        The paper's parameters (see the module docstring for units per form).
    size_exponent : float
        ``k`` in ``a(d) = a_ref (d/d_ref)^k``; 0 means no size effect.
    reference_diameter : float or None
        ``d_ref`` (m); required when ``size_exponent != 0``.
    """

    a: float
    b: float
    size_exponent: float = 0.0
    reference_diameter: float | None = None

    form: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name in ("a", "b", "size_exponent"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise MultiscaleError(f"{self.form} strength: {name} must be finite, got {value}")
            object.__setattr__(self, name, float(value))
        if self.b <= 0:
            raise MultiscaleError(f"{self.form} strength: b must be > 0, got {self.b}")
        if self.form != "lognormal" and self.a <= 0:
            raise MultiscaleError(f"{self.form} strength: a must be > 0 N, got {self.a}")
        if self.reference_diameter is not None:
            d_ref = float(self.reference_diameter)
            if not (np.isfinite(d_ref) and d_ref > 0):
                raise MultiscaleError(f"reference_diameter must be > 0 m, got {d_ref}")
            object.__setattr__(self, "reference_diameter", d_ref)
        if self.size_exponent != 0.0 and self.reference_diameter is None:
            raise MultiscaleError("a size_exponent needs a reference_diameter (m)")

    # --- location-scale form in ln F ------------------------------------------------
    @property
    def params(self) -> dict[str, float]:
        """The paper's parameters (and the size law when present) as a dict."""
        out = {"a": self.a, "b": self.b}
        if self.size_exponent != 0.0:
            out["k"] = self.size_exponent
            out["reference_diameter"] = float(self.reference_diameter)
        return out

    def _mu_sigma(self) -> tuple[float, float]:
        if self.form == "lognormal":
            return self.a, self.b
        return math.log(self.a), 1.0 / self.b

    def _size_shift(self, diameter) -> np.ndarray | float:
        """``k ln(d/d_ref)``: the shift of ``ln(scale)`` at diameter ``d`` (m)."""
        if diameter is None or self.size_exponent == 0.0:
            return 0.0
        d = np.asarray(diameter, dtype=float)
        if np.any(~np.isfinite(d)) or np.any(d <= 0):
            raise MultiscaleError("diameters must be finite and > 0 m")
        return self.size_exponent * np.log(d / self.reference_diameter)

    def scale(self, diameter=None) -> np.ndarray | float:
        """Force scale (N) at ``diameter``: ``a(d)`` (Weibull, logistic) or ``exp(a(d))``."""
        mu, _ = self._mu_sigma()
        return np.exp(mu + self._size_shift(diameter))

    def scipy(self, diameter=None):
        """The frozen :mod:`scipy.stats` distribution (at ``diameter`` when size-dependent).

        :mod:`scipy.stats` is imported here, at the first call: its import costs ~0.4 s,
        which nothing else of this class needs."""
        from scipy import stats

        s = self.scale(diameter)
        if self.form == "weibull":
            return stats.weibull_min(c=self.b, scale=s)
        if self.form == "lognormal":
            return stats.lognorm(s=self.b, scale=s)
        return stats.fisk(c=self.b, scale=s)

    # --- the public functions -------------------------------------------------------
    def _z(self, log_force, diameter) -> np.ndarray:
        """``z = (ln F - mu(d)) / sigma`` from ``ln F`` (-inf gives -inf)."""
        mu, sigma = self._mu_sigma()
        return (np.asarray(log_force, dtype=float) - mu - self._size_shift(diameter)) / sigma

    def cdf(self, force, diameter=None) -> np.ndarray:
        """``P(F)``: probability of breaking at or below ``force`` (N), Eqs (1)-(3).

        Evaluated in ``z = (ln F - mu) / sigma`` with :mod:`scipy.special` (the same values
        as :meth:`scipy` ``.cdf`` to a few ulp, without building a frozen distribution per
        call: the PBM and the diagnosis call it thousands of times); 0 for ``F <= 0``.
        """
        return self.cdf_log(_log_force(force), diameter)

    def cdf_log(self, log_force, diameter=None) -> np.ndarray:
        """``P(F)`` at ``F = exp(log_force)`` (``log_force`` = ln(F / 1 N)), without forming
        ``F``: the bed selection tabulates ``P`` on a uniform grid in ``ln F``."""
        z = self._z(log_force, diameter)
        with np.errstate(over="ignore", under="ignore"):
            return _z_cdf(self.form, z)

    def sf(self, force, diameter=None) -> np.ndarray:
        """``1 - P(F)``: probability of surviving ``force`` (N), from the log survival
        function (accurate in the upper tail); 1 for ``F <= 0``."""
        z = self._z(_log_force(force), diameter)
        with np.errstate(over="ignore", under="ignore"):
            return np.exp(_z_logsf(self.form, z))

    def pdf(self, force, diameter=None) -> np.ndarray:
        """``dP/dF`` (1/N)."""
        return self.scipy(diameter).pdf(np.asarray(force, dtype=float))

    def ppf(self, q, diameter=None) -> np.ndarray:
        """Force (N) at breakage probability ``q`` (0 at ``q = 0``, ``inf`` at 1):
        ``exp(mu(d) + sigma z(q))`` with ``z`` the standard quantile of the form, the
        inversion :meth:`sample` draws by (equal to :meth:`scipy` ``.ppf`` to rounding)."""
        mu, sigma = self._mu_sigma()
        with np.errstate(divide="ignore", invalid="ignore"):
            y = mu + self._size_shift(diameter) + sigma * self._z_ppf(np.asarray(q, dtype=float))
        return np.exp(y)

    def median(self, diameter=None) -> np.ndarray | float:
        """Median strength (N): ``a`` for the logistic, ``exp(a)`` lognormal, ``a ln2^(1/b)``."""
        med = self.ppf(0.5, diameter)
        return float(med) if np.ndim(med) == 0 else med

    def sample(
        self, rng: np.random.Generator, n: int, diameters: np.ndarray | None = None
    ) -> np.ndarray:
        """Draw ``n`` strengths (N), shape ``(n,)``, by inversion of uniforms from ``rng``.

        ``diameters`` (m), shape ``(n,)`` or scalar, sets each particle's scale when the
        distribution has a size effect.
        """
        if not isinstance(rng, np.random.Generator):
            raise MultiscaleError("sample needs a numpy.random.Generator")
        n = int(n)
        if n < 0:
            raise MultiscaleError(f"n must be >= 0, got {n}")
        if diameters is not None:
            diameters = np.broadcast_to(np.asarray(diameters, dtype=float), (n,))
        mu, sigma = self._mu_sigma()
        q = rng.random(n)
        y = mu + self._size_shift(diameters) + sigma * self._z_ppf(q)
        return np.exp(y)

    def _z_ppf(self, q: np.ndarray) -> np.ndarray:
        if self.form == "weibull":
            return np.log(-np.log1p(-q))
        if self.form == "lognormal":
            return special.ndtri(q)
        return special.logit(q)

    def with_size_effect(self, size_exponent: float, reference_diameter: float):
        """A copy with the size law ``a(d) = a (d/d_ref)^k``."""
        return dataclasses.replace(
            self, size_exponent=size_exponent, reference_diameter=reference_diameter
        )


@dataclass(frozen=True)
class Weibull(StrengthDistribution):
    """Eq (1): ``P = 1 - exp[-(F/a)^b]``; ``a`` (N) the scale, ``b`` the Weibull modulus."""

    form: ClassVar[str] = "weibull"


@dataclass(frozen=True)
class Lognormal(StrengthDistribution):
    """Eq (2): ``P = 1/2 [1 + erf((ln F - a)/(b sqrt2))]``; ``a`` mean, ``b`` std of ln(F/N)."""

    form: ClassVar[str] = "lognormal"


@dataclass(frozen=True)
class Logistic(StrengthDistribution):
    """Eq (3): ``P = 1 - 1/(1 + (F/a)^b)`` (log-logistic); ``a`` (N) the median, ``b`` shape."""

    form: ClassVar[str] = "logistic"


_CLASSES = {"logistic": Logistic, "weibull": Weibull, "lognormal": Lognormal}


def make_strength(form: str, a: float, b: float, **kw) -> StrengthDistribution:
    """Build the strength distribution of ``form`` ("logistic" | "weibull" | "lognormal")."""
    try:
        cls = _CLASSES[form]
    except KeyError:
        raise MultiscaleError(f"unknown strength form {form!r}; choose one of {FORMS}") from None
    return cls(a, b, **kw)


def _from_mu_sigma(form: str, mu: float, sigma: float, k: float, d_ref) -> StrengthDistribution:
    if form == "lognormal":
        a, b = mu, sigma
    else:
        a, b = math.exp(mu), 1.0 / sigma
    if k == 0.0:
        return make_strength(form, a, b)
    return make_strength(form, a, b, size_exponent=k, reference_diameter=d_ref)


# --------------------------------------------------------------------------------------
# empirical probability, fits
# --------------------------------------------------------------------------------------
def empirical_probability(
    forces: np.ndarray, broken: np.ndarray | None = None, plotting_position: str = "i/(n+1)"
) -> tuple[np.ndarray, np.ndarray]:
    """Empirical cumulative breakage probability at the broken tests' forces.

    Parameters
    ----------
    forces : ndarray, shape (n,)
        Crushing forces (N), or maximum loads of unbroken tests.
    broken : ndarray of {0, 1}, shape (n,), optional
        1 = broke at that force, 0 = right-censored. Default: all broken.
    plotting_position : {"i/(n+1)", "(i-0.5)/n"}
        ``i`` is Johnson's adjusted rank (equal to the plain rank without censoring).

    Returns
    -------
    force, probability : ndarray, shape (n_broken,)
        The broken tests' forces in ascending order and their plotting positions.
    """
    forces, broken, _ = _validate(forces, broken, None)
    if plotting_position not in PLOTTING_POSITIONS:
        raise MultiscaleError(f"plotting_position must be one of {PLOTTING_POSITIONS}")
    n = forces.size
    # censored before broken at equal force: a survivor at F does not count below F
    order = np.lexsort((broken, forces))
    f_sorted, b_sorted = forces[order], broken[order]
    reverse_rank = n - np.arange(n)  # items at or beyond each position
    rank = 0.0
    ranks = []
    for is_broken, rr in zip(b_sorted, reverse_rank, strict=True):
        if is_broken:
            rank += (n + 1.0 - rank) / (1.0 + rr)
            ranks.append(rank)
    ranks = np.asarray(ranks)
    if plotting_position == "i/(n+1)":
        prob = ranks / (n + 1.0)
    else:
        prob = (ranks - 0.5) / n
    return f_sorted[b_sorted == 1], prob


def _validate(forces, broken, diameters):
    forces = np.asarray(forces, dtype=float).ravel()
    if forces.size == 0 or np.any(~np.isfinite(forces)) or np.any(forces <= 0):
        raise MultiscaleError("crushing forces must be a non-empty array of finite values > 0 N")
    if broken is None:
        broken = np.ones(forces.size, dtype=np.int8)
    else:
        broken = np.asarray(broken).ravel()
        if broken.shape != forces.shape or not np.all(np.isin(broken, (0, 1))):
            raise MultiscaleError("broken must be 1/0 per test, same length as forces")
        broken = broken.astype(np.int8)
    if diameters is not None:
        diameters = np.asarray(diameters, dtype=float).ravel()
        if diameters.shape != forces.shape:
            raise MultiscaleError("diameters must have one value per test")
        if np.any(~np.isfinite(diameters)) or np.any(diameters <= 0):
            raise MultiscaleError("diameters must be finite and > 0 m")
    return forces, broken, diameters


@dataclass(frozen=True)
class StrengthFit:
    """Result of :func:`fit_strength`.

    Attributes
    ----------
    distribution : StrengthDistribution
        The fitted distribution (with the size law when ``size_effect``).
    params : dict
        ``a``, ``b`` (and ``k``, ``reference_diameter`` (m) with the size effect).
    intervals : dict[str, tuple[float, float]]
        Percentile bootstrap intervals (``confidence`` level) for ``a``, ``b`` (``k``).
    r2 : float
        ``R^2`` of ``P(F_i)`` against the plotting positions (as Table 4); with a size effect
        ``P`` is the mixture ``mean_j P(F | d_j)`` over the tested diameters (the pooled
        sample's distribution, which the empirical probability estimates).
    loglik, aic, bic : float
        Censored log-likelihood of the forces (density in 1/N) at the fitted parameters, and
        ``AIC = 2p - 2 loglik``, ``BIC = p ln n - 2 loglik``.
    """

    distribution: StrengthDistribution
    form: str
    method: str
    n: int
    n_censored: int
    params: dict
    intervals: dict
    r2: float
    loglik: float
    aic: float
    bic: float
    plotting_position: str
    n_boot: int = 0
    confidence: float = 0.95
    bootstrap: dict = field(default_factory=dict, repr=False)


def _loglik_and_grad(theta, form, y, broken, u, with_k):
    """Censored log-likelihood (density in 1/N) at ``theta = (mu, ln sigma[, k])``."""
    mu, s = theta[0], theta[1]
    k = theta[2] if with_k else 0.0
    sigma = math.exp(s)
    z = (y - mu - k * u) / sigma
    is_b = broken == 1
    zb, zc = z[is_b], z[~is_b]
    ll = np.sum(_z_logpdf(form, zb)) - zb.size * s - np.sum(y[is_b]) + np.sum(_z_logsf(form, zc))
    w = np.empty_like(z)
    w[is_b] = _z_dlogpdf(form, zb)
    w[~is_b] = _z_dlogsf(form, zc)
    grad = [-np.sum(w) / sigma, -np.sum(w * z) - zb.size]
    if with_k:
        grad.append(-np.sum(w * u) / sigma)
    return float(ll), np.asarray(grad)


def _start(form, y, broken):
    yb = y[broken == 1] if np.any(broken == 1) else y
    m, sd = float(np.mean(yb)), float(np.std(yb))
    sd = sd if sd > 1e-6 else 0.1
    if form == "weibull":
        sigma = sd * math.sqrt(6.0) / math.pi
        return m + 0.5772 * sigma, sigma
    if form == "logistic":
        return m, sd * math.sqrt(3.0) / math.pi
    return m, sd


def _batch_loglik(form, eta, beta, kappa, y, u, is_b, weights):
    """Log-likelihood in the concave parametrisation ``z = eta*y - beta - kappa*u``.

    Shapes: ``eta, beta, kappa`` (R, 1); ``y, u, is_b`` (n,); ``weights`` (R, n) bootstrap
    multiplicities. Returns z (R, n) and the log-likelihood (R,) up to ``-sum(y_broken)``.
    """
    z = eta * y - beta - kappa * u
    with np.errstate(over="ignore", invalid="ignore"):
        ell = np.where(is_b, _z_logpdf(form, z), _z_logsf(form, z))
        n_b = (weights * is_b).sum(axis=1)
        ll = (weights * ell).sum(axis=1) + n_b * np.log(eta[:, 0])
    return z, np.where(np.isfinite(ll), ll, -np.inf), n_b


def _mle_batch(form, y, broken, u, with_k, weights, max_iter=100):
    """Maximum likelihood for R weighted replicates at once (damped Newton).

    With ``eta = 1/sigma, beta = mu/sigma, kappa = k/sigma`` the censored log-likelihood
    is concave (all three standard densities and survival functions are log-concave and
    ``z`` is linear in the parameters; Burridge 1981), so Newton with step halving from
    the moment estimates converges to the unique maximum.

    Returns ``theta`` (R, 3) as ``(mu, sigma, k)`` and a converged mask (R,).
    """
    R, n = weights.shape
    is_b = broken == 1
    mu0, sigma0 = _start(form, y, broken)
    p = 3 if with_k else 2
    par = np.zeros((R, 3))
    par[:, 0], par[:, 1] = 1.0 / sigma0, mu0 / sigma0
    x = np.stack([y, -np.ones(n), -u])[:p]  # dz/d(eta, beta, kappa), (p, n)
    converged = np.zeros(R, dtype=bool)
    _, ll, n_b = _batch_loglik(form, par[:, :1], par[:, 1:2], par[:, 2:3], y, u, is_b, weights)
    for _ in range(max_iter):
        z = par[:, :1] * y - par[:, 1:2] - par[:, 2:3] * u
        with np.errstate(over="ignore", invalid="ignore"):
            g1 = np.where(is_b, _z_dlogpdf(form, z), _z_dlogsf(form, z)) * weights
            h1 = np.where(is_b, _z_d2logpdf(form, z), _z_d2logsf(form, z)) * weights
        grad = g1 @ x.T  # (R, p)
        grad[:, 0] += n_b / par[:, 0]
        hess = np.einsum("rn,in,jn->rij", h1, x, x)
        hess[:, 0, 0] -= n_b / par[:, 0] ** 2
        ok = np.all(np.isfinite(grad), axis=1) & np.all(np.isfinite(hess), axis=(1, 2))
        step = np.zeros((R, p))
        with np.errstate(all="ignore"):
            det_ok = ok & (np.abs(np.linalg.det(np.where(ok[:, None, None], hess, -np.eye(p))))
                           > 1e-300)
        if np.any(det_ok):
            try:
                step[det_ok] = -np.linalg.solve(hess[det_ok], grad[det_ok][..., None])[..., 0]
            except np.linalg.LinAlgError:
                det_ok[:] = False
        decrement = -np.einsum("ri,ri->r", grad, step)
        converged = det_ok & (np.abs(decrement) < 1e-10)
        active = det_ok & ~converged
        if not np.any(active):
            break
        t = np.ones(R)
        for _half in range(40):
            trial = par.copy()
            trial[:, :p] += t[:, None] * step
            bad_eta = trial[:, 0] <= 0
            trial[bad_eta] = par[bad_eta]
            _, ll_t, _ = _batch_loglik(form, trial[:, :1], trial[:, 1:2], trial[:, 2:3],
                                       y, u, is_b, weights)
            accept = active & ~bad_eta & (ll_t >= ll - 1e-12 * np.abs(ll))
            par[accept], ll[accept] = trial[accept], ll_t[accept]
            active = active & ~accept
            if not np.any(active):
                break
            t = np.where(active, 0.5 * t, t)
    sigma = 1.0 / par[:, 0]
    theta = np.column_stack([par[:, 1] * sigma, sigma, par[:, 2] * sigma])
    return theta, converged


def _fit_lsq(form, y, broken, plotting_position):
    f_b, prob = empirical_probability(np.exp(y), broken, plotting_position)
    yb = np.log(f_b)
    mu0, sigma0 = _start(form, y, broken)

    def resid(theta):
        return _z_cdf(form, (yb - theta[0]) / math.exp(theta[1])) - prob

    def jac(theta):
        sigma = math.exp(theta[1])
        z = (yb - theta[0]) / sigma
        p = _z_pdf(form, z)
        return np.column_stack([-p / sigma, -p * z])

    res = optimize.least_squares(resid, [mu0, math.log(sigma0)], jac=jac, method="lm")
    return res.x


def _r2(dist, forces, broken, diameters, plotting_position):
    f_b, prob = empirical_probability(forces, broken, plotting_position)
    if diameters is None or dist.size_exponent == 0.0:
        pred = dist.cdf(f_b)
    else:  # the pooled sample's P: the mixture over the tested diameters
        pred = dist.cdf(f_b[:, None], diameters[None, :]).mean(axis=1)
    ss_tot = float(np.sum((prob - prob.mean()) ** 2))
    return 1.0 - float(np.sum((pred - prob) ** 2)) / ss_tot if ss_tot > 0 else float("nan")


def fit_strength(
    forces: np.ndarray,
    broken: np.ndarray | None = None,
    diameters: np.ndarray | None = None,
    form: str = "logistic",
    method: str = "mle",
    size_effect: bool = False,
    n_boot: int = 200,
    rng: np.random.Generator | None = None,
    plotting_position: str = "i/(n+1)",
    reference_diameter: float | None = None,
    confidence: float = 0.95,
) -> StrengthFit:
    """Fit a strength distribution to single-particle crushing tests.

    Parameters
    ----------
    forces : ndarray, shape (n,)
        Crushing force (N) of each test; for unbroken tests the maximum load reached.
    broken : ndarray of {0, 1}, shape (n,), optional
        0 marks a right-censored test. Default: all broken.
    diameters : ndarray, shape (n,), optional
        Particle diameters (m); needed for ``size_effect``.
    form : {"logistic", "weibull", "lognormal"}
    method : {"mle", "lsq"}
        Maximum likelihood (censoring-aware, size effect possible) or the paper's least
        squares on the empirical probability (no size effect).
    size_effect : bool
        Fit ``k`` of ``a(d) = a_ref (d/d_ref)^k`` (MLE only).
    n_boot : int
        Bootstrap replicates for the intervals (0: no intervals).
    rng : numpy.random.Generator, optional
        Source of the bootstrap resamples; default ``np.random.default_rng(0)`` so that
        results are reproducible.
    plotting_position : {"i/(n+1)", "(i-0.5)/n"}
    reference_diameter : float, optional
        ``d_ref`` (m); default the median diameter (recorded in ``params``).
    confidence : float
        Level of the percentile intervals.

    Returns
    -------
    StrengthFit
    """
    if form not in FORMS:
        raise MultiscaleError(f"unknown strength form {form!r}; choose one of {FORMS}")
    if method not in ("mle", "lsq"):
        raise MultiscaleError(f"method must be 'mle' or 'lsq', got {method!r}")
    if plotting_position not in PLOTTING_POSITIONS:
        raise MultiscaleError(f"plotting_position must be one of {PLOTTING_POSITIONS}")
    forces, broken, diameters = _validate(forces, broken, diameters)
    n, n_broken = forces.size, int(broken.sum())
    n_par = 3 if size_effect else 2
    if n_broken < n_par:
        raise MultiscaleError(f"need at least {n_par} broken tests to fit, got {n_broken}")
    if size_effect:
        if method != "mle":
            raise MultiscaleError("the size effect is fitted by maximum likelihood (method='mle')")
        if diameters is None:
            raise MultiscaleError("size_effect=True needs the particle diameters")
        d_ref = float(np.median(diameters)) if reference_diameter is None else reference_diameter
        if not d_ref > 0:
            raise MultiscaleError("reference_diameter must be > 0 m")
        u = np.log(diameters / d_ref)
        if np.ptp(u) == 0:
            raise MultiscaleError("size effect: all diameters are equal")
    else:
        d_ref, u = None, np.zeros(n)
    y = np.log(forces)

    def lsq_one(idx):
        theta = _fit_lsq(form, y[idx], broken[idx], plotting_position)
        return theta[0], math.exp(theta[1]), 0.0

    if method == "mle":
        theta, ok = _mle_batch(form, y, broken, u, size_effect, np.ones((1, n)))
        if not ok[0]:
            raise MultiscaleError(f"{form} maximum-likelihood fit did not converge")
        mu, sigma, k = theta[0]
    else:
        mu, sigma, k = lsq_one(np.arange(n))
    dist = _from_mu_sigma(form, mu, sigma, k, d_ref)
    theta_ll = np.array([mu, math.log(sigma)] + ([k] if size_effect else []))
    loglik, _ = _loglik_and_grad(theta_ll, form, y, broken, u, size_effect)
    r2 = _r2(dist, forces, broken, diameters, plotting_position)

    names = ["a", "b"] + (["k"] if size_effect else [])
    params = {name: getattr(dist, "size_exponent" if name == "k" else name) for name in names}
    if size_effect:
        params["reference_diameter"] = d_ref
    boot: dict[str, np.ndarray] = {}
    intervals: dict[str, tuple[float, float]] = {}
    if n_boot:
        rng = np.random.default_rng(0) if rng is None else rng
        n_boot = int(n_boot)
        idx = rng.integers(0, n, (n_boot, n))
        valid = (broken[idx].sum(axis=1) >= n_par) & (np.ptp(y[idx], axis=1) > 0)
        if size_effect:
            valid &= np.ptp(u[idx], axis=1) > 0
        if method == "mle":
            weights = np.bincount((idx + n * np.arange(n_boot)[:, None]).ravel(),
                                  minlength=n_boot * n).reshape(n_boot, n)[valid]
            draws, ok = _mle_batch(form, y, broken, u, size_effect, weights.astype(float))
            draws = draws[ok]
        else:
            draws = np.array([lsq_one(i) for i in idx[valid]]).reshape(-1, 3)
        if form == "lognormal":
            ab = np.column_stack([draws[:, 0], draws[:, 1], draws[:, 2]])
        else:
            ab = np.column_stack([np.exp(draws[:, 0]), 1.0 / draws[:, 1], draws[:, 2]])
        if ab.shape[0] >= 10:
            lo, hi = 50 * (1 - confidence), 50 * (1 + confidence)
            for j, name in enumerate(names):
                boot[name] = ab[:, j]
                intervals[name] = (float(np.percentile(ab[:, j], lo)),
                                   float(np.percentile(ab[:, j], hi)))
    return StrengthFit(
        distribution=dist, form=form, method=method, n=n, n_censored=n - n_broken,
        params=params, intervals=intervals, r2=r2, loglik=loglik,
        aic=2 * n_par - 2 * loglik, bic=n_par * math.log(n) - 2 * loglik,
        plotting_position=plotting_position, n_boot=int(n_boot), confidence=confidence,
        bootstrap=boot,
    )


def compare_forms(
    forces: np.ndarray, broken: np.ndarray | None = None, **kw
) -> list[StrengthFit]:
    """Fit all three forms of Table 1 (same options as :func:`fit_strength`), sorted by AIC."""
    fits = [fit_strength(forces, broken, form=form, **kw) for form in FORMS]
    return sorted(fits, key=lambda f: f.aic)
