"""Impact tests: strength and breakage fitted through the equivalence function; held-out speeds.

Data: size distributions before and after one impact per test (``multiscale.recordings.
read_size_distribution``; covariates ``impact_speed`` m/s and ``impact_angle`` rad from the
surface). Model: the PBM of one impact (:mod:`pbm.impact`) with the selection
``S = P(F_eq(v, theta, d); d)`` (:class:`~multiscale.comminution.equivalence.ImpactSelection`)
and the breakage function ``B = (d_f/d_max)^c`` (Eq 4); the feed of each test is its own
measured ``before`` distribution.

Parameters fitted (all tests of the calibration speeds at once, least squares of the
cumulative fraction at every measured ``after`` size): the strength scale ``a`` (N) and
shape ``b`` of the strength form, its size exponent ``k`` (``a(d) = a (d/d_ref)^k``,
``d_ref`` the median feed size), the breakage ``c`` and ``dmax_ratio``, and the tangential
weight ``kappa`` of the equivalence (in [0, 1]; ``fit_tangential=False`` fixes 0, the pure
normal Hertz impact). The strength is in force and *conditional on the assumed elastic
constants*: ``F_eq ~ rho^(3/5) E*^(2/5)``, so the data identify ``a / (rho^(3/5) E*^(2/5))``;
another assumed particle gives a proportionally different ``a`` and the same predictions.

Intervals: 95 %, normal, from a cluster-robust (sandwich) covariance of the transformed
parameters with the tests as clusters: the residuals of one curve are correlated, so the
plain Gauss-Newton covariance would be far too narrow.

Prediction scores: the Kolmogorov distance ``D = max |Q_measured - Q_predicted|`` over the
measured sizes of each test. The naive answer for a held-out test is the measured ``after``
distribution of the nearest calibration speed at the same angle.

Bases: the PBM is in mass. A number-based file is converted by d^3 weighting
(:func:`multiscale.recordings.mass_basis`); a file that does not state its basis is taken as
a mass (volume) basis, and the result says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import xarray as xr
from scipy import optimize, stats

from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.equivalence import DEFAULT_PARTICLE, Equivalence, ImpactSelection
from multiscale.comminution.strength import make_strength
from multiscale.errors import MultiscaleError
from pbm.grid import SizeGrid
from pbm.impact import ImpactModel, cumulative_passing

__all__ = ["ImpactFit", "ImpactTest", "fit_impact", "fit_impact_file", "impact_tests",
           "kolmogorov", "predict_from_compression", "predict_impact"]

_PARAMS = ("a", "b", "k", "c", "dmax_ratio", "kappa")


@dataclass(frozen=True)
class ImpactTest:
    """One impact test: speed (m/s), angle (rad), and cumulative mass fractions (sizes in m)."""

    label: str
    speed: float
    angle: float
    before_size: np.ndarray
    before: np.ndarray
    after_size: np.ndarray
    after: np.ndarray


def impact_tests(ds: xr.Dataset) -> list[ImpactTest]:
    """Tests of a size-distribution Dataset with ``before`` and ``after`` stages and the
    ``impact_speed`` and ``impact_angle`` covariates, in order of appearance."""
    where = ds.attrs.get("source_file", "size distribution")
    for name in ("impact_speed", "impact_angle"):
        if name not in ds:
            raise MultiscaleError(f"{where}: no {name} column (impact tests need the speed and "
                                  "the angle of every test)")
    t, s = ds["test_id"].values.astype(str), ds["stage"].values.astype(str)
    out = []
    for label in dict.fromkeys(t.tolist()):
        parts = {}
        for stage in ("before", "after"):
            i = np.flatnonzero((t == label) & (s == stage))
            if i.size < 2:
                raise MultiscaleError(f"{where}: test {label!r} has {i.size} '{stage}' points "
                                      "(need at least 2)")
            parts[stage] = (ds["size"].values[i], ds["cumulative_fraction"].values[i])
        j = np.flatnonzero(t == label)
        speed, angle = (float(ds[n].values[j[0]]) for n in ("impact_speed", "impact_angle"))
        if not (math.isfinite(speed) and speed > 0 and 0 < angle <= math.pi / 2 + 1e-12):
            raise MultiscaleError(f"{where}: test {label!r}: speed {speed} m/s and angle "
                                  f"{angle} rad must be > 0 and in (0, pi/2]")
        out.append(ImpactTest(label, speed, min(angle, math.pi / 2), *parts["before"],
                              *parts["after"]))
    return out


def _grid(tests: list[ImpactTest], n_classes: int = 48) -> SizeGrid:
    sizes = np.concatenate([np.r_[t.before_size, t.after_size] for t in tests])
    return SizeGrid.geometric(1.25 * sizes.max(), 0.25 * sizes.min(), n_classes)


def _log_cumulative(sizes: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ln d, Q)`` of a measured cumulative distribution with its stated tails: to 0 at half
    the smallest size and to 1 at 1.1 x the largest, non-decreasing; linear in ln d between."""
    x = np.log(np.r_[0.5 * sizes[0], sizes, 1.1 * sizes[-1]])
    return x, np.maximum.accumulate(np.r_[0.0, np.clip(q, 0.0, 1.0), 1.0])


def _median_feed_size(tests: list[ImpactTest]) -> float:
    """Median over tests of each feed's median size (m): the strength's reference diameter."""
    return float(np.median([np.interp(0.5, t.before, t.before_size) for t in tests]))


def _feed(grid: SizeGrid, sizes: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Class masses of a cumulative distribution (:func:`_log_cumulative`); pan last."""
    x, y = _log_cumulative(sizes, q)
    below = np.interp(np.log(grid.edges), x, y)  # below each edge (descending)
    m = np.empty(grid.n_classes + 1)
    m[:-1] = below[:-1] - below[1:]
    m[-1] = below[-1]
    return np.maximum(m, 0.0)


def kolmogorov(measured: np.ndarray, predicted: np.ndarray) -> float:
    """``max |Q_measured - Q_predicted|`` over the measured sizes."""
    return float(np.max(np.abs(np.asarray(measured) - np.asarray(predicted))))


def _model(theta: np.ndarray, form: str, d_ref: float, equivalence: Equivalence, grid: SizeGrid
           ) -> ImpactModel:
    a, b, k, c, r, kappa = _natural(theta)
    strength = make_strength(form, a, b, size_exponent=k, reference_diameter=d_ref)
    sel = ImpactSelection(strength, equivalence.with_tangential_weight(kappa))
    return ImpactModel(grid, sel, BreakageFunction(c, r))


def _natural(theta: np.ndarray) -> tuple[float, ...]:
    """Transformed parameters -> (a, b, k, c, dmax_ratio, kappa)."""
    la, lb, k, lc, lr, lk = theta
    return (math.exp(la), math.exp(lb), k, math.exp(lc), 0.05 + 0.95 * _expit(lr), _expit(lk))


def _expit(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x > -700 else 0.0


def predict_impact(tests: list[ImpactTest], model: ImpactModel) -> list[np.ndarray]:
    """Predicted cumulative mass fraction at each test's measured ``after`` sizes."""
    out = []
    for t in tests:
        r = model.predict(_feed(model.grid, t.before_size, t.before), [t.speed], [t.angle])
        out.append(cumulative_passing(model.grid, r.mass[-1], t.after_size))
    return out


def _residuals(theta, tests, form, d_ref, eq, grid, fixed_kappa) -> np.ndarray:
    th = np.array(theta if fixed_kappa is None else [*theta, fixed_kappa])
    pred = predict_impact(tests, _model(th, form, d_ref, eq, grid))
    return np.concatenate([p - t.after for p, t in zip(pred, tests, strict=True)])


@dataclass
class ImpactFit:
    """Result of :func:`fit_impact` (``to_json``, ``table``, ``to_dataset``)."""

    form: str
    params: dict
    intervals: dict
    equivalence: Equivalence
    reference_diameter: float
    calibration_speeds: list
    held_out_speed: float | None
    predictions: list
    basis_note: str | None
    rmse: float
    understanding: dict | None = None
    model: ImpactModel | None = field(default=None, repr=False)
    calibrated_on: str = ""

    def strength(self):
        """The fitted strength distribution (the same object a compression study uses)."""
        p = self.params
        return make_strength(self.form, p["a"], p["b"], size_exponent=p["k"],
                             reference_diameter=self.reference_diameter)

    def compression_prediction(self, probabilities=(0.1, 0.5, 0.9)) -> dict:
        """The reverse direction: crushing forces (N) of single-particle compression tests at
        the reference diameter that the impact-fitted strength predicts (``P(F) = q``)."""
        q = np.asarray(probabilities, dtype=float)
        f = self.strength().ppf(q, diameter=self.reference_diameter)
        return {"diameter_m": self.reference_diameter,
                "crushing_force_N": {f"{p:g}": float(v) for p, v in zip(q, f, strict=True)}}

    def breakage(self) -> BreakageFunction:
        return BreakageFunction(self.params["c"], self.params["dmax_ratio"])

    def to_json(self) -> dict:
        d = [p["kolmogorov"] for p in self.predictions]
        naive = [p["naive_kolmogorov"] for p in self.predictions if p["naive_kolmogorov"]
                 is not None]
        return {"form": self.form, "params": self.params, "intervals_95": self.intervals,
                "reference_diameter_m": self.reference_diameter,
                "equivalence": self.equivalence.attrs(),
                "calibration_speeds_m_s": self.calibration_speeds,
                "held_out_speed_m_s": self.held_out_speed, "rmse": self.rmse,
                "calibrated_on": self.calibrated_on,
                "compression_prediction": self.compression_prediction(),
                "basis": self.basis_note or "as recorded (mass)",
                "kolmogorov_mean": float(np.mean(d)), "kolmogorov_max": float(np.max(d)),
                "naive_kolmogorov_mean": float(np.mean(naive)) if naive else None,
                "tests": self.predictions}

    def table(self) -> str:
        lines = [f"impact ({self.form} strength through the Hertz equivalence; calibrated on "
                 f"{self.calibrated_on})"]
        for name in _PARAMS:
            lo, hi = self.intervals[name]
            lines.append(f"  {name:>10} = {self.params[name]:.4g}   [{lo:.4g}, {hi:.4g}]")
        if self.basis_note:
            lines.append(f"  basis: {self.basis_note}")
        what = (f"held-out {self.held_out_speed:g} m/s" if self.held_out_speed is not None
                else "all tests (in sample)")
        lines.append(f"  {what}: Kolmogorov distance per test (naive = nearest other speed)")
        for p in self.predictions:
            naive = "" if p["naive_kolmogorov"] is None else f"   naive {p['naive_kolmogorov']:.3f}"
            lines.append(f"    {p['test']:>16}  {p['speed_m_s']:6.1f} m/s "
                         f"{p['angle_deg']:5.1f} deg   D = {p['kolmogorov']:.3f}{naive}")
        return "\n".join(lines)

    def to_dataset(self) -> xr.Dataset:
        """Measured and predicted cumulative fractions of the scored tests (dim ``point``)."""
        rows = [(p["test"], s, m, q, p["speed_m_s"], p["angle_deg"])
                for p in self.predictions for s, m, q in zip(p["size"], p["measured"],
                                                             p["predicted"], strict=True)]
        test, size, meas, pred, speed, angle = (np.array(c) for c in zip(*rows, strict=True))
        attrs = {"model": "multiscale.impact", "form": self.form, "rmse": self.rmse,
                 **{f"param_{k}": v for k, v in self.params.items()},
                 **{f"interval95_{k}": np.asarray(v) for k, v in self.intervals.items()},
                 "reference_diameter_m": self.reference_diameter,
                 "calibration_speeds_m_s": np.asarray(self.calibration_speeds),
                 "held_out_speed_m_s": -1.0 if self.held_out_speed is None
                 else self.held_out_speed, "basis": self.basis_note or "as recorded",
                 **self.equivalence.attrs()}
        return xr.Dataset(
            {"size": ("point", size, {"units": "m"}),
             "measured": ("point", meas, {"units": "1", "long_name": "cumulative fraction"}),
             "predicted": ("point", pred, {"units": "1", "long_name": "predicted cumulative"}),
             "impact_speed": ("point", speed, {"units": "m s-1"}),
             "impact_angle": ("point", np.radians(angle), {"units": "rad"})},
            coords={"test_id": ("point", test)}, attrs=attrs)


def fit_impact(tests: list[ImpactTest], *, form: str = "logistic",
               equivalence: Equivalence | None = None, hold_out_speed: float | None = None,
               fit_tangential: bool = True, basis_note: str | None = None) -> ImpactFit:
    """Fit strength, breakage and (optionally) the tangential weight to impact tests.

    Parameters
    ----------
    tests : list of ImpactTest
    form : str
        Strength form (``logistic``, ``weibull``, ``lognormal``).
    equivalence : Equivalence, optional
        Elastic constants; default :data:`DEFAULT_PARTICLE` on stainless steel.
    hold_out_speed : float, optional
        Leave out the tests at this speed (m/s, matched to 0.5 %) and score them; None fits
        all tests and scores them in sample.
    fit_tangential : bool
        Fit ``kappa`` (else 0).
    """
    eq = equivalence or Equivalence(*DEFAULT_PARTICLE)
    calib, scored = _split(tests, hold_out_speed)
    if not calib:
        raise MultiscaleError("holding out that speed leaves no test to calibrate on")
    grid = _grid(tests)
    d_ref = _median_feed_size(calib)
    # start: the median strength at the median equivalent force of the calibration tests
    f_mid = float(np.median([eq.force(d_ref, t.speed, t.angle) for t in calib]))
    theta0 = np.array([math.log(f_mid), math.log(3.0), 0.0, math.log(1.5), 1.0, -1.0])
    fixed = None if fit_tangential else -800.0
    x0 = theta0 if fit_tangential else theta0[:-1]
    args = (calib, form, d_ref, eq, grid, fixed)
    best = None
    for shift in (0.0, 1.5, -1.5):  # a few starts of the strength scale
        x = x0.copy()
        x[0] += shift
        r = optimize.least_squares(_residuals, x, args=args, x_scale=1.0, diff_step=1e-6,
                                   max_nfev=400)
        if best is None or r.cost < best.cost:
            best = r
    theta = np.array(best.x if fit_tangential else [*best.x, fixed])
    names = list(_PARAMS) if fit_tangential else list(_PARAMS[:-1])
    sizes = [t.after_size.size for t in calib]
    cov = _cluster_covariance(best.jac, best.fun, sizes)
    z = stats.norm.ppf(0.975)
    natural = dict(zip(_PARAMS, _natural(theta), strict=True))
    intervals = {}
    for i, name in enumerate(names):
        sd = math.sqrt(max(cov[i, i], 0.0)) if cov is not None else math.inf
        lo, hi = theta.copy(), theta.copy()
        lo[i] -= z * sd if math.isfinite(sd) else 50.0
        hi[i] += z * sd if math.isfinite(sd) else 50.0
        intervals[name] = sorted([_natural(lo)[i], _natural(hi)[i]])
    if not fit_tangential:
        intervals["kappa"] = [0.0, 0.0]
        natural["kappa"] = 0.0
    model = _model(theta, form, d_ref, eq, grid)
    return ImpactFit(form, {k: float(v) for k, v in natural.items()}, intervals,
                     eq.with_tangential_weight(natural["kappa"]), d_ref,
                     sorted({t.speed for t in calib}), hold_out_speed,
                     _score(scored, calib if hold_out_speed is not None else None, model),
                     basis_note, float(math.sqrt(np.mean(best.fun**2))), model=model,
                     calibrated_on="impact tests at " + ", ".join(
                         f"{v:g}" for v in sorted({t.speed for t in calib})) + " m/s")


def _split(tests: list[ImpactTest], hold_out_speed: float | None
           ) -> tuple[list[ImpactTest], list[ImpactTest]]:
    """(calibration tests, scored tests): all and all without a held-out speed."""
    if hold_out_speed is None:
        return tests, tests
    near = [abs(t.speed - hold_out_speed) <= 5e-3 * hold_out_speed for t in tests]
    scored = [t for t, h in zip(tests, near, strict=True) if h]
    calib = [t for t, h in zip(tests, near, strict=True) if not h]
    if not scored:
        speeds = sorted({t.speed for t in tests})
        raise MultiscaleError(f"no test at {hold_out_speed:g} m/s (speeds: "
                              f"{', '.join(f'{v:g}' for v in speeds)})")
    return calib, scored


def _score(scored: list[ImpactTest], calib: list[ImpactTest] | None, model: ImpactModel
           ) -> list[dict]:
    """Prediction and Kolmogorov distance of every scored test; the naive nearest-speed
    answer from ``calib`` when given."""
    out = []
    for t, p in zip(scored, predict_impact(scored, model), strict=True):
        naive = _naive(t, calib) if calib else None
        out.append({"test": t.label, "speed_m_s": t.speed, "angle_deg": math.degrees(t.angle),
                    "size": t.after_size.tolist(), "measured": t.after.tolist(),
                    "predicted": p.tolist(), "kolmogorov": kolmogorov(t.after, p),
                    "naive": None if naive is None else naive.tolist(),
                    "naive_kolmogorov": None if naive is None else kolmogorov(t.after, naive)})
    return out


def predict_from_compression(tests: list[ImpactTest], strength, breakage: BreakageFunction,
                             equivalence: Equivalence, *, intervals: dict | None = None,
                             source: str = "compression recordings",
                             basis_note: str | None = None) -> ImpactFit:
    """Impact outcomes predicted, without fitting, from a strength distribution and a
    breakage function calibrated elsewhere (e.g. single-particle compression tests): the
    equivalence function carries them from force to impact."""
    grid = _grid(tests)
    d_ref = _median_feed_size(tests)
    sel = ImpactSelection(strength, equivalence)
    model = ImpactModel(grid, sel, breakage)
    scores = _score(tests, None, model)
    resid = np.concatenate([np.asarray(p["predicted"]) - np.asarray(p["measured"])
                            for p in scores])
    params = {"a": strength.a, "b": strength.b, "k": strength.size_exponent,
              "c": breakage.c, "dmax_ratio": breakage.dmax_ratio,
              "kappa": equivalence.tangential_weight}
    given = {k: [v, v] for k, v in params.items()}
    given.update(intervals or {})
    return ImpactFit(strength.form, params, given, equivalence,
                     strength.reference_diameter or d_ref, [], None, scores, basis_note,
                     float(math.sqrt(np.mean(resid**2))), model=model, calibrated_on=source)


def _naive(test: ImpactTest, calib: list[ImpactTest]) -> np.ndarray | None:
    """The measured ``after`` curve of the nearest calibration speed at the same angle,
    at ``test``'s sizes (linear in log d; held at its ends)."""
    same = [t for t in calib if abs(t.angle - test.angle) < 1e-6]
    if not same:
        return None
    near = min(same, key=lambda t: abs(t.speed - test.speed))
    return np.interp(np.log(test.after_size), np.log(near.after_size), near.after)


def _cluster_covariance(jac: np.ndarray, resid: np.ndarray, sizes: list[int]
                        ) -> np.ndarray | None:
    """Sandwich covariance ``(J'J)^-1 (sum_g J_g' r_g r_g' J_g) (J'J)^-1``, tests as clusters,
    with the small-sample factor G/(G-1)."""
    try:
        bread = np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return None
    meat = np.zeros_like(bread)
    start = 0
    for n in sizes:
        g = jac[start:start + n].T @ resid[start:start + n]
        meat += np.outer(g, g)
        start += n
    n_g = len(sizes)
    return bread @ meat @ bread * (n_g / max(n_g - 1, 1))


def fit_impact_file(path, *, form: str = "logistic", hold_out_speed: float | None = None,
                    equivalence: Equivalence | None = None, fit_tangential: bool = True,
                    strength_from=None, output=None) -> ImpactFit:
    """Read impact size distributions from a file or folder and :func:`fit_impact` them.

    With ``strength_from`` (a folder or file of single-particle compression recordings:
    crushing tests and fragment sizes) nothing is fitted to the impacts: the strength
    distribution (``form``, maximum likelihood) and the breakage function fitted there
    predict every impact test (:func:`predict_from_compression`), ``kappa`` taken from
    ``equivalence``.
    """
    from multiscale.folders import read_kind
    from multiscale.recordings import mass_basis

    ds, report = read_kind(path, "size_distribution")
    note = None
    if ds.attrs.get("basis") == "number":
        ds, note = mass_basis(ds)
    elif ds.attrs.get("basis") not in ("mass", "volume"):
        note = (f"basis {ds.attrs.get('basis')!r} (the file does not say): taken as a mass "
                "(volume) basis")
    tests = impact_tests(ds)
    if strength_from is not None:
        from multiscale.calibrate import fit_breakage_file, fit_strength_file

        s = fit_strength_file(strength_from, form=form).best
        b = fit_breakage_file(strength_from)
        fit = predict_from_compression(
            _split(tests, hold_out_speed)[1], s.distribution, b.fit.function,
            equivalence or Equivalence(*DEFAULT_PARTICLE),
            intervals={**{k: list(v) for k, v in s.intervals.items()}, "c": b.c_interval()},
            source=f"compression recordings {strength_from}", basis_note=note)
    else:
        fit = fit_impact(tests, form=form, hold_out_speed=hold_out_speed,
                         equivalence=equivalence, fit_tangential=fit_tangential,
                         basis_note=note)
    fit.understanding = report
    if output is not None:
        from multiscale.archive import write_dataset

        write_dataset(fit.to_dataset(), output)
    return fit


def dem_impact(test: ImpactTest, fit: ImpactFit, *, n_particles: int = 300, seed: int = 0,
               restitution: float = 1.0, d_min_ratio: float = 0.15):
    """The DEM beside the PBM: ``n_particles`` spheres drawn from ``test``'s feed shot once at
    its speed and angle with the fit's strength, breakage and elastic constants.

    Diameters are drawn by number from the mass-basis feed (inverse CDF in log d, accepted
    with probability ``(d_lo / d)^3``, seeded). Fragments below ``d_min = d_min_ratio x`` the
    median feed size are fines. ``restitution`` 1 makes the DEM's peak contact force the
    equivalent force the PBM uses. Returns ``(cumulative mass fraction at the measured after
    sizes, DEM Dataset)``.
    """
    from dem.breakage import BreakageModel
    from dem.contact import ContactModel
    from dem.impact import impact
    from dem.material import ElasticMaterial

    rng = np.random.default_rng(seed)
    x, q = _log_cumulative(test.before_size, test.before)
    d_lo = float(np.exp(x[0]))
    sizes: list[float] = []
    while len(sizes) < n_particles:
        cand = np.exp(np.interp(rng.random(4 * n_particles), q, x))
        keep = rng.random(cand.size) < (d_lo / cand) ** 3
        sizes.extend(cand[keep].tolist())
    d = np.asarray(sizes[:n_particles])
    eq = fit.equivalence
    contact = ContactModel(
        particle=ElasticMaterial(eq.particle_modulus, eq.particle_poisson, eq.particle_density),
        wall=ElasticMaterial(eq.target_modulus, eq.target_poisson, 7900.0),
        restitution_pw=restitution, friction_pw=0.0)
    d_ref = fit.reference_diameter
    model = BreakageModel(fit.strength(), fit.breakage(), d_min=d_min_ratio * d_ref, seed=seed,
                          size_scaling=True)
    ds = impact(d, test.speed, test.angle, contact=contact, breakage=model)
    m = ds["mass"].values
    fines = float(ds["fines_mass_cumulative"].values[-1])
    total = m.sum() + fines
    dia = ds["diameter"].values
    q_after = np.array([(m[dia < s].sum() + fines) / total for s in test.after_size])
    return q_after, ds
