"""Diagnosis component of single-particle force-displacement curves (``curves.csv``).

Base model, Region B of Fig 3 (contact to primary break): the Hertz law of a sphere between
two platens (paper Eqs 8-9, :func:`multiscale.curves.hertz_force`),
``F = F0 + 4/3 E* sqrt(R) alpha^1.5`` with ``alpha = (delta - delta0)_+ / 2`` per contact.
Per curve the modulus ``E`` is profiled out (least squares), the noise variance too, so each
curve contributes the Gaussian profile log-likelihood ``-n/2 (log(2 pi RSS/n) + 1)``; the
break comes from :func:`multiscale.curves.analyse_curve` (its Hertz fit), the load-cell
offset ``F0`` from the mean of Region A before that fit's contact, and the contact point
``delta0`` is profiled per curve together with ``E`` under each model scored.  Units are
curves (whole curves are held out).

Extension ``elastoplastic_contact`` (Thornton 1997): above the yield pressure ``p_y`` the
contact deforms plastically,

    a_y = pi p_y R / (2 E*),  alpha_y = a_y^2 / R,  F_y = 4/3 E* sqrt(R) alpha_y^1.5,
    F = F_y + pi p_y R (alpha - alpha_y)            for alpha > alpha_y,

softer than Hertz after ``alpha_y``; ``p_y -> inf`` is Hertz.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from multiscale.curves import analyse_curve, effective_modulus
from multiscale.diagnose._curves_kernel import _fit_contact_rows
from multiscale.diagnose.locate import Comparison, trend_comparison, unit_mean_comparison
from multiscale.errors import MultiscaleError, RecordingError

__all__ = ["CurvesComponent", "contact_force"]

_MAX_SAMPLES = 60
_PRE_CONTACT = 8
#: the profiled contact point stays within this fraction of the contact-to-break span of
#: the Hertz analysis' point
_CONTACT_RANGE = 0.2


def contact_force(delta, diameter, e_star, yield_pressure=np.inf):
    """Force (N) of a sphere between two platens, Hertz or Thornton elastic-plastic.

    Parameters
    ----------
    delta : ndarray
        Platen displacement after contact (m), negative values give 0.
    diameter : float
        Sphere diameter (m).
    e_star : float
        Effective modulus of a particle-platen contact (Pa), paper Eq 9.
    yield_pressure : float
        Contact yield pressure ``p_y`` (Pa); ``inf``: Hertz.
    """
    r = diameter / 2.0
    alpha = np.clip(np.asarray(delta, dtype=float), 0.0, None) / 2.0
    coef = 4.0 / 3.0 * e_star * np.sqrt(r)
    f = coef * alpha**1.5
    if np.isfinite(yield_pressure):
        alpha_y = (np.pi * yield_pressure / (2.0 * e_star)) ** 2 * r
        f_y = coef * alpha_y**1.5
        f = np.where(alpha <= alpha_y, f, f_y + np.pi * yield_pressure * r * (alpha - alpha_y))
    return f


def _yield_point(k, r, yield_pressure) -> tuple[float, float]:
    """``(alpha_y, F_y)`` of a Thornton contact of modulus ``k`` and radius ``r`` (scalars).

    Computed with scalar arithmetic, as :func:`contact_force` does for one curve: numpy's
    vectorised ``**`` can round differently from the scalar one in the last bit.
    """
    alpha_y = (np.pi * yield_pressure / (2.0 * k)) ** 2 * r
    return alpha_y, 4.0 / 3.0 * k * np.sqrt(r) * alpha_y**1.5


def _batch_force(delta, diameter, log_k, yield_pressure):
    """:func:`contact_force` of a batch of curves, each bit for bit as for it alone.

    ``delta`` (c, n) displacements after contact of ``c`` curves of ``n`` samples each;
    ``diameter``, ``log_k`` (c,) per curve (``E* = exp(log_k)``); ``yield_pressure`` one
    value, or one finite value per curve (c,). Returns ``alpha`` (c, n),
    ``f`` (c, n), ``k``, ``r`` (c, 1) and the yield point ``(alpha_y, F_y)`` (c, 1) or None.
    """
    k = np.exp(log_k)[:, None]
    r = (diameter / 2.0)[:, None]
    alpha = np.clip(delta, 0.0, None) / 2.0
    f = 4.0 / 3.0 * k * np.sqrt(r) * alpha**1.5
    if np.ndim(yield_pressure) == 0 and not np.isfinite(yield_pressure):
        return alpha, f, k, r, None
    p_y = _per_curve(yield_pressure)
    ay, fy = np.array([_yield_point(kk, rr, pp) for kk, rr, pp in zip(
        k[:, 0], r[:, 0], np.broadcast_to(yield_pressure, k.shape[:1]), strict=True)]).T
    ay, fy = ay[:, None], fy[:, None]
    f = np.where(alpha <= ay, f, fy + np.pi * p_y * r * (alpha - ay))
    return alpha, f, k, r, (ay, fy)


def _per_curve(yield_pressure):
    """A yield pressure as it multiplies per-curve columns (c, 1): a scalar as it is, one
    value per curve (c,) as a column (the same products, element by element)."""
    return yield_pressure if np.ndim(yield_pressure) == 0 else \
        np.asarray(yield_pressure, dtype=float)[:, None]


def _elastic_below(delta, diameter, log_k) -> np.ndarray:
    """Per curve, the yield pressure below which some sample of ``delta`` (c, n) would be
    plastic at modulus ``exp(log_k)`` (c,): ``alpha <= alpha_y`` everywhere above it, where
    ``alpha_y = (pi p_y / (2 E*))^2 R`` (:func:`contact_force`). Shape (c,)."""
    alpha = np.clip(delta.max(axis=1), 0.0, None) / 2.0
    return 2.0 * np.exp(log_k) / np.pi * np.sqrt(alpha / (diameter / 2.0))


def _fit_contact(delta, force, diameter, log_k, yield_pressure, reach, max_iter=60,
                 track: bool = False):
    """Least-squares ``(shift, log E*)`` of ``force ~ F(delta - shift)``, |shift| <= reach,
    of a batch of curves of equal length (``yield_pressure`` one value or one per curve).

    Levenberg-Marquardt with the analytic Jacobian, each curve on its own (its own damping,
    acceptance and stop), compiled (:mod:`multiscale.diagnose._curves_kernel`, which has the
    iteration). ``delta``, ``force`` (c, n); ``diameter``, ``log_k``, ``reach`` (c,).
    Returns ``(shift, log E*)``, each shape (c,), and with ``track`` the largest
    :func:`_elastic_below` over every point the fit evaluated, per curve (else None): a
    Thornton fit with a yield pressure above it evaluates the same elastic forces at every
    step, so it takes the same steps to the same result, bit for bit.
    """
    n_c = delta.shape[0]
    shift, log_e, bound = np.empty(n_c), np.empty(n_c), np.empty(n_c)
    _fit_contact_rows(np.ascontiguousarray(delta, dtype=float),
                      np.ascontiguousarray(force, dtype=float),
                      np.ascontiguousarray(diameter, dtype=float),
                      np.ascontiguousarray(log_k, dtype=float),
                      # a copy: a read-only view (broadcast_to of an array of n_c values)
                      # would compile a second specialisation (~1 s on the first run)
                      np.array(np.broadcast_to(np.asarray(yield_pressure, dtype=float),
                                               (n_c,))),
                      np.ascontiguousarray(reach, dtype=float), int(max_iter), bool(track),
                      shift, log_e, bound)
    return shift, log_e, bound if track else None


class CurvesComponent:
    """Region-B contact model of force-displacement curves; units are curves."""

    kind = "curves"
    n_nuisance = 0
    base_parameters = ()
    #: intervals by resampling whole curves: with the contact point profiled the estimate is
    #: unbiased, but the rounded diameters (0.01 mm) scatter p_y between curves more than
    #: the within-curve likelihood of ~60 samples says; the spread between curves measures it
    interval_method = "unit_bootstrap"

    def __init__(self, curves: list[dict], poisson: float = 0.252, wall_modulus: float = 200e9,
                 wall_poisson: float = 0.3, source: str = "curves"):
        """``curves``: dicts with ``displacement``, ``force``, ``diameter`` (SI) per curve;
        ``source`` names the recording in a refusal."""
        self.poisson, self.wall_modulus, self.wall_poisson = poisson, wall_modulus, wall_poisson
        self.curves = []
        for c in curves:
            x, f, d = np.asarray(c["displacement"]), np.asarray(c["force"]), float(c["diameter"])
            try:
                res = analyse_curve(x, f, d, poisson, wall_modulus, wall_poisson)
            except MultiscaleError as err:
                raise RecordingError(source, None, f"curve {str(c.get('id', '?'))!r}: "
                                     f"{err}") from err
            if res.break_index is None or not np.isfinite(res.E):
                continue
            lo = max(0, res.contact_index - _PRE_CONTACT)
            idx = np.arange(lo, res.break_index)
            if idx.size > _MAX_SAMPLES:
                idx = idx[np.linspace(0, idx.size - 1, _MAX_SAMPLES).astype(int)]
            # load-cell offset from Region A (well before the Hertz contact), not from the
            # Hertz fit: fitting Hertz to a yielding curve shifts its F0 by ~0.4 N, which
            # biased p_y by ~0.04 %
            offset = float(np.mean(f[: max(res.contact_index - _PRE_CONTACT, 2)]))
            self.curves.append({
                "x": x[idx], "f": f[idx] - offset, "d": d, "x0": res.contact_displacement,
                "E": res.E, "x_break": res.break_displacement, "id": c.get("id"),
                "region_a": f[: max(res.contact_index - _PRE_CONTACT, 2)] - res.force_offset,
            })
        self.n_units = len(self.curves)
        self.diameter = np.array([c["d"] for c in self.curves])

    @classmethod
    def from_dataset(cls, ds: xr.Dataset, setup: dict | None = None) -> CurvesComponent:
        """From :func:`multiscale.recordings.read_curves` output (diameter needed)."""
        setup = setup or {}
        ids = ds["particle_id"].values
        d = ds["diameter"].values if "diameter" in ds else np.full(ids.size, np.nan)
        curves = []
        for pid in ids[np.sort(np.unique(ids, return_index=True)[1])]:
            sel = ids == pid
            curves.append({"displacement": ds["displacement"].values[sel],
                           "force": ds["force"].values[sel], "diameter": d[sel][0], "id": pid})
        return cls(curves, poisson=float(setup.get("poisson", 0.252)),
                   source=str(ds.attrs.get("source_file", "curves")))

    def base_start(self) -> np.ndarray:
        return np.zeros(0)

    def subset(self, indices) -> CurvesComponent:
        """The component on the curves ``indices`` (repeats allowed: bootstrap)."""
        sub = object.__new__(CurvesComponent)
        sub.__dict__.update(self.__dict__)
        sub.curves = [self.curves[i] for i in indices]
        sub.n_units = len(sub.curves)
        sub.diameter = self.diameter[np.asarray(indices)]
        return sub

    def candidates(self) -> dict[str, str | None]:
        ok = self.n_units >= 2
        return {"elastoplastic_contact": None if ok else
                "fewer than two curves with a break and a diameter"}

    def _batches(self) -> list[dict]:
        """The curves grouped by sample count for :func:`_fit_contact`: per group the curve
        indices ``idx``, samples ``x`` (c, n), displacements after the Hertz contact
        ``delta`` (c, n), forces ``f`` (c, n), diameters ``d``, the Hertz contact points
        ``x0``, log E* of the Hertz analysis ``log_k`` and the contact point's ``reach``
        (c,). Rebuilt when ``curves`` is another list (a simulation or a subset copies the
        attributes), and with it the fits kept."""
        source = (self.curves, len(self.curves))
        kept = getattr(self, "_batch_source", (None, 0))
        if kept[0] is not source[0] or kept[1] != source[1]:
            groups: dict[int, list[int]] = {}
            for i, c in enumerate(self.curves):
                groups.setdefault(c["x"].size, []).append(i)
            out = []
            for idx in groups.values():
                cs = [self.curves[i] for i in idx]
                e_star = [effective_modulus(c["E"], self.poisson, self.wall_modulus,
                                            self.wall_poisson) for c in cs]
                out.append({
                    "idx": np.array(idx), "x": np.stack([c["x"] for c in cs]),
                    "delta": np.stack([c["x"] - c["x0"] for c in cs]),
                    "f": np.stack([c["f"] for c in cs]), "d": np.array([c["d"] for c in cs]),
                    "x0": np.array([c["x0"] for c in cs]), "log_k": np.log(e_star),
                    "reach": np.array([_CONTACT_RANGE * max(c["x_break"] - c["x0"], 1e-9)
                                       for c in cs])})
            self._batch_out = out
            self._batch_fits = {}
            self._hertz = None
            self._batch_source = source
        return self._batch_out

    def _fit_batch(self, b: dict, p_y: float, track: bool = False):
        """Contact point, modulus and residuals of the curves of one batch (``_batches``)
        at yield pressure ``p_y``: ``x0``, ``e`` (c,), residuals (c, n), the elastic bound
        of :func:`_fit_contact` (with ``track``)."""
        shift, log_k, bound = _fit_contact(b["delta"], b["f"], b["d"], b["log_k"], p_y,
                                           b["reach"], track=track)
        x0 = b["x0"] + shift
        alpha_x = b["x"] - x0[:, None]
        resid = _batch_force(alpha_x, b["d"], log_k, p_y)[1] - b["f"]
        if track:  # the residuals' own displacements, as computed here
            bound = np.maximum(bound, _elastic_below(alpha_x, b["d"], log_k))
        e = np.empty(x0.size)
        for j, k in enumerate(np.exp(log_k)):
            # invert paper Eq 9 for the particle modulus
            inv = 1.0 / k - (1.0 - self.wall_poisson**2) / self.wall_modulus
            e[j] = (1.0 - self.poisson**2) / inv if inv > 0 else np.inf
        return x0, e, resid, bound

    def _fit_curves(self, p_y: float) -> list[tuple[float, float, np.ndarray]]:
        """Profile the contact point ``delta0`` and ``E`` of every curve (least squares).

        The contact point is profiled per curve under the model being scored (started at the
        Hertz analysis' point): held at the Hertz point it biased ``p_y`` by ~1 % (the Hertz
        fit of a Thornton curve puts the contact late) while the likelihood of many samples
        per curve claims a few 0.1 %.  Levenberg-Marquardt in ``(delta0, log E*)`` with the
        analytic Jacobian (:func:`_fit_contact`, compiled), curves of equal length stacked (each
        fitted as it would be alone, bit for bit).  Returns ``(delta0, E, residuals)`` per
        curve, in order; residuals = model - recorded (N).

        Shortcut: the Hertz fit of each curve is kept with the yield pressure below which
        any point it evaluated would have yielded; a curve whose ``p_y`` lies above that
        (with a 1e-9 margin for rounding) gets the Hertz result, which the Thornton fit
        reproduces step for step. The last ``p_y``'s result is kept too.
        """
        self._batches()
        if p_y in self._batch_fits:
            return self._batch_fits[p_y]
        out = self._fit_curves_many([p_y])[0]
        self._batch_fits = {p_y: out}
        return out

    def _fit_curves_many(self, p_ys) -> list[list[tuple[float, float, np.ndarray]]]:
        """:meth:`_fit_curves` at each yield pressure of ``p_ys``, the curves of every
        pressure that need a Thornton fit stacked into one batch (each fitted as alone)."""
        batches = self._batches()
        if self._hertz is None:
            self._hertz = [self._fit_batch(b, np.inf, track=True) for b in batches]
        outs: list = [[None] * self.n_units for _ in p_ys]
        for b, hertz in zip(batches, self._hertz, strict=True):
            x0_h, e_h, resid_h, bound = hertz
            runs = [np.flatnonzero(~(p_y > bound * (1.0 + 1e-9))) if np.isfinite(p_y)
                    else np.zeros(0, dtype=int) for p_y in p_ys]
            rows = np.concatenate(runs)
            if rows.size:
                sub = {k: v[rows] for k, v in b.items()}
                x0_t, e_t, resid_t, _ = self._fit_batch(sub, np.concatenate(
                    [np.full(run.size, p_y) for run, p_y in zip(runs, p_ys, strict=True)]))
            start = 0
            for out, run in zip(outs, runs, strict=True):
                x0, e, resid = x0_h, e_h, resid_h
                if run.size:
                    x0, e, resid = x0.copy(), e.copy(), resid.copy()
                    part = slice(start, start + run.size)
                    x0[run], e[run], resid[run] = x0_t[part], e_t[part], resid_t[part]
                    start += run.size
                for j, i in enumerate(b["idx"]):
                    out[i] = (float(x0[j]), float(e[j]), resid[j])
        return outs

    @staticmethod
    def _profile_loglik(fits) -> np.ndarray:
        """Gaussian profile log-likelihood ``-n/2 (log(2 pi RSS/n) + 1)`` of each curve."""
        out = np.empty(len(fits))
        for i, (_, _, r) in enumerate(fits):
            n = r.size
            out[i] = -0.5 * n * (np.log(2 * np.pi * max(np.mean(r**2), 1e-300)) + 1.0)
        return out

    def loglik(self, base, ext, mechanism) -> np.ndarray:
        p_y = float(ext[0]) if mechanism == "elastoplastic_contact" else np.inf
        return self._profile_loglik(self._fit_curves(p_y))

    def loglik_many(self, bases, exts, mechanism) -> np.ndarray:
        """:meth:`loglik` at many points at once (the same bits), shape (points, n_units)."""
        p_ys = [float(e[0]) if mechanism == "elastoplastic_contact" else np.inf
                for e in exts]
        self._batches()
        return np.array([self._profile_loglik(f) for f in self._fit_curves_many(p_ys)])

    def simulate(self, base, rng: np.random.Generator, ext=None, mechanism=None
                 ) -> CurvesComponent:
        """Same particles, Hertz (or, with ``elastoplastic_contact``, yielding) curves."""
        p_y = float(ext[0]) if mechanism == "elastoplastic_contact" else np.inf
        sim = object.__new__(CurvesComponent)
        sim.__dict__.update(self.__dict__)
        sim.curves = []
        for c, (x0, e, r) in zip(self.curves, self._fit_curves(p_y), strict=True):
            e_star = effective_modulus(e, self.poisson, self.wall_modulus, self.wall_poisson)
            sigma = np.sqrt(np.mean(r**2))
            f = contact_force(c["x"] - x0, c["d"], e_star, p_y) + rng.normal(0, sigma,
                                                                             c["x"].size)
            sim.curves.append({**c, "f": f})
        return sim

    def comparisons(self, base, ext, mechanism, rng) -> list[Comparison]:
        p_y = float(ext[0]) if mechanism == "elastoplastic_contact" else np.inf
        early, late, region_a = [], [], []
        for c, (x0, _, r) in zip(self.curves, self._fit_curves(p_y), strict=True):
            sigma = max(np.sqrt(np.mean(r**2)), 1e-12)
            # residual as recordings - model, standardized per curve
            z = -r / sigma
            pos = (c["x"] - x0) / max(c["x_break"] - x0, 1e-12)
            for sel, store in ((pos <= 0.5) & (pos > 0), early), ((pos > 0.5), late):
                store.append(z[sel].mean() * np.sqrt(max(sel.sum(), 1)) if sel.any() else np.nan)
            region_a.append(c["region_a"].mean() / max(c["region_a"].std(), 1e-12)
                            * np.sqrt(c["region_a"].size))
        out = []
        for vals, where in ((region_a, "Region A (before contact)"),
                            (early, "Region B (early loading)"),
                            (late, "Region B (late loading, before break)")):
            comp = unit_mean_comparison(np.array(vals), "curve_region", where, self.kind)
            if comp is not None:
                out.append(comp)
        c = trend_comparison(np.array(late), self.diameter * 1e3, "diameter", self.kind, "mm")
        if c is not None:
            out.append(c)
        return out

    def describe(self, base, ext, mechanism) -> dict:
        moduli = [e for _, e, _ in self._fit_curves(np.inf)]
        return {"model": "Hertz, two platens", "n_curves": self.n_units,
                "E_median_Pa": float(np.median(moduli)) if moduli else None}

    def figure(self, before, after) -> dict:
        """The first curve's Region B with the Hertz and the extended fit."""
        c = self.curves[0]
        p_y = float(after.ext[0]) if after is not None else np.inf

        def model(py):
            x0, e, _ = self._fit_curves(py)[0]
            e_star = effective_modulus(e, self.poisson, self.wall_modulus, self.wall_poisson)
            return contact_force(c["x"] - x0, c["d"], e_star, py)

        return {"x": c["x"] * 1e3, "observed": c["f"], "before": model(np.inf),
                "after": model(p_y) if after is not None else None,
                "xlabel": "displacement (mm)", "ylabel": "force (N)",
                "title": "curves: Region B, Hertz vs extended"}
