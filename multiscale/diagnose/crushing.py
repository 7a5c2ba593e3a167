"""Diagnosis component of single-particle crushing tests (``crushing.csv``).

Base model: a strength distribution of the paper's Table 1 (logistic Eq 3 by default) from
:mod:`multiscale.comminution.strength`, fitted by censored maximum likelihood: a broken
test contributes ``log p(F)``, a test stopped unbroken at ``F`` contributes ``log(1 - P(F))``.

Every crushing mechanism of the catalogue changes the force scale of test ``i`` by a factor
``s_i`` (so ``P_i(F) = P(F / s_i)``), except the non-breaking fraction, a mixture:

* ``size_effect``:   ``s_i = (d_i / d_ref)^k``, ``d_ref`` the median diameter
  (the size law of :mod:`multiscale.comminution.strength`);
* ``rate_effect``:   ``s_i = (v_i / v_ref)^r``, ``v_ref`` the median loading rate;
* ``fatigue``:       ``s_i = 1 - D_i``, ``D_i = 1 - exp(-beta n_i P_i / a)`` (``P_i``
  preload force, ``n_i`` preload cycles, 1 when only ``preload_N`` is recorded);
* ``non_breaking_fraction``: with probability ``phi`` a particle never breaks:
  broken tests ``log((1 - phi) p(F))``, unbroken ``log(phi + (1 - phi)(1 - P(F)))``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy import special

from multiscale.comminution.strength import fit_strength, make_strength
from multiscale.diagnose._crushing_kernel import _strength_rows
from multiscale.diagnose.covariates import Covariate, factor, family, is_covariate, parse, resolve
from multiscale.diagnose.covariates import split as split_mechanism
from multiscale.diagnose.locate import (
    Comparison,
    extreme_comparisons,
    pit_normal_scores,
    trend_comparison,
    uniform_bin_comparisons,
    unit_mean_comparison,
)
from multiscale.diagnose.mechanisms import Parameter
from multiscale.diagnose.pvalues import norm_cdf

__all__ = ["CrushingComponent"]

_RESERVED = {"diameter", "crushing_force", "broken", "particle_id"}


def _reduced_shape(inside: np.ndarray) -> np.ndarray:
    """The shape ``c = 1`` as scipy's ``argsreduce`` hands it to a distribution's formula:
    broadcast to the arguments' size when every argument lies in the support, else one
    element. numpy raises an array to a one-element exponent by its scalar-power path
    (``x ** -1.0`` is ``1 / x``) and to an array exponent by ``pow``: other last bits."""
    return np.ones(inside.size) if inside.all() else np.ones(1)


def _standard_logpdf_logsf(form: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``logpdf(t)``, ``logsf(t)`` of the standard (``a = b = 1``) log-logistic or Weibull
    form as scipy.stats computes them (``fisk(c=1)``, ``weibull_min(c=1)``; scipy 1.17), bit
    for bit, without importing :mod:`scipy.stats`; ``t`` any shape. One exception: the
    log-logistic survival is ``-log1p(t)``, exact to rounding, not scipy's
    ``log1p(-(1 + 1/t)^-1)``, which loses digits as ``t`` grows (3e-6 of the value at
    ``t = 1e12``) and is ``-inf`` from ``t = 1e16``: a test stopped unbroken at a force far
    above the scale would otherwise score an impossible event.

    Inside the open support ``(0, inf)`` these are the distributions' own ``_logpdf`` and
    ``_logsf``, what the public methods compute there (``(t - 0) / 1`` is ``t``, and they
    subtract ``log 1 = 0``), without their argument checks, which cost more than the
    evaluation: burr's density with ``d = 1`` for the log-logistic (``fisk``), the Weibull's
    own, on the same arrays (the density's ``apply_where`` broadcasts ``c`` and ``d`` to the
    arguments). At the ends the public methods' values: at ``t = 0`` both 0 (the density's
    ``t = 0`` branch gives ``log 1``), at ``t < 0`` ``-inf`` and 0, at ``inf`` both
    ``-inf``, nan at nan.
    """
    t = np.asarray(t, dtype=float)
    inside = (t > 0.0) & (t < np.inf)
    x = t[inside] if not inside.all() else t
    cd = np.ones(x.shape)
    if form == "logistic":
        logpdf = (np.log(cd) + np.log(cd) + special.xlogy(-cd - 1, x)
                  - special.xlog1py(cd + 1, x ** (-cd)))
        logsf = -np.log1p(x)
    else:
        power = pow(x, cd)  # x ** 1 is x by either path
        logpdf, logsf = np.log(cd) + special.xlogy(cd - 1, x) - power, -power
    if x is t:
        return logpdf, logsf
    out_pdf = np.where(t == 0.0, 0.0, -np.inf)
    out_sf = np.where(t <= 0.0, 0.0, -np.inf)
    nan = np.isnan(t)
    out_pdf[nan] = out_sf[nan] = np.nan
    out_pdf[inside], out_sf[inside] = logpdf, logsf
    return out_pdf, out_sf


def _standard_cdf(form: str, t: np.ndarray) -> np.ndarray:
    """``cdf(t)`` of the standard log-logistic or Weibull form as ``scipy.stats``'s
    ``fisk(c=1)`` / ``weibull_min(c=1)`` compute it: burr's ``(1 + t^-c)^-d`` (``d = 1``)
    or ``-expm1(-t^c)`` on the open support, 0 at ``t <= 0``, 1 at ``inf``, nan at nan."""
    t = np.asarray(t, dtype=float)
    out = np.where(t >= np.inf, 1.0, 0.0)
    out[np.isnan(t)] = np.nan
    inside = (t > 0.0) & (t < np.inf)
    x, c = t[inside], _reduced_shape(inside)
    out[inside] = (1 + x ** (-c)) ** (-1.0) if form == "logistic" else -special.expm1(-pow(x, c))
    return out


def _standard_ppf(form: str, q: np.ndarray) -> np.ndarray:
    """``ppf(q)`` of the standard log-logistic or Weibull form as ``scipy.stats``'s
    ``fisk(c=1)`` / ``weibull_min(c=1)`` compute it: burr's ``(q^(-1/d) - 1)^(-1/c)``
    (``d = 1``) or ``(-log1p(-q))^(1/c)`` inside ``(0, 1)``, 0 at ``q = 0``, ``inf`` at 1,
    nan elsewhere."""
    q = np.asarray(q, dtype=float)
    out = np.full(q.shape, np.nan)
    out[q == 0.0] = 0.0
    out[q == 1.0] = np.inf
    inside = (q > 0.0) & (q < 1.0)
    x, c = q[inside], _reduced_shape(inside)
    d = 1.0  # burr's d of fisk, a Python float as scipy passes it
    out[inside] = ((x ** (-1.0 / d) - 1) ** (-1.0 / c) if form == "logistic"
                   else pow(-special.log1p(-x), 1.0 / c))
    return out


class CrushingComponent:
    """Strength model of crushing tests; units are tests.

    Parameters
    ----------
    force, diameter : ndarray, shape (n,)
        Crushing (or, unbroken, maximum) force (N) and particle diameter (m).
    broken : ndarray of {0, 1}, shape (n,)
    covariates : dict[str, ndarray]
        Extra numeric columns, SI (``preload`` N, ``preload_cycles``, ``loading_rate`` m/s...).
    form : str
        Strength form of the base model.
    """

    kind = "crushing"
    n_nuisance = 0

    def __init__(self, force, diameter, broken, covariates=None, form: str = "logistic",
                 covariate_info: dict | None = None):
        self.force = np.asarray(force, dtype=float)
        self.diameter = np.asarray(diameter, dtype=float)
        self.broken = np.asarray(broken, dtype=bool)
        self.covariates = {k: np.asarray(v, dtype=float) for k, v in (covariates or {}).items()}
        self.covariate_info = dict(covariate_info or {})
        #: the covariates as the family of :mod:`multiscale.diagnose.covariates` sees them
        self.family_covariates = {k: Covariate(k, v, *self.covariate_info.get(k, ("1", k)))
                                  for k, v in self.covariates.items()}
        self.form = form
        self.n_units = self.force.size
        self.d_ref = float(np.median(self.diameter))
        rate = self.covariates.get("loading_rate")
        self.v_ref = float(np.nanmedian(rate)) if rate is not None else 1.0
        preload = self.covariates.get("preload")
        cycles = self.covariates.get("preload_cycles")
        p = np.zeros(self.n_units) if preload is None else np.nan_to_num(preload)
        n = np.ones(self.n_units) if cycles is None else np.nan_to_num(cycles)
        self._load = p * np.where(p > 0, n, 0.0)
        self.base_parameters = (
            # the scale's bounds follow the forces: rock cylinders break at 1e5-1e6 N
            Parameter("a", 1e-3, max(1e5, 1e3 * float(np.nanmax(self.force, initial=0.0))),
                      1.0, "N", "strength scale"),
            Parameter("b", 0.3, 200.0, 1.0, "1", "strength shape"),
        )
        self._start: np.ndarray | None = None

    @classmethod
    def from_dataset(cls, ds: xr.Dataset, form: str = "logistic") -> CrushingComponent:
        """From :func:`multiscale.recordings.read_crushing` output."""
        cov = {
            str(k): ds[k].values for k in ds.data_vars
            if k not in _RESERVED and ds[k].dims == ("test",) and ds[k].dtype.kind in "fiu"
        }
        info = {k: (ds[k].attrs.get("units", "1"), ds[k].attrs.get("file_column", k))
                for k in cov}
        return cls(ds["crushing_force"].values, ds["diameter"].values, ds["broken"].values,
                   cov, form, info)

    # ------------------------------------------------------------------ protocol
    def base_start(self) -> np.ndarray:
        if self._start is None:
            f = fit_strength(self.force, self.broken.astype(int), form=self.form, n_boot=0)
            self._start = np.array([f.params["a"], f.params["b"]])
        return self._start.copy()

    def candidates(self) -> dict[str, str | None]:
        out: dict[str, str | None] = {}
        out["size_effect"] = None if np.ptp(self.diameter) > 0 else "all diameters equal"
        out["fatigue"] = (
            None if np.any(self._load > 0) and np.any(self._load != self._load.max())
            else "no preload_N column with preloaded and other tests")
        out["non_breaking_fraction"] = (
            None if np.any(~self.broken) else "every test broke (no broken = 0 tests)")
        # any rate (and every other covariate) through the covariate family
        out.update(family(self.kind, self.family_covariates,
                          ("a", "b") if self.form != "lognormal" else ("a",)))
        return out

    def _parts(self, ext, mechanism):
        """``(part, its extension parameters)`` of a (combined) mechanism."""
        i = 0
        for part in split_mechanism(mechanism):
            n = resolve(part).n_parameters
            yield part, ext[i:i + n]
            i += n

    def _shape(self, b: float, ext, mechanism) -> np.ndarray | float:
        """Strength shape per test: ``b`` times the factors of family members on b."""
        out = b
        for part, e in self._parts(ext, mechanism):
            if is_covariate(part) and parse(part)[1] == "b":
                _, _, name, form = parse(part)
                out = out * factor(form, self.family_covariates[name], float(e[0]))
        return out

    def _per_test(self, b) -> np.ndarray:
        """A shape (one value, or one per test) as a C-ordered array of one per test."""
        return np.ascontiguousarray(np.broadcast_to(np.asarray(b, dtype=float),
                                                    (self.n_units,)))

    def _never_breaks(self, ext, mechanism) -> float | None:
        for part, e in self._parts(ext, mechanism):
            if part == "non_breaking_fraction":
                return float(e[0])
        return None

    def _scale(self, a: float, ext: np.ndarray, mechanism: str | None) -> np.ndarray:
        """Force-scale factor of each test: the product over the mechanism's parts."""
        s = np.ones(self.n_units)
        for part, e in self._parts(ext, mechanism):
            if part == "size_effect":
                s = s * (self.diameter / self.d_ref) ** e[0]
            elif part == "rate_effect":
                s = s * (self.covariates["loading_rate"] / self.v_ref) ** e[0]
            elif part == "fatigue":
                s = s * np.exp(-e[0] * self._load / a)
            elif is_covariate(part) and parse(part)[1] == "a":
                _, _, name, form = parse(part)
                s = s * factor(form, self.family_covariates[name], float(e[0]))
        return s

    def _logpdf_logsf(self, base, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``log p(y)``, ``log(1 - P(y))`` of the base distribution.

        For the logistic and Weibull forms ``P(F; a, b) = P((F/a)^b; 1, 1)``, so the
        standard distribution is frozen once and evaluated at ``t = (F/a)^b`` (freezing a
        scipy distribution per likelihood call costs more than the call itself).
        """
        a, b = float(base[0]), base[1]
        if self.form == "lognormal":
            dist = make_strength(self.form, a, b).scipy()
            return dist.logpdf(y), dist.logsf(y)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            log_ratio = np.log(y / a)
            t = np.exp(b * log_ratio)
            logpdf, logsf = _standard_logpdf_logsf(self.form, t)
            logpdf = logpdf + np.log(b) + (b - 1.0) * log_ratio - np.log(a)
            return logpdf, logsf

    def _unmixed(self, base, ext, mechanism) -> np.ndarray:
        """Log-likelihood of each test before a non-breaking fraction mixes in (compiled for
        the log-logistic and Weibull forms where every test lies inside the support:
        :mod:`multiscale.diagnose._crushing_kernel`)."""
        s = np.maximum(self._scale(float(base[0]), ext, mechanism), 1e-300)
        b = self._shape(float(base[1]), ext, mechanism)
        if self.form in ("logistic", "weibull"):
            out = np.empty(self.n_units)
            if _strength_rows(self.force, s, float(base[0]), self._per_test(b), self.broken,
                              self.form == "weibull", False, out, out, out):
                return out
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            y = self.force / s
            logpdf, logsf = self._logpdf_logsf((float(base[0]), b), y)
            return np.where(self.broken, logpdf - np.log(s), logsf)

    def loglik(self, base, ext, mechanism) -> np.ndarray:
        ll = self._unmixed(base, ext, mechanism)
        phi = self._never_breaks(ext, mechanism)
        if phi is not None:
            with np.errstate(divide="ignore"):
                ll = np.where(self.broken, np.log1p(-phi) + ll,
                              np.log(phi + (1.0 - phi) * np.exp(ll)))
        return ll

    def loglik_grad(self, base, ext, mechanism) -> np.ndarray | None:
        """Derivatives of :meth:`loglik` in ``(a, b, ext)``, shape (n, 2 + n_ext); NaN for a
        covariate exponent (no analytic derivative); None for the lognormal form and for
        fatigue (whose damage scales with ``1/a``).

        With ``t = (y/a)^b_i``, ``y = F/s_i``, ``L = ln p`` (broken) or ``ln(1 - P)``
        (unbroken) of the standard form (log-logistic: ``ln p = -2 ln(1 + t)``,
        ``ln(1 - P) = -ln(1 + t)``; Weibull: both ``-t``), a parameter acting on
        ``ln s_i`` or ``ln a`` changes the broken term by ``-b_i (1 + t L') d ln s`` and the
        unbroken one by ``-b_i t L' d ln s``; ``b`` (``b_i = b f_i``) by
        ``f_i (ln(y/a) (1 + t L') + 1/b_i)`` and ``f_i ln(y/a) t L'``; a non-breaking
        fraction ``phi`` mixes as in :meth:`loglik`.
        """
        parts = list(self._parts(ext, mechanism))
        if self.form not in ("logistic", "weibull") or any(p == "fatigue" for p, _ in parts):
            return None
        a, b0 = float(base[0]), float(base[1])
        s = np.maximum(self._scale(a, ext, mechanism), 1e-300)
        b = self._per_test(self._shape(b0, ext, mechanism))
        # per unit change of ln s (or ln a), and of b_i (compiled)
        d_log_s, d_b = np.empty(self.n_units), np.empty(self.n_units)
        _strength_rows(self.force, s, a, b, self.broken, self.form == "weibull", True, d_b,
                       d_log_s, d_b)
        cols = [d_log_s / a, d_b * b / b0]
        phi = self._never_breaks(ext, mechanism)
        for part, e in parts:
            if part == "size_effect":
                cols.append(d_log_s * np.log(self.diameter / self.d_ref))
            elif part == "rate_effect":
                cols.append(d_log_s * np.log(self.covariates["loading_rate"] / self.v_ref))
            elif part == "non_breaking_fraction":
                cols.append(None)  # filled below, from the mixture
            else:
                cols += [np.full(self.n_units, np.nan)] * len(e)
        if phi is not None:
            with np.errstate(over="ignore"):
                e_l = np.exp(self._unmixed(base, ext, mechanism))
            mix = phi + (1.0 - phi) * e_l
            # ln(phi + (1 - phi) e^l) of an unbroken test: d = (1 - phi) e^l dl / mix
            weight = np.where(self.broken, 1.0, (1.0 - phi) * e_l / mix)
            d_phi = np.where(self.broken, -1.0 / (1.0 - phi), (1.0 - e_l) / mix)
            cols = [d_phi if c is None else c * weight for c in cols]
        return np.stack(cols, axis=1)

    def cdf(self, base, ext, mechanism) -> np.ndarray:
        """Model probability of having broken by the recorded force, each test (shape (n,))."""
        y = self.force / self._scale(float(base[0]), ext, mechanism)
        u = self._cdf_at(float(base[0]), self._shape(float(base[1]), ext, mechanism), y)
        phi = self._never_breaks(ext, mechanism)
        return u if phi is None else (1.0 - phi) * u

    def _cdf_at(self, a: float, b, y):
        """P(y) of the base form with scale ``a`` and shape ``b`` (scalar or per test)."""
        if self.form == "lognormal":
            return make_strength(self.form, a, float(b)).cdf(y)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            return _standard_cdf(self.form, np.exp(b * np.log(y / a)))

    def simulate(self, base, rng: np.random.Generator, ext=None, mechanism=None
                 ) -> CrushingComponent:
        """Same tests (diameters, covariates, stop forces); strengths drawn from the base
        model, or from it extended by ``mechanism`` with parameters ``ext``."""
        ext = np.zeros(0) if ext is None else np.asarray(ext, dtype=float)
        a = float(base[0])
        if mechanism is None:
            strength = make_strength(self.form, a, float(base[1])).sample(rng, self.n_units)
            return self._simulated(base, strength)
        u = rng.random(self.n_units)
        scale = self._scale(a, ext, mechanism)
        if self.form == "lognormal":
            strength = make_strength(self.form, a, float(base[1])).ppf(u) * scale
        else:
            b = self._shape(float(base[1]), ext, mechanism)
            strength = a * scale * _standard_ppf(self.form, u) ** (1.0 / b)
        phi = self._never_breaks(ext, mechanism)
        if phi is not None:
            strength = np.where(rng.random(self.n_units) < phi, np.inf, strength)
        return self._simulated(base, strength)

    def _simulated(self, base, strength: np.ndarray) -> CrushingComponent:
        """The tests as they would have been recorded with these strengths."""
        breaks = np.isfinite(strength)  # inf: never breaks, stopped at its recorded force
        force = np.where(self.broken & breaks, strength, np.minimum(strength, self.force))
        broken = (self.broken & breaks) | (strength <= self.force)
        sim = CrushingComponent(force, self.diameter, broken.astype(int), self.covariates,
                                self.form, self.covariate_info)
        sim._start = np.asarray(base, dtype=float).copy()
        return sim

    def comparisons(self, base, ext, mechanism, rng) -> list[Comparison]:
        u = self.cdf(base, ext, mechanism)
        z = pit_normal_scores(u, ~self.broken, rng)
        pit = norm_cdf(z)
        dist = make_strength(self.form, float(base[0]), float(base[1]))
        edges = dist.ppf(np.linspace(0, 1, 6))
        labels = [f"F in [{lo:.3g}, {hi:.3g}] N" for lo, hi in zip(edges[:-1], edges[1:],
                                                                  strict=True)]
        out = uniform_bin_comparisons(pit, labels, "force_range", self.kind)
        # the tails of the strength form: the largest and smallest broken test
        out += extreme_comparisons(np.where(self.broken, u, np.nan), self.kind, self.force,
                                   "N")
        c = trend_comparison(z, self.diameter * 1e3, "diameter", self.kind, "mm")
        if c is not None:
            out.append(c)
        for name, values in self.covariates.items():
            c = trend_comparison(z, values, name, self.kind)
            if c is not None:
                out.append(c)
        if (~self.broken).sum() >= 2:
            c = unit_mean_comparison(z[~self.broken], "broken", "tests with broken = 0",
                                     self.kind, sd=1.0)
            if c is not None:
                out.append(c)
        return out

    def describe(self, base, ext, mechanism) -> dict:
        """Fitted base parameters in words for the report."""
        out = {"a_N": float(base[0]), "b": float(base[1]), "form": self.form,
               "n_tests": self.n_units, "n_unbroken": int((~self.broken).sum())}
        out["form_aic"] = self._form_aic()
        return out

    def _form_aic(self) -> dict:
        """AIC of the three strength forms of Table 1 on these tests (censored MLE): is the
        base form adequate, or does another describe the tails better?"""
        from multiscale.comminution.strength import compare_forms
        from multiscale.errors import MultiscaleError

        try:
            fits = compare_forms(self.force, self.broken.astype(int), n_boot=0)
        except MultiscaleError:
            return {}
        return {f.form: float(f.aic) for f in fits}

    def figure(self, before, after) -> dict:
        """Empirical P(F) with the base and extended model (pooled over the tests).

        ``before``/``after`` are :class:`multiscale.diagnose.fitting.Fit` (``after`` may be
        ``None``).
        """
        from multiscale.comminution.strength import empirical_probability

        x, p = empirical_probability(self.force, self.broken.astype(int))
        grid = np.asarray(x, dtype=float)

        def pooled(f):
            s = self._scale(float(f.base[0]), f.ext, f.mechanism)
            b = np.broadcast_to(self._shape(float(f.base[1]), f.ext, f.mechanism),
                                (self.n_units,))
            u = self._cdf_at(float(f.base[0]), b[None, :], grid[:, None] / s[None, :])
            u = u.mean(axis=1)
            phi = self._never_breaks(f.ext, f.mechanism)
            return u if phi is None else (1.0 - phi) * u

        return {"x": grid, "observed": np.asarray(p), "before": pooled(before),
                "after": None if after is None else pooled(after), "xlabel": "force (N)",
                "ylabel": "P(F)", "title": "crushing tests: strength distribution"}
