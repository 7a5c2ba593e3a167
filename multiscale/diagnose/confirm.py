"""Confirm a bed-data winner of the diagnosis with the DEM (GitHub issue 7, opt-in).

The diagnosis names a mechanism with the PBM inside its fit loop (fast).  Where the
recordings are bed data (``sieve.csv``), this step re-runs the *bed DEM*
(:func:`multiscale.ensemble.run_bed`) twice per seed -- the base (mechanism off) and with
the mechanism switched on in the DEM's own terms -- and scores both predicted sieve
analyses against the recorded ``after`` analyses with the diagnosis' own compositional
likelihood (:func:`multiscale.diagnose.locate.dirichlet_multinomial_loglik` on the
categories of :class:`multiscale.diagnose.sieve.SieveComponent`: the sieve classes after
compression plus the mass unaccounted for, pseudo-counts ``N p``, concentration ``A``
fitted by maximum likelihood for each prediction with
:func:`~multiscale.diagnose.locate.fit_concentration`).

Mapping of the catalogue to the DEM configuration (``[bed]`` keys):

======================  ================================  ===================================
mechanism               base (off)                        mechanism (on)
======================  ================================  ===================================
secondary_breakage      ``secondary_breakage = false``    ``secondary_breakage = true``,
                                                          ``fragment_strength_exponent = 2``
fines_truncation        ``smallest_fragment_mm = 1.0``    ``smallest_fragment_mm = 0.5``
wall_friction           not confirmable: the DEM already has particle-wall friction, but
                        the friction coefficient is not a ``[bed]`` key of the config
other / ``none``        the base DEM alone is scored (for reference); verdict
                        ``"not applicable"``
======================  ================================  ===================================

Verdict: ``"confirmed"`` when the mechanism's DEM log-likelihood exceeds the base DEM's by
more than the margin ``1 + 2 se`` (1: the AIC price of one switched-on mechanism; ``se``:
standard error of the per-seed paired gain when there are at least two seeds, else 0),
``"not confirmed"`` otherwise; ``"not applicable"`` without sieve data, for a mechanism
without a DEM mapping or when every DEM run of an arm failed.  Unbreakable fragments can
make deep compressions abort (:class:`dem.errors.DemError`): such a run is reported and its
seed skipped in both arms.  The verdict compares the two arms only; when even the better arm
leaves a category residual above ``3`` in size, the reason says so (the DEM set-up itself,
e.g. the compression reference, may then be the larger mismatch).
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from multiscale.diagnose.locate import (
    class_residuals,
    dirichlet_multinomial_loglik,
    fit_concentration,
)
from multiscale.errors import MultiscaleError

__all__ = ["DEM_MAPPING", "SIEVE_MECHANISMS", "DemConfirmation", "confirm_with_dem",
           "score_dem_sieves", "verdict_from_scores"]

#: Catalogue mechanisms the diagnosis scores on sieve (bed) data.
SIEVE_MECHANISMS = ("secondary_breakage", "fines_truncation", "wall_friction")

#: mechanism -> (``[bed]`` overrides of the base arm, of the mechanism arm), or a string:
#: why it cannot be confirmed with the DEM configuration.
DEM_MAPPING: dict[str, tuple[dict, dict] | str] = {
    "secondary_breakage": ({"secondary_breakage": False},
                           {"secondary_breakage": True, "fragment_strength_exponent": 2.0}),
    "fines_truncation": ({"smallest_fragment_mm": 1.0}, {"smallest_fragment_mm": 0.5}),
    "wall_friction": "not confirmable with the DEM config yet: the DEM has particle-wall "
                     "friction, but its coefficient is not a [bed] key of the study "
                     "configuration (no clean base without it)",
}

#: recording.toml keys (top level or a [bed] table) that set the confirming bed
_SETUP_KEYS = ("n_particles", "compression_mm", "compression_reference", "die_diameter_mm")
#: price of the switched-on mechanism in log-likelihood units (AIC of one parameter)
_MARGIN = 1.0
#: a category residual above this (in size) under the better arm: the DEM still misses
_ADEQUATE = 3.0


@dataclass
class DemConfirmation:
    """Result of :func:`confirm_with_dem`.

    Attributes
    ----------
    mechanism : str
        The diagnosis' named mechanism.
    verdict : str
        ``"confirmed"``, ``"not confirmed"`` or ``"not applicable"``.
    reason : str
        Why (numbers, or what is missing).
    loglik_base, loglik_mechanism : float
        Log-likelihood of the recorded after-sieve categories under the pooled DEM
        prediction of each arm (NaN when the arm did not run).
    gain, margin : float
        ``loglik_mechanism - loglik_base`` and the margin it must exceed.
    concentration : dict
        The fitted Dirichlet concentration of each arm.
    residuals : dict
        Per arm, per category: ``where``, ``observed``, ``expected`` (pooled fractions) and
        the standardized ``residual``.
    per_seed : list of dict
        ``seed``, ``arm``, ``loglik`` (or ``error``) and ``runtime_s`` of every DEM run.
    mapping : dict
        The ``[bed]`` overrides of each arm (or the reason there is none).
    bed : dict
        The ``[bed]`` settings shared by both arms (particles, compression, die, ...).
    seeds : list of int
    runtime_s : float
        Wall time of the confirmation (DEM runs included).
    """

    mechanism: str
    verdict: str
    reason: str
    loglik_base: float = float("nan")
    loglik_mechanism: float = float("nan")
    gain: float = float("nan")
    margin: float = float("nan")
    concentration: dict = field(default_factory=dict)
    residuals: dict = field(default_factory=dict)
    per_seed: list = field(default_factory=list)
    mapping: dict | str = field(default_factory=dict)
    bed: dict = field(default_factory=dict)
    seeds: list = field(default_factory=list)
    runtime_s: float = 0.0

    def to_dict(self) -> dict:
        """Plain dict (JSON-ready once cleaned of NaN by the report)."""
        return asdict(self)

    def summary_lines(self) -> list[str]:
        """Lines for :meth:`multiscale.diagnose.DiagnosisReport.summary`."""
        lines = [f"  DEM confirmation of {self.mechanism}: {self.verdict} ({self.reason})"]
        if np.isfinite(self.loglik_base):
            lines.append(f"    DEM loglik base {self.loglik_base:.2f}"
                         + (f"  with mechanism {self.loglik_mechanism:.2f}  gain "
                            f"{self.gain:+.2f} (margin {self.margin:.2f})"
                            if np.isfinite(self.loglik_mechanism) else "")
                         + f"  [{len(self.seeds)} seed(s), {self.runtime_s:.0f} s]")
        for arm, rows in self.residuals.items():
            worst = sorted(rows, key=lambda r: -abs(r["residual"]))[:3]
            lines.append(f"    {arm} residuals (largest): " + ", ".join(
                f"{r['where']} {r['residual']:+.1f}" for r in worst))
        for run in self.per_seed:
            if "error" in run:
                lines.append(f"    seed {run['seed']} ({run['arm']}) skipped: {run['error']}")
        return lines


# ---------------------------------------------------------------- scoring (no DEM)
def _recorded(recordings: dict, setup: dict):
    """The diagnosis' sieve component of the recordings (categories and counts)."""
    from multiscale.diagnose.sieve import SieveComponent

    return SieveComponent.from_recordings(recordings, setup)


def _dem_fractions(sieves: list, apertures: np.ndarray) -> np.ndarray:
    """Pooled DEM after-fractions on the recorded apertures, plus the unaccounted mass
    (floored as in the diagnosis' sieve model: the DEM keeps every kilogram)."""
    from multiscale.diagnose.sieve import _LOST_FLOOR
    from multiscale.sieves import regroup

    total = None
    for ds in sieves:
        ds = regroup(ds, apertures) if not np.array_equal(ds["aperture"].values, apertures) \
            else ds
        m = np.nan_to_num(np.asarray(ds["mass_retained"].values, dtype=float))
        total = m if total is None else total + m
    frac = total / total.sum()
    frac = np.append(frac, _LOST_FLOOR)
    return frac / frac.sum()


def score_dem_sieves(component, sieves: list) -> dict:
    """Score DEM sieve analyses against a sieve component's recorded after-categories.

    Parameters
    ----------
    component : SieveComponent
        Supplies ``counts`` (t, a + 1) and ``apertures`` (a,).
    sieves : list of xarray.Dataset
        DEM sieve analyses (``mass_retained`` on ``aperture``), pooled by mass.

    Returns
    -------
    dict
        ``loglik`` (sum over samples), ``concentration`` (ML), ``probs`` (a + 1,) and
        ``residuals`` (list of dict per category, :func:`locate.class_residuals`).
    """
    from multiscale.sieves import class_labels

    probs = _dem_fractions(sieves, component.apertures)
    a = fit_concentration(component.counts, probs)
    ll = float(np.sum(dirichlet_multinomial_loglik(component.counts, probs, a)))
    obs, exp, z = class_residuals(component.counts, probs, a)
    labels = class_labels(component.apertures) + ["unaccounted mass (before - after)"]
    res = [{"where": lab, "observed": float(o), "expected": float(e), "residual": float(zz)}
           for lab, o, e, zz in zip(labels, obs, exp, z, strict=True)]
    return {"loglik": ll, "concentration": a, "probs": probs, "residuals": res}


def verdict_from_scores(loglik_base: float, loglik_mechanism: float,
                        seed_gains=()) -> tuple[str, str, float]:
    """``(verdict, reason, margin)`` from the two arms' log-likelihoods.

    ``seed_gains``: per-seed paired gains; with two or more, their standard error widens the
    margin ``1 + 2 se``.
    """
    g = np.asarray(list(seed_gains), dtype=float)
    se = float(g.std(ddof=1) / np.sqrt(g.size)) if g.size >= 2 else 0.0
    margin = _MARGIN + 2.0 * se
    if not (np.isfinite(loglik_base) and np.isfinite(loglik_mechanism)):
        return "not applicable", "a DEM arm has no successful run", margin
    gain = loglik_mechanism - loglik_base
    if gain > margin:
        return ("confirmed", f"the DEM with the mechanism fits the recorded sieves better by "
                f"{gain:.2f} log-likelihood units (> margin {margin:.2f})", margin)
    return ("not confirmed", f"log-likelihood gain {gain:+.2f} of the DEM with the mechanism "
            f"is not above the margin {margin:.2f}", margin)


# ---------------------------------------------------------------- DEM runs
def _bed_settings(config: dict, setup: dict, recordings: dict) -> dict:
    bed = config["bed"]
    table = setup.get("bed", {}) if isinstance(setup.get("bed"), dict) else {}
    for key in _SETUP_KEYS:
        value = table.get(key, setup.get(key))
        if value is not None:
            bed[key] = value
    if "compression_mm" not in table and "compression_mm" not in setup:
        stages = [str(s) for s in recordings["sieve"]["stage"].values]
        after = "after" if "after" in stages else stages[-1]
        try:
            bed["compression_mm"] = float(after)
        except ValueError:
            bed["compression_mm"] = 5.0
    return bed


def _functions(folder: str | Path | None, material):
    """Strength and breakage of the folder's recordings, else the material's paper ones."""
    strength, breakage = material.strength(), None
    if folder is not None:
        from multiscale.calibrate import calibrate_folder

        try:
            cal = calibrate_folder(folder, n_boot=0)
        except MultiscaleError:
            cal = None
        if cal is not None and cal.strength_mle is not None:
            strength = cal.strength_mle.best.distribution
        if cal is not None and cal.breakage is not None:
            breakage = cal.breakage.fit.function
    return strength, breakage if breakage is not None else material.breakage()


def confirm_with_dem(report, recordings: dict, setup: dict | None = None,
                     seeds=(0, 1), base_config: dict | None = None,
                     folder: str | Path | None = None) -> DemConfirmation:
    """Re-run the bed DEM without and with the diagnosis' named mechanism and score both.

    Parameters
    ----------
    report : DiagnosisReport
        Its ``mechanism`` selects the mapping (module docstring).
    recordings : dict
        :func:`multiscale.recordings.read_recording_folder` output (needs ``"sieve"``).
    setup : dict, optional
        ``recording.toml``; default ``recordings["setup"]``.  ``n_particles``,
        ``compression_mm``, ``compression_reference``, ``die_diameter_mm`` (top level or a
        ``[bed]`` table) override the study configuration's bed.
    seeds : sequence of int
        DEM seeds; each runs both arms.
    base_config : dict, optional
        Study configuration; default ``load_config(material)`` of the recording's material
        when built in, else ``load_config("peppercorn")``.
    folder : path, optional
        Recording folder: strength and breakage are fitted from its crushing.csv /
        fragments.csv (:func:`multiscale.calibrate.calibrate_folder`); default
        ``report.recordings``.  Without them: the material's paper functions.

    Returns
    -------
    DemConfirmation
    """
    from multiscale.config import BUILTIN, load_config

    t0 = time.perf_counter()
    mechanism = report.mechanism
    setup = recordings.get("setup", {}) if setup is None else setup
    seeds = [int(s) for s in seeds]
    if "sieve" not in recordings:
        return DemConfirmation(mechanism, "not applicable", "no bed data (sieve.csv) to run "
                               "the bed DEM against", seeds=seeds)
    mapping = DEM_MAPPING.get(mechanism)
    if isinstance(mapping, str):
        return DemConfirmation(mechanism, "not applicable", mapping, mapping=mapping,
                               seeds=seeds)
    from dem.errors import DemError
    from multiscale import ensemble
    from multiscale.materials import get_material

    name = str(setup.get("material", "peppercorn"))
    config = copy.deepcopy(base_config) if base_config is not None else \
        load_config(name if name in BUILTIN else "peppercorn")
    material = get_material(config["study"]["material"] if name not in BUILTIN else name)
    bed = _bed_settings(config, setup, recordings)
    component = _recorded(recordings, setup)
    folder = folder if folder is not None else (report.recordings or None)
    strength, breakage = _functions(folder, material)
    arms = {"base": mapping[0], "mechanism": mapping[1]} if mapping is not None else \
        {"base": {}}
    sieves: dict[str, dict[int, object]] = {arm: {} for arm in arms}
    per_seed = []
    for seed in seeds:
        for arm, overrides in arms.items():
            cfg = copy.deepcopy(config)
            cfg["bed"].update(overrides)
            t = time.perf_counter()
            try:
                run = ensemble.run_bed(cfg, material, strength, breakage, seed)
            except DemError as err:
                per_seed.append({"seed": seed, "arm": arm, "error": f"{type(err).__name__}: "
                                 f"{err}", "runtime_s": time.perf_counter() - t})
                break  # skip this seed in every arm
            sieves[arm][seed] = run.sieve
            per_seed.append({"seed": seed, "arm": arm, "runtime_s": time.perf_counter() - t,
                             "loglik": score_dem_sieves(component, [run.sieve])["loglik"]})
    ok = [s for s in seeds if all(s in sieves[arm] for arm in arms)]
    scores = {arm: score_dem_sieves(component, [sieves[arm][s] for s in ok]) for arm in arms} \
        if ok else {}
    out = DemConfirmation(
        mechanism, "not applicable", "", per_seed=per_seed, seeds=ok,
        mapping={arm: dict(v) for arm, v in arms.items()},
        bed={k: bed[k] for k in ("n_particles", "compression_mm", "compression_reference",
                                 "die_diameter_mm", "smallest_fragment_mm",
                                 "secondary_breakage", "fragment_strength_exponent")},
        concentration={arm: s["concentration"] for arm, s in scores.items()},
        residuals={arm: s["residuals"] for arm, s in scores.items()})
    if scores:
        out.loglik_base = scores["base"]["loglik"]
    if mapping is None:
        out.reason = (f"{mechanism} is not a mechanism of the bed data; the base DEM is "
                      "scored for reference" if ok else "every DEM run failed")
    elif not ok:
        out.reason = "every seed failed in a DEM arm"
    else:
        out.loglik_mechanism = scores["mechanism"]["loglik"]
        out.gain = out.loglik_mechanism - out.loglik_base
        ll = {(r["seed"], r["arm"]): r["loglik"] for r in per_seed if "loglik" in r}
        gains = [ll[(s, "mechanism")] - ll[(s, "base")] for s in ok]
        out.verdict, out.reason, out.margin = verdict_from_scores(
            out.loglik_base, out.loglik_mechanism, gains)
        best = "mechanism" if out.gain > 0 else "base"
        worst = max(scores[best]["residuals"], key=lambda r: abs(r["residual"]))
        if abs(worst["residual"]) > _ADEQUATE:
            out.reason += (f"; but the better DEM arm ({best}) still misses the recording: "
                           f"{worst['where']} residual {worst['residual']:+.1f}")
    out.runtime_s = time.perf_counter() - t0
    return out
