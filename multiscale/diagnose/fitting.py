"""Fitting base model and mechanisms, held-out check, bootstrap calibration, intervals.

A *component* is the model of one kind of recording (crushing tests, fragments, curves,
sieve analyses) over its independent *units* (tests, broken particles, curves, sieved
samples).  It exposes the protocol :class:`Component`; this module does the statistics
that are the same for all of them:

1. maximum likelihood of the base model and of each nested extension (:func:`fit`);
2. the likelihood-ratio gain ``G = 2 (l_ext - l_base)`` and its nominal chi-square
   p-value, turned into the score ``T = -log p`` (comparable across mechanisms with
   different numbers of parameters);
3. a held-out gain: K-fold over whole units (tests / particles / curves / samples are left
   out, never single bins) - :func:`held_out_gain`;
4. the false-discovery control across the catalogue: a parametric bootstrap of
   ``max_m T_m`` under the fitted base model (simulate, refit base and every candidate) -
   :func:`bootstrap_max_score`;
5. profile-likelihood 95 % intervals of the winner's parameters (:func:`profile_interval`).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import optimize

from multiscale.diagnose._slsqp import minimize_slsqp
from multiscale.diagnose.covariates import combine, is_covariate, resolve, split
from multiscale.diagnose.locate import Comparison
from multiscale.diagnose.mechanisms import Parameter
from multiscale.diagnose.pvalues import chi2_logsf, chi2_ppf

__all__ = [
    "Component",
    "quick_gain",
    "Fit",
    "bootstrap_max_score",
    "fit",
    "held_out_gain",
    "loglik",
    "profile_interval",
    "score",
    "unit_bootstrap_interval",
]


class Component(Protocol):
    """The model of one kind of recording (see the module docstring)."""

    kind: str
    n_units: int
    base_parameters: tuple[Parameter, ...]

    def base_start(self) -> np.ndarray: ...

    def candidates(self) -> dict[str, str | None]:
        """Mechanism identifier -> ``None`` if it applies here, else the reason it does not."""
        ...

    def loglik(
        self, base: np.ndarray, ext: np.ndarray, mechanism: str | None
    ) -> np.ndarray:
        """Log-likelihood of each unit, shape (n_units,)."""
        ...

    def simulate(self, base: np.ndarray, rng: np.random.Generator) -> Component:
        """Same design, new data drawn from the base model."""
        ...

    def comparisons(
        self, base: np.ndarray, ext: np.ndarray, mechanism: str | None,
        rng: np.random.Generator,
    ) -> list[Comparison]: ...


@dataclass(frozen=True)
class Fit:
    """A maximum-likelihood fit of a component, base or extended by ``mechanism``."""

    mechanism: str | None
    base: np.ndarray
    ext: np.ndarray
    loglik: float
    n_parameters: int
    n_units: int

    @property
    def aic(self) -> float:
        return 2 * self.n_parameters - 2 * self.loglik

    @property
    def bic(self) -> float:
        return self.n_parameters * np.log(max(self.n_units, 1)) - 2 * self.loglik


#: per component: (base, ext, mechanism) -> its unit log-likelihoods (see :func:`loglik`)
_LOGLIK_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
#: entries kept per component (the newest; a fit revisits recent points)
_LOGLIK_CACHE_SIZE = 512


def loglik(comp: Component, base: np.ndarray, ext: np.ndarray, mechanism: str | None
           ) -> np.ndarray:
    """``comp.loglik(base, ext, mechanism)``, remembered per component.

    A fit evaluates the same point more than once (a grid point that is also a local start,
    the quick screen's null, a fold's start); a component's log-likelihood is a pure function
    of its arguments, so a repeated point is answered from memory - the same array, bit for
    bit. Components are keys by identity and dropped with them; one that cannot be a weak
    key, or that says its log-likelihood also depends on what it evaluated before
    (``pure_loglik = False``), is evaluated every time. Do not modify the returned array.

    Returns
    -------
    ndarray, shape (n_units,)
    """
    b = np.asarray(base, dtype=float)
    e = np.asarray(ext, dtype=float)
    if not getattr(comp, "pure_loglik", True):
        return comp.loglik(b, e, mechanism)
    key = (b.tobytes(), e.tobytes(), mechanism)
    try:
        memo = _LOGLIK_CACHE.get(comp)
        if memo is None:
            memo = _LOGLIK_CACHE[comp] = {}
    except TypeError:  # unhashable or not weak-referenceable
        return comp.loglik(b, e, mechanism)
    out = memo.get(key)
    if out is None:
        out = np.asarray(comp.loglik(b, e, mechanism))
        _remember(memo, key, out)
    return out


def _remember(memo: dict, key, out: np.ndarray) -> None:
    if len(memo) >= _LOGLIK_CACHE_SIZE:
        memo.pop(next(iter(memo)))
    memo[key] = out


def _loglik_many(comp: Component, points: list[tuple[np.ndarray, np.ndarray]],
                 mechanism: str | None) -> list[np.ndarray]:
    """:func:`loglik` at each ``(base, ext)`` of ``points``: by the component's
    ``loglik_many`` (one call for all, the same bits as one by one) where it has one,
    remembered as :func:`loglik` remembers."""
    many = getattr(comp, "loglik_many", None)
    if many is None or not getattr(comp, "pure_loglik", True):
        return [loglik(comp, b, e, mechanism) for b, e in points]
    lls = np.asarray(many([b for b, _ in points], [e for _, e in points], mechanism))
    try:
        memo = _LOGLIK_CACHE.setdefault(comp, {})
    except TypeError:
        return list(lls)
    for (b, e), ll in zip(points, lls, strict=True):
        _remember(memo, (np.asarray(b, dtype=float).tobytes(),
                         np.asarray(e, dtype=float).tobytes(), mechanism), ll)
    return list(lls)


def _is_log(p: Parameter) -> bool:
    return p.lower > 0 and p.upper / p.lower > 100


def _to_free(x: np.ndarray, params: tuple[Parameter, ...]) -> np.ndarray:
    return np.array([np.log(v) if _is_log(p) else v for v, p in zip(x, params, strict=True)])


def _from_free(u: np.ndarray, params: tuple[Parameter, ...]) -> np.ndarray:
    return np.array([np.exp(v) if _is_log(p) else v for v, p in zip(u, params, strict=True)])


def _free_bounds(params: tuple[Parameter, ...]) -> list[tuple[float, float]]:
    return [(np.log(p.lower), np.log(p.upper)) if _is_log(p) else (p.lower, p.upper)
            for p in params]


def _ext_starts(params: tuple[Parameter, ...]) -> list[np.ndarray]:
    """Null, then points at 1/4 and 3/4 of the (free) range: a small multistart."""
    lo = np.array([b[0] for b in _free_bounds(params)])
    hi = np.array([b[1] for b in _free_bounds(params)])
    null = _to_free(np.array([p.null for p in params]), params)
    starts = [np.clip(null, lo, hi)]
    for f in (0.25, 0.75):
        starts.append(lo + f * (hi - lo))
    return starts


def _grid_start(nll, ub, eparams, free_idx, nb, fixed, prior=None, n_points=None,
                keep: int = 1, nll_many=None) -> list[np.ndarray]:
    """Best point of a coarse grid over the extension parameters (base held at ``ub``).

    Likelihood surfaces of the extensions can be flat far from the truth (a yield pressure
    above every break, a damage rate that breaks every particle), where a local optimizer
    started at the null or mid-range never moves; the grid finds the basin. ``nll_many``:
    ``nll`` of a list of points at once.
    """
    prior = np.zeros(0) if prior is None else np.asarray(prior, dtype=float)
    new = eparams[prior.size:]
    bounds = _free_bounds(new)
    n = n_points or (41 if len(new) == 1 else 7)
    axes = [np.linspace(lo, hi, n) for lo, hi in bounds]
    mesh = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([m.ravel() for m in mesh], axis=1)
    prior_free = _to_free(prior, eparams[:prior.size]) if prior.size else prior
    us = [np.concatenate([ub, prior_free, p])[free_idx] for p in pts]
    vals = nll_many(us) if nll_many is not None else [nll(u) for u in us]
    order = np.argsort(vals)[:keep]
    return [np.concatenate([prior_free, pts[i]]) for i in order]


def fit(
    comp: Component,
    mechanism: str | None = None,
    mask: np.ndarray | None = None,
    start: np.ndarray | None = None,
    fixed: dict[int, float] | None = None,
    start_ext: np.ndarray | None = None,
    dense: bool = False,
) -> Fit:
    """Maximum-likelihood fit of the base model (``mechanism=None``) or an extension.

    Parameters
    ----------
    comp : Component
    mechanism : str or None
    mask : ndarray of bool, shape (n_units,), optional
        Units the likelihood sums over (training units of a held-out check).
    start : ndarray, optional
        Start of the base parameters (natural scale).
    fixed : dict, optional
        Extension parameter index -> value held fixed (profile likelihood).
    start_ext : ndarray, optional
        Start of the leading extension parameters (natural scale): a combined mechanism
        ``"m1 + m2"`` refitted from the fit of ``m1`` (forward selection); the grid search
        then runs over the new parameters only.
    dense : bool
        A denser grid and local fits from its five best points (a fit that did not move).
    """
    bparams = comp.base_parameters
    eparams = resolve(mechanism).parameters if mechanism else ()
    fixed = fixed or {}
    allp = bparams + eparams
    m = np.ones(comp.n_units, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    m_sum = None if m.all() else m  # the likelihood's mask, None for every unit
    b0 = comp.base_start() if start is None else np.asarray(start, dtype=float)
    nb = len(bparams)
    free_idx = [i for i in range(len(allp)) if (i - nb) not in fixed]
    bounds_all = _free_bounds(allp)
    # the free -> natural map of _from_free, vectorised (np.exp of an array equals np.exp of
    # each element: the same bits), and the fixed parameters' free values computed once
    log_idx = np.flatnonzero([_is_log(p) for p in allp])
    fixed_idx = np.array([nb + j for j in fixed], dtype=int)
    fixed_u = np.array([_to_free(np.array([val]), (eparams[j],))[0]
                        for j, val in fixed.items()])
    free_arr = np.array(free_idx, dtype=np.intp)

    def natural(u_free: np.ndarray) -> np.ndarray:
        """All parameters (natural scale) at the free point ``u_free``."""
        if fixed:
            x = np.empty(len(allp))
            x[free_arr] = u_free
            x[fixed_idx] = fixed_u
        else:  # every parameter free: x[free_idx] = u_free is a copy
            x = np.array(u_free, dtype=float)
        if log_idx.size:
            x[log_idx] = np.exp(x[log_idx])
        return x

    def unpack(u_free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = natural(u_free)
        return x[:nb], x[nb:]

    last: list = [None, 0.0]  # the last point nll evaluated and its value

    def nll(u_free: np.ndarray) -> float:
        b, e = unpack(u_free)
        val = _nll_value(loglik(comp, b, e, mechanism), m_sum)
        last[0], last[1] = u_free.tobytes(), val
        return val

    def nll_many(us: list[np.ndarray]) -> list[float]:
        return [_nll_value(ll, m_sum) for ll in _loglik_many(comp, [unpack(u) for u in us],
                                                          mechanism)]

    grad_of = getattr(comp, "loglik_grad", None)
    log_set = set(log_idx.tolist())
    log_free = np.array([i in log_set for i in free_idx], dtype=bool)  # np.isin, without
    # its cost (80 us a fit)
    #: the gradient at the first start, from the check of ``use_jac`` below: SLSQP's first
    #: gradient is asked for at that point (a pure component's is the same array again)
    first_grad: list = [None]
    lower_free = np.array([bounds_all[i][0] for i in free_idx])
    upper_free = np.array([bounds_all[i][1] for i in free_idx])

    def jac(u_free: np.ndarray) -> np.ndarray:
        """Gradient of ``nll`` in the free parameters: the component's analytic derivatives
        (natural scale, chain rule ``d/du = x d/dx`` on log-scaled parameters), forward
        differences where it gives none (NaN), as SLSQP's own."""
        u_free = np.asarray(u_free, dtype=float)
        x = natural(u_free)
        kept, first_grad[0] = first_grad[0], None
        if kept is not None and kept[0] == u_free.tobytes():
            grad = kept[1]
        else:
            grad = np.asarray(grad_of(x[:nb], x[nb:], mechanism))
        # every unit: the array as its mask copy would be (C order), without the copy
        g = -(grad if m_sum is None and grad.flags.c_contiguous else grad[m]).sum(axis=0)
        g = g[free_arr]
        x = x[free_arr]
        g = np.where(log_free, g * x, g)
        missing = np.flatnonzero(~np.isfinite(g))
        if missing.size:
            f0 = last[1] if last[0] == u_free.tobytes() else nll(u_free)
            for i in missing:
                g[i] = _forward_difference(nll, u_free, f0, i, lower_free[i], upper_free[i])
        return g

    if not free_idx:
        b, e = unpack(np.zeros(0))
        return Fit(mechanism, b, e, -nll(np.zeros(0)), 0, int(m.sum()))
    ustarts = []
    ub = _to_free(b0, bparams)
    prior = None
    if start_ext is not None and len(start_ext) and eparams:
        prior = np.clip(np.asarray(start_ext, dtype=float)[:len(eparams)],
                        [p.lower for p in eparams[:len(start_ext)]],
                        [p.upper for p in eparams[:len(start_ext)]])
    starts = _ext_starts(eparams) if eparams else [np.zeros(0)]
    if prior is not None:
        prior_free = _to_free(prior, eparams[:prior.size])
        starts = [np.concatenate([prior_free, s[prior.size:]]) for s in starts]
    n_new = len(eparams) - (0 if prior is None else prior.size)
    if n_new > 0:
        grid = _grid_start(nll, ub, eparams, free_idx, nb, fixed, prior,
                           n_points=(81 if n_new == 1 else 13) if dense else None,
                           keep=5 if dense else 1, nll_many=nll_many)
        parts = split(mechanism)
        # a covariate-family member is one smooth parameter: the null and the grid's best
        # point suffice (the quarter-range starts cost a local fit each)
        rest = [] if parts and is_covariate(parts[-1]) and not dense else starts[1:]
        starts = starts[:1] + grid + rest
    for es in starts:
        u = np.concatenate([ub, es])
        ustarts.append(u[free_idx])
    bnds = [bounds_all[i] for i in free_idx]
    best = None
    unique = []
    for u0 in ustarts:  # the same start twice is the same local fit
        if not any(np.array_equal(u0, v) for v in unique):
            unique.append(u0)
    # analytic derivatives where the component has them for this mechanism (else None:
    # SLSQP's forward differences)
    g0 = None if grad_of is None else grad_of(*unpack(unique[0]), mechanism)
    use_jac = g0 is not None
    if use_jac and getattr(comp, "pure_loglik", True):
        first_grad[0] = (np.asarray(unique[0], dtype=float).tobytes(), np.asarray(g0))
    for u0 in unique:
        u0 = np.clip(u0, [b[0] for b in bnds], [b[1] for b in bnds])
        # SLSQP: L-BFGS-B stalled on the first line search of badly scaled problems; with
        # the component's gradient through scipy's SLSQP step directly (minimize's bits)
        if use_jac:
            x, f = minimize_slsqp(nll, jac, u0, bnds, ftol=1e-10, maxiter=300)
        else:
            res = optimize.minimize(nll, u0, method="SLSQP", bounds=bnds,
                                    options={"ftol": 1e-10, "maxiter": 300})
            x, f = res.x, res.fun
        if best is None or f < best[1]:
            best = (x, f)
    b, e = unpack(best[0])
    k = len(free_idx) + getattr(comp, "n_nuisance", 0)
    return Fit(mechanism, b, e, -float(best[1]), k, int(m.sum()))


def _nll_value(ll: np.ndarray, mask: np.ndarray | None) -> float:
    """``-sum(ll[mask])`` (``mask`` None: every unit), 1e300 where it is not finite.

    The same sum of the same values whichever way it is written: ``ll[mask]`` with every
    unit in the mask is a copy of ``ll``, which the method sums as ``np.sum`` does."""
    ll = np.asarray(ll)
    val = -float(ll.sum() if mask is None else ll[mask].sum())
    return val if math.isfinite(val) else 1e300


def _forward_difference(f, u: np.ndarray, f0: float, i: int, lower: float, upper: float
                        ) -> float:
    """``(f(u + h e_i) - f0) / h``, the step of scipy's 2-point scheme
    (``h = sqrt(eps) max(1, |u_i|)``, made exact in floating point), backwards where the
    forward step would leave ``[lower, upper]``."""
    h = np.sqrt(np.finfo(float).eps) * max(1.0, abs(float(u[i])))
    if u[i] + h > upper and u[i] - h >= lower:
        h = -h
    v = u.copy()
    v[i] = u[i] + h
    h = v[i] - u[i]
    return (f(v) - f0) / h


def quick_gain(comp: Component, current: Fit, mechanism: str, n_points: int = 8) -> float:
    """A cheap lower bound of a one-parameter candidate's likelihood-ratio gain on top of the
    ``current`` fit: its parameter (null 0) on a grid geometric in ``|k|`` from 1e-3 of its
    range to the range on either side (``2 n_points`` values), everything else held at the
    current fit. Used to screen the covariate family (the bootstrap screens each replicate
    the same way, so the calibration stays that of the whole procedure)."""
    (p,) = resolve(mechanism).parameters
    combined = combine(current.mechanism, mechanism)
    l0 = float(np.sum(loglik(comp, current.base, current.ext, current.mechanism)))
    best = l0
    steps = np.geomspace(1e-3, 1.0, n_points)
    grid = np.concatenate([p.null + steps * (p.upper - p.null), p.null - steps * (p.null -
                                                                                 p.lower)])
    for k in grid:
        ll = float(np.sum(loglik(comp, current.base, np.append(current.ext, k), combined)))
        if np.isfinite(ll):
            best = max(best, ll)
    return 2.0 * (best - l0)


def score(base_fit: Fit, ext_fit: Fit) -> tuple[float, float]:
    """Likelihood-ratio gain ``G`` and score ``T = -log p`` (nominal chi-square p-value)."""
    g = max(0.0, 2.0 * (ext_fit.loglik - base_fit.loglik))
    df = max(ext_fit.n_parameters - base_fit.n_parameters, 1)
    t = -chi2_logsf(g, df) + 0.0  # + 0.0: no -0.0 at G = 0
    return g, t if np.isfinite(t) else g / 2.0  # -log p ~ G/2 in the far tail


def _folds(n_units: int, rng: np.random.Generator, k: int = 5) -> list[np.ndarray]:
    k = min(k, n_units)
    order = rng.permutation(n_units)
    return [order[i::k] for i in range(k)]


def held_out_gain(
    comp: Component, mechanism: str, rng: np.random.Generator, k: int = 5,
    base_fit: Fit | None = None, base_mechanism: str | None = None,
) -> float:
    """K-fold held-out log-likelihood gain of ``mechanism`` over the base, whole units out.

    Each fold fits base and extension on the other units and adds
    ``l_ext(held out) - l_base(held out)``.  Positive: the mechanism predicts unseen tests
    better than the base model.
    """
    if comp.n_units < 2:
        return float("nan")
    start = None if base_fit is None else base_fit.base
    start_ext = None if base_fit is None or base_mechanism is None else base_fit.ext
    total = 0.0
    for test in _folds(comp.n_units, rng, k):
        train = np.ones(comp.n_units, dtype=bool)
        train[test] = False
        f0 = fit(comp, base_mechanism, train, start, start_ext=start_ext)
        f1 = fit(comp, mechanism, train, f0.base, start_ext=f0.ext)
        l0 = loglik(comp, f0.base, f0.ext, base_mechanism)[test].sum()
        l1 = loglik(comp, f1.base, f1.ext, mechanism)[test].sum()
        total += float(l1 - l0)
    return total


def bootstrap_max_score(
    components: list[Component],
    base_fits: list[Fit],
    rng: np.random.Generator,
    n_boot: int = 39,
    candidates_of=None,
) -> np.ndarray:
    """Parametric bootstrap of ``max_m T_m`` over all applicable candidates.

    Each replicate draws new data of the same design from every fitted model (the base, or
    the base with the mechanisms selected so far), refits it and every candidate on top of
    it, and keeps the largest score. ``candidates_of(comp, fit)`` lists a component's
    candidates on top of its fit (default: every applicable one).

    Returns
    -------
    ndarray, shape (n_boot,)
    """
    out = np.zeros(n_boot)
    for r in range(n_boot):
        best = 0.0
        for comp, bf in zip(components, base_fits, strict=True):
            if bf.mechanism is None:
                sim = comp.simulate(bf.base, rng)
            else:
                sim = comp.simulate(bf.base, rng, bf.ext, bf.mechanism)
            f0 = fit(sim, bf.mechanism, start=bf.base, start_ext=bf.ext)
            mechs = (candidates_of(sim, f0) if candidates_of is not None else
                     [m for m, reason in sim.candidates().items() if reason is None])
            for mech in mechs:
                combined = mech if bf.mechanism is None else f"{bf.mechanism} + {mech}"
                f1 = fit(sim, combined, start=f0.base, start_ext=f0.ext)
                best = max(best, score(f0, f1)[1])
        out[r] = best
    return out


def profile_interval(
    comp: Component, best: Fit, index: int, level: float = 0.95
) -> tuple[float, float]:
    """Profile-likelihood interval of extension parameter ``index`` of ``best``.

    The bounds are where ``2 (l_max - l_profile)`` reaches the chi-square(1) quantile; a
    side that does not reach it within the parameter's bounds reports that bound.
    """
    mech = best.mechanism
    p = resolve(mech).parameters[index]
    crit = chi2_ppf(level, 1) / 2.0
    x_hat = float(best.ext[index])

    def drop(v: float) -> float:
        f = fit(comp, mech, start=best.base, fixed={index: v}, start_ext=best.ext)
        return best.loglik - f.loglik - crit

    def side(limit: float) -> float:
        fwd = (lambda t: np.exp(t)) if _is_log(p) else (lambda t: t)
        inv = (lambda v: np.log(v)) if _is_log(p) else (lambda v: v)
        a, b = inv(x_hat), inv(limit)
        if a == b or drop(fwd(b)) < 0:
            return float(limit)
        # coarse scan then brentq between the last inside and first outside point
        grid = np.linspace(a, b, 6)[1:]
        prev = a
        for g in grid:
            if drop(fwd(g)) >= 0:
                return float(fwd(optimize.brentq(lambda t: drop(fwd(t)), prev, g, xtol=1e-4
                                                 * max(abs(b - a), 1e-12))))
            prev = g
        return float(limit)

    return side(p.lower), side(p.upper)


def unit_bootstrap_interval(
    comp, best: Fit, rng: np.random.Generator, n_boot: int = 40, level: float = 0.95
) -> list[tuple[float, float]]:
    """Percentile intervals of the extension parameters, resampling whole units.

    For components whose within-unit likelihood is sharper than the model deserves (many
    correlated samples per force-displacement curve, measured diameters rounded), the spread
    between units is the honest measure.  ``comp.subset(indices)`` gives the resampled
    component.
    """
    draws = []
    for _ in range(n_boot):
        idx = rng.integers(comp.n_units, size=comp.n_units)
        sub = comp.subset(idx)
        draws.append(fit(sub, best.mechanism, start=best.base).ext)
    d = np.array(draws)
    q = (1 - level) / 2
    return [(float(np.quantile(d[:, j], q)), float(np.quantile(d[:, j], 1 - q)))
            for j in range(d.shape[1])]
