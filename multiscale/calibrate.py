"""Calibration: comminution functions fitted from single-particle recordings.

One function per recording kind turns a file into a report that prints as a table, converts
to the CLI's JSON object (keys are the paper's parameter names ``a``, ``b``, ``c``, ``E``, with
intervals as ``a_ci: [lo, hi]``) and to an xarray Dataset for archives;
:func:`calibrate_folder` fits every recording of a folder and prints ours beside the paper's
Tables 3-6 (:meth:`Calibration.table`).
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale import recordings
from multiscale.archive import write_dataset
from multiscale.comminution.breakage import BreakageFit, fit_breakage
from multiscale.comminution.strength import FORMS, StrengthFit, compare_forms, fit_strength
from multiscale.curves import analyse_curves
from multiscale.errors import MultiscaleError, RecordingError

__all__ = [
    "BreakageReport",
    "Calibration",
    "CurveReport",
    "StrengthReport",
    "calibrate_folder",
    "fit_breakage_file",
    "fit_curve_file",
    "fit_strength_file",
]


def _ci(interval) -> list[float] | None:
    return [float(interval[0]), float(interval[1])] if interval else None


def _fmt_ci(interval, fmt: str = "{:.3g}") -> str:
    return f"[{fmt.format(interval[0])}, {fmt.format(interval[1])}]" if interval else "-"


def _material(ds: xr.Dataset, path: os.PathLike | str) -> str | None:
    mat = ds.attrs.get("material")
    if mat:
        return str(mat).strip().lower().replace(" ", "_")
    setup = Path(path).parent / "recording.toml"
    return recordings.read_setup(setup).get("material") if setup.is_file() else None


@contextmanager
def _naming(path: str | os.PathLike):
    """A fault found after reading (a fit that the data cannot support) names the file too."""
    try:
        yield
    except RecordingError:
        raise
    except MultiscaleError as err:
        raise RecordingError(path, None, str(err)) from err


# ----------------------------------------------------------------------------- strength
@dataclass
class StrengthReport:
    """Strength fits of one ``crushing.csv`` (one form, or all three sorted by AIC)."""

    source: str
    forces: np.ndarray
    broken: np.ndarray
    fits: list[StrengthFit]
    material: str | None = None
    #: what the readers understood of the file or folder (:func:`multiscale.folders.read_kind`)
    understanding: dict | None = None

    @property
    def best(self) -> StrengthFit:
        """The first fit (the requested form, or the lowest AIC with ``--form all``)."""
        return self.fits[0]

    def statistics(self) -> dict[str, float]:
        """Table 3's five statistics of the broken tests' crushing forces (N)."""
        f = self.forces[self.broken == 1]
        return {"maximum": float(f.max()), "minimum": float(f.min()), "mean": float(f.mean()),
                "median": float(np.median(f)), "std": float(f.std(ddof=1))}

    def table(self) -> str:
        lines = [f"strength distribution from {self.source}"
                 + (f" ({self.material})" if self.material else ""),
                 f"  tests: {self.best.n} ({self.best.n_censored} censored)",
                 f"  {'form':<10}{'method':<7}{'a':>9} {'a 95% CI':<20}{'b':>7} {'b 95% CI':<18}"
                 f"{'R2':>8}{'AIC':>9}{'BIC':>9}"]
        for fit in self.fits:
            a_fmt = "{:.3f}" if fit.form == "lognormal" else "{:.2f}"
            lines.append(
                f"  {fit.form:<10}{fit.method:<7}{a_fmt.format(fit.params['a']):>9} "
                f"{_fmt_ci(fit.intervals.get('a'), a_fmt):<20}{fit.params['b']:>7.3f} "
                f"{_fmt_ci(fit.intervals.get('b'), '{:.2f}'):<18}{fit.r2:>8.4f}"
                f"{fit.aic:>9.1f}{fit.bic:>9.1f}")
            if "k" in fit.params:
                lines.append(f"  {'':<17}size exponent k = {fit.params['k']:.3f} "
                             f"{_fmt_ci(fit.intervals.get('k'))}")
        lines.append(f"  plotting position for R2 and lsq: {self.best.plotting_position}")
        return "\n".join(lines)

    @staticmethod
    def _fit_json(fit: StrengthFit) -> dict:
        out = {"form": fit.form, "method": fit.method, "n": fit.n, "n_censored": fit.n_censored}
        for name in ("a", "b", "k"):
            if name in fit.params:
                out[name] = float(fit.params[name])
                out[f"{name}_ci"] = _ci(fit.intervals.get(name))
        out.update(r2=float(fit.r2), aic=float(fit.aic), bic=float(fit.bic),
                   loglik=float(fit.loglik), plotting_position=fit.plotting_position)
        return out

    def to_json(self) -> dict:
        out = self._fit_json(self.best)
        out["source"] = self.source
        if len(self.fits) > 1:
            out["forms"] = [self._fit_json(f) for f in self.fits]
        return out

    def to_dataset(self) -> xr.Dataset:
        forms = [f.form for f in self.fits]

        def var(values, units, long_name):
            return ("form", np.asarray(values, dtype=float), {"units": units,
                                                              "long_name": long_name})

        def ci(name, j):
            return [f.intervals.get(name, (math.nan, math.nan))[j] for f in self.fits]

        a_units = ["1" if f == "lognormal" else "N" for f in forms]
        return xr.Dataset(
            {
                "a": var([f.params["a"] for f in self.fits], "N or ln N",
                         "strength parameter a (N; for lognormal the mean of ln F)"),
                "a_lower": var(ci("a", 0), "N or ln N", "lower bound of the a interval"),
                "a_upper": var(ci("a", 1), "N or ln N", "upper bound of the a interval"),
                "b": var([f.params["b"] for f in self.fits], "1", "strength parameter b"),
                "b_lower": var(ci("b", 0), "1", "lower bound of the b interval"),
                "b_upper": var(ci("b", 1), "1", "upper bound of the b interval"),
                "r2": var([f.r2 for f in self.fits], "1", "coefficient of determination of P(F)"),
                "aic": var([f.aic for f in self.fits], "1", "Akaike information criterion"),
                "bic": var([f.bic for f in self.fits], "1", "Bayesian information criterion"),
            },
            coords={"form": ("form", forms, {"long_name": "strength distribution form"}),
                    "a_units": ("form", a_units, {"long_name": "units of a per form"})},
            attrs={"method": self.best.method, "n_tests": self.best.n,
                   "n_censored": self.best.n_censored, "source_file": self.source,
                   "plotting_position": self.best.plotting_position},
        )


def fit_strength_dataset(ds: xr.Dataset, form: str = "logistic", method: str = "mle",
                         seed: int = 0, n_boot: int = 200, source: str = "") -> StrengthReport:
    """Strength fits of a :func:`~multiscale.recordings.read_crushing` Dataset."""
    forces = ds["crushing_force"].values
    broken = ds["broken"].values.astype(np.int64)
    kw = dict(method=method, n_boot=n_boot, rng=np.random.default_rng(seed))
    if form == "all":
        fits = compare_forms(forces, broken, **kw)
    elif form in FORMS:
        fits = [fit_strength(forces, broken, form=form, **kw)]
    else:
        raise MultiscaleError(f"unknown strength form {form!r}; choose {FORMS + ('all',)}")
    return StrengthReport(source or ds.attrs.get("source_file", ""), forces, broken, fits,
                          material=ds.attrs.get("material"))


def fit_strength_file(path: str | os.PathLike, form: str = "logistic", method: str = "mle",
                      seed: int = 0, output: str | os.PathLike | None = None,
                      n_boot: int = 200) -> StrengthReport:
    """Read ``crushing.csv`` and fit its strength distribution (CLI ``fit strength``)."""
    from multiscale.folders import read_kind

    ds, understood = read_kind(path, "crushing")
    with _naming(path):
        report = fit_strength_dataset(ds, form, method, seed, n_boot, source=os.fspath(path))
        report.understanding = understood
    if output:
        write_dataset(report.to_dataset(), output)
    return report


# ----------------------------------------------------------------------------- breakage
@dataclass
class BreakageReport:
    """Breakage-function fit of one ``fragments.csv`` (per particle and Table 5 summary)."""

    source: str
    fit: BreakageFit
    fragments: xr.Dataset
    understanding: dict | None = None

    def table(self) -> str:
        f = self.fit
        lines = [f"breakage function B = (d_f/d_max)^c from {self.source}",
                 f"  {'particle':>8}{'d_p (mm)':>10}{'fragments':>11}{'c':>8}{'R2':>8}"
                 f"{'d_max/d_p':>11}"]
        for k, pid in enumerate(f.particle_id):
            lines.append(f"  {str(pid):>8}{f.parent_diameter[k] * 1e3:>10.2f}"
                         f"{int(f.n_fragments[k]):>11}{f.c[k]:>8.2f}{f.r2[k]:>8.3f}"
                         f"{f.dmax_ratio[k]:>11.3f}")
        lo, hi = f.c_range
        lines.append(f"  c range {lo:.2f}-{hi:.2f}, mean {f.c_mean:.2f}; "
                     f"d_max/d_p (sphere-equivalent) mean {f.dmax_ratio_mean:.3f}; "
                     f"fragments per particle {int(f.n_fragments.min())}-"
                     f"{int(f.n_fragments.max())}")
        if f.skipped:
            lines.append(f"  skipped (fewer than two distinct sizes): {list(f.skipped)}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        f = self.fit
        return {"c": f.c_mean, "c_range": list(f.c_range), "c_ci": self.c_interval(),
                "dmax_ratio": f.dmax_ratio_mean, "n": int(f.c.size),
                "n_fragments": [int(n) for n in f.n_fragments],
                "r2": float(np.mean(f.r2)), "source": self.source,
                "particles": [{"particle_id": str(p), "c": float(f.c[k]), "r2": float(f.r2[k])}
                              for k, p in enumerate(f.particle_id)]}

    def c_interval(self, confidence: float = 0.95) -> list[float]:
        """t-interval of the mean c over particles (the particles are the replicates)."""
        from scipy import stats

        c = self.fit.c
        if c.size < 2:
            return [math.nan, math.nan]
        half = stats.t.ppf(0.5 + confidence / 2, c.size - 1) * c.std(ddof=1) / math.sqrt(c.size)
        return [float(c.mean() - half), float(c.mean() + half)]

    def to_dataset(self) -> xr.Dataset:
        f = self.fit

        def var(values, units, long_name):
            return ("particle_id", np.asarray(values), {"units": units, "long_name": long_name})

        lo, hi = f.c_range
        return xr.Dataset(
            {"c": var(f.c, "1", "breakage parameter c of B = (d_f/d_max)^c (Eq 4)"),
             "r2": var(f.r2, "1", "coefficient of determination of the c fit"),
             "n_fragments": var(f.n_fragments, "1", "number of fragments"),
             "parent_diameter": var(f.parent_diameter, "m", "parent particle diameter"),
             "dmax_ratio": var(f.dmax_ratio, "1", "sphere-equivalent largest fragment d_max/d_p")},
            coords={"particle_id": ("particle_id", f.particle_id,
                                    {"units": "1", "long_name": "broken particle identifier"})},
            attrs={"c_mean": f.c_mean, "c_min": lo, "c_max": hi,
                   "dmax_ratio_mean": f.dmax_ratio_mean, "source_file": self.source},
        )


def fit_breakage_dataset(ds: xr.Dataset, source: str = "") -> BreakageReport:
    """Breakage fit of a :func:`~multiscale.recordings.read_fragments` Dataset."""
    fit = fit_breakage(ds["particle_id"].values, ds["parent_diameter"].values,
                       ds["fragment_size"].values)
    return BreakageReport(source or ds.attrs.get("source_file", ""), fit, ds)


def fit_breakage_file(path: str | os.PathLike,
                      output: str | os.PathLike | None = None) -> BreakageReport:
    """Read ``fragments.csv`` and fit the breakage function (CLI ``fit breakage``)."""
    from multiscale.folders import read_kind

    ds, understood = read_kind(path, "fragments")
    with _naming(path):
        report = fit_breakage_dataset(ds, source=os.fspath(path))
        report.understanding = understood
    if output:
        write_dataset(report.to_dataset(), output)
    return report


# ----------------------------------------------------------------------------- curves
@dataclass
class CurveReport:
    """Young's modulus and crushing force of every curve of one ``curves.csv``."""

    source: str
    analysis: xr.Dataset
    understanding: dict | None = None
    #: the curves read (for the figure); None: read again from ``source``
    data: xr.Dataset | None = None

    def summary(self) -> dict[str, float]:
        e = self.analysis["E"].values
        f = self.analysis["crushing_force"].values
        return {"E": float(np.nanmean(e)),
                "E_std": float(np.nanstd(e, ddof=1)) if np.isfinite(e).sum() > 1 else math.nan,
                "crushing_force": float(np.nanmean(f)), "n": int(e.size)}

    def table(self) -> str:
        a = self.analysis
        lines = [f"force-displacement curves from {self.source}",
                 f"  {'particle':>8}{'d (mm)':>9}{'E (GPa)':>10}{'rms res (N)':>13}"
                 f"{'F_break (N)':>13}{'x_break (mm)':>14}{'sudden drop':>13}"]
        for k, pid in enumerate(a["particle_id"].values):
            lines.append(
                f"  {str(pid):>8}{a['diameter'].values[k] * 1e3:>9.2f}"
                f"{a['E'].values[k] / 1e9:>10.3f}{a['E_residual'].values[k]:>13.3f}"
                f"{a['crushing_force'].values[k]:>13.2f}"
                f"{a['deformation_at_break'].values[k] * 1e3:>14.3f}"
                f"{'yes' if a['sudden_drop'].values[k] else 'no':>13}")
        s = self.summary()
        lines.append(f"  mean E = {s['E'] / 1e9:.3f} GPa (sd {s['E_std'] / 1e9:.3f}), "
                     f"mean crushing force = {s['crushing_force']:.2f} N over {s['n']} curves")
        return "\n".join(lines)

    def to_json(self) -> dict:
        s = self.summary()
        a = self.analysis
        return {"E": s["E"], "E_std": s["E_std"], "crushing_force": s["crushing_force"],
                "n": s["n"], "source": self.source,
                "curves": [{"particle_id": str(p), "E": float(a["E"].values[k]),
                            "crushing_force": float(a["crushing_force"].values[k])}
                           for k, p in enumerate(a["particle_id"].values)]}

    def to_dataset(self) -> xr.Dataset:
        return self.analysis


def fit_curve_file(path: str | os.PathLike, output: str | os.PathLike | None = None,
                   poisson: float = 0.252) -> CurveReport:
    """Read ``curves.csv`` and analyse every curve (CLI ``fit curve``)."""
    from multiscale.folders import read_kind

    ds, understood = read_kind(path, "curves")
    with _naming(path):
        report = CurveReport(os.fspath(path), analyse_curves(ds, poisson=poisson))
        report.understanding, report.data = understood, ds
    if output:
        write_dataset(report.to_dataset(), output)
    return report


# ----------------------------------------------------------------------------- folders
@dataclass
class Calibration:
    """Every fit of one recording folder."""

    folder: str
    material: str | None
    strength_lsq: StrengthReport | None = None
    strength_mle: StrengthReport | None = None
    breakage: object | None = None
    curves: CurveReport | None = None
    extra: dict = field(default_factory=dict)

    def table(self) -> str:
        """Our fits beside the paper's Tables 3-6 (reconstructed data: closeness is a finding)."""
        from multiscale.materials import get_material

        paper = get_material(self.material) if self.material else None
        out = [f"calibration of {self.folder}" + (f" ({paper.label})" if paper else "")]
        if self.strength_lsq is not None:
            s = self.strength_lsq.statistics()
            out.append("  Table 3, crushing force (N)      ours    paper")
            for key in ("maximum", "minimum", "mean", "median", "std"):
                ref = paper.crushing_force[key] if paper else math.nan
                out.append(f"    {key:<30}{s[key]:>7.2f}  {ref:>7.2f}")
            out.append("  Table 4, logistic fit            ours (95% CI)                 paper")
            for rep in (self.strength_lsq, self.strength_mle):
                fit = rep.best
                for name, ref in (("a", paper.logistic_a if paper else math.nan),
                                  ("b", paper.logistic_b if paper else math.nan)):
                    label = f"{name} ({fit.method})"
                    out.append(f"    {label:<30}{fit.params[name]:>7.2f} "
                               f"{_fmt_ci(fit.intervals.get(name), '{:.2f}'):<22}{ref:>7.2f}")
                ref_r2 = paper.logistic_r2 if paper else math.nan
                out.append(f"    {'R2 (' + fit.method + ')':<30}{fit.r2:>7.4f} {'':<22}"
                           f"{ref_r2:>7.4f}")
        if self.breakage is not None:
            f = self.breakage.fit
            lo, hi = f.c_range
            ref_lo, ref_hi = paper.c_range if paper and paper.c_range else (math.nan, math.nan)
            ref_mean = paper.c_mean if paper and paper.c_mean else math.nan
            out.append("  Table 5, breakage parameter c    ours           paper")
            out.append(f"    {'range':<30}{lo:.2f}-{hi:.2f}{'':<6}{ref_lo:.2f}-{ref_hi:.2f}")
            out.append(f"    {'mean':<30}{f.c_mean:>7.2f}{'':<8}{ref_mean:>7.2f}")
            counts = f"{int(f.n_fragments.min())}-{int(f.n_fragments.max())}"
            ref_counts = (f"{paper.fragment_count[0]}-{paper.fragment_count[1]}"
                          if paper and paper.fragment_count else "-")
            out.append(f"    {'fragments per particle':<30}{counts:>7}{'':<8}{ref_counts:>7}")
            out.append(f"    {'d_max/d_p (sphere-equivalent)':<30}{f.dmax_ratio_mean:>7.3f}")
        elif paper is not None and not paper.fragments:
            out.append("  Table 5: no fragments - this material deforms without fragmenting")
        if self.curves is not None:
            s = self.curves.summary()
            ref = paper.youngs_modulus / 1e9 if paper and paper.youngs_modulus else math.nan
            out.append("  Table 6, Young's modulus (GPa)   ours    paper")
            out.append(f"    {'E (Hertz, two platens)':<30}{s['E'] / 1e9:>7.3f}  {ref:>7.3f}")
        return "\n".join(out)

    def to_json(self) -> dict:
        out: dict = {"folder": self.folder, "material": self.material}
        for name in ("strength_lsq", "strength_mle", "breakage", "curves"):
            rep = getattr(self, name)
            if rep is not None:
                out[name] = rep.to_json()
        return out

    def datasets(self) -> dict[str, xr.Dataset]:
        """The fits as archive groups (``strength_lsq``, ``strength_mle``, ...)."""
        return {name: rep.to_dataset()
                for name in ("strength_lsq", "strength_mle", "breakage", "curves")
                if (rep := getattr(self, name)) is not None}


def calibrate_folder(folder: str | os.PathLike, seed: int = 0,
                     n_boot: int = 200) -> Calibration:
    """Fit every recording of a folder (any subset of crushing, fragments, curves).

    The strength distribution is fitted twice, by the paper's least squares (Table 4) and by
    censoring-aware maximum likelihood, both as the logistic of Eq 3; the breakage function as
    in Table 5; the modulus as in Table 6.
    """
    data = recordings.read_recording_folder(folder)
    setup = data.get("setup", {})
    material = setup.get("material")
    cal = Calibration(os.fspath(folder), material)
    if "crushing" in data:
        crushing = data["crushing"]
        src = crushing.attrs.get("source_file", os.fspath(folder))
        with _naming(src):
            cal.strength_lsq = fit_strength_dataset(crushing, "logistic", "lsq", seed, n_boot, src)
            cal.strength_mle = fit_strength_dataset(crushing, "logistic", "mle", seed, n_boot, src)
        cal.material = cal.material or cal.strength_lsq.material
    if "fragments" in data:
        src = data["fragments"].attrs.get("source_file", os.fspath(folder))
        with _naming(src):
            cal.breakage = fit_breakage_dataset(data["fragments"], src)
    if "curves" in data:
        poisson = setup.get("material_properties", {}).get("poisson_ratio", 0.252)
        path = data["curves"].attrs.get("source_file", os.fspath(folder))
        with _naming(path):
            cal.curves = CurveReport(os.fspath(path),
                                     analyse_curves(data["curves"], poisson=poisson),
                                     data=data["curves"])
    if not (cal.strength_lsq or cal.breakage or cal.curves):
        raise MultiscaleError(f"{folder}: no crushing tests, fragments or curves to fit "
                              "(see multiscale inspect)")
    return cal
