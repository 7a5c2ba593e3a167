"""The main job: a study runs the paper's whole chain and leaves an archive, figures and a table.

Order of operations (each stage reports its progress; ``--quick`` makes every stage small)::

    config      = load_config(NAME | FILE)                    # multiscale.config
    recordings  = built-in or --recordings DIR                # multiscale.recordings
    fits        = calibrate_folder(recordings)                # strength (Eq 3), breakage (Eq 4), E
    single      = single-particle DEM checks                  # break force = strength, Fig 9
    bed         = bed DEM with break events (N seeds: dask)   # multiscale.ensemble
    pbm         = PBM on the bed's force model and stress     # multiscale.coupling, pbm
    comparison  = experiment x DEM x PBM (x paper)            # multiscale.compare
    archive     = results/<study>/<study>.nc (atomic)         # multiscale.archive
    figures     = results/<study>/*.png                       # multiscale.figures
    summary     = a table in the terminal

The built-in bed recording (sieve analyses and bed curves) is synthetic: the paper prints no
sieve numbers. It was made by ``studies/make_bed_recording.py`` from a richer simulation than
the default study (see that script); its metadata says so.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale import archive, figures
from multiscale.calibrate import Calibration, calibrate_folder
from multiscale.compare import curve_comparison, sieve_comparison
from multiscale.config import load_config
from multiscale.errors import MultiscaleError
from multiscale.interrupt import StopRequest, StudyInterrupted
from multiscale.materials import get_material
from multiscale.recordings import builtin_recordings, read_recording_folder
from multiscale.sieves import FIG13_APERTURES, regroup, sieve_fractions

__all__ = ["StudyResult", "run_study", "show_archive"]


def _say(message: str) -> None:
    print(f"[multiscale] {message}", flush=True)


@dataclass
class StudyResult:
    """What a study leaves behind: the archive, the figures and the summary numbers."""

    name: str
    output_dir: Path
    archive_path: Path
    figures: list[Path]
    numbers: dict
    table: str
    timings: dict = field(default_factory=dict)

    def summary(self) -> str:
        lines = [self.table, "", f"archive: {self.archive_path}"]
        lines += [f"figure:  {p}" for p in self.figures]
        lines.append("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.timings.items()))
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {"name": self.name, "archive": os.fspath(self.archive_path),
                "figures": [os.fspath(p) for p in self.figures], "numbers": self.numbers,
                "timings": self.timings}


def _recordings_folder(config: dict, recordings: os.PathLike | str | None) -> Path:
    if recordings is not None:
        return Path(recordings)
    source = config["study"]["recordings"]
    if source == "builtin":
        return builtin_recordings(config["study"]["material"])
    return Path(source)


def _experiment_sieve(data: dict) -> xr.Dataset | None:
    """The recorded product's sieve analysis ('after' stage, mean over tests) if recorded."""
    if "sieve" not in data:
        return None
    frac = sieve_fractions(data["sieve"])
    stages = [str(s) for s in frac["stage"].values]
    if "after" not in stages:
        return None
    return frac.sel(stage="after")


def run_study(study: str | os.PathLike, output: os.PathLike | str | None = None,
              quick: bool = False, recordings: os.PathLike | str | None = None,
              realisations: int = 1, scheduler: str | None = None,
              seed: int | None = None, resume: bool = False) -> StudyResult:
    """Run a study (built-in name or TOML file); see the module docstring for the stages.

    Parameters
    ----------
    study : str or path-like
        ``peppercorn`` or a TOML file.
    output : path-like, optional
        Output directory (default ``results/<name>/`` under the current directory).
    quick : bool
        The small, fast variant (``[quick]`` overrides).
    recordings : path-like, optional
        A recording folder replacing the built-in one.
    realisations : int
        DEM seeds of the bed, run in parallel with dask.distributed when > 1.
    scheduler : str, optional
        Address of an existing dask scheduler (default: a LocalCluster).
    seed : int, optional
        Overrides the study's seed.
    resume : bool
        Continue each bed realisation from its newest valid checkpoint in
        ``<output>/checkpoints/`` (a fresh start where there is none).
    """
    t_start = time.perf_counter()
    config = load_config(study, quick=quick)
    if seed is not None:
        config["study"]["seed"] = int(seed)
    if realisations < 1:
        raise MultiscaleError("--realisations must be >= 1")
    name = config["study"]["name"] + ("_quick" if quick else "")
    out_dir = Path(output) if output is not None else Path("results") / name
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoints = out_dir / "checkpoints"
    if resume:
        _say(f"resuming from the checkpoints in {checkpoints}" if checkpoints.is_dir()
             else f"no checkpoints in {checkpoints}: starting afresh")
    elif checkpoints.is_dir():
        shutil.rmtree(checkpoints)
        _say(f"removed the checkpoints of an earlier, unfinished run in {checkpoints} "
             "(--resume continues such a run)")
    again = _resume_command(study, output, quick, recordings, realisations, scheduler, seed)
    with StopRequest(checkpoints / "STOP") as stop:
        result = _run_stages(config, name, out_dir, recordings, realisations, scheduler,
                             checkpoints, stop, again, t_start)
    shutil.rmtree(checkpoints, ignore_errors=True)  # the archive holds everything now
    return result


def _resume_command(study, output, quick, recordings, realisations, scheduler, seed) -> str:
    words = ["multiscale", "study", os.fspath(study), "--resume"]
    if output is not None:
        words += ["--output", os.fspath(output)]
    if quick:
        words.append("--quick")
    if recordings is not None:
        words += ["--recordings", os.fspath(recordings)]
    if realisations != 1:
        words += ["--realisations", str(realisations)]
    if scheduler:
        words += ["--scheduler", scheduler]
    if seed is not None:
        words += ["--seed", str(seed)]
    return " ".join(shlex.quote(w) for w in words)


def _check_stop(stop: StopRequest, again: str, where: str) -> None:
    if stop():
        raise StudyInterrupted(f"stopped on request {where}; nothing half-written is left. "
                               f"Continue with:\n  {again}", exit_code=stop.exit_code)


def _run_stages(config: dict, name: str, out_dir: Path, recordings, realisations: int,
                scheduler, checkpoints: Path, stop: StopRequest, again: str,
                t_start: float) -> StudyResult:
    """The stages of :func:`run_study` (module docstring), checking for a stop request."""
    from dem.errors import CheckpointError, DemError, RunInterrupted
    from multiscale import ensemble

    seed0 = int(config["study"]["seed"])
    timings: dict[str, float] = {}
    material = get_material(config["study"]["material"])

    # -- recordings and fits ----------------------------------------------------------
    t0 = time.perf_counter()
    folder = _recordings_folder(config, recordings)
    _say(f"fitting the comminution functions from {folder}")
    data = read_recording_folder(folder)
    cal = calibrate_folder(folder, seed=seed0, n_boot=int(config["fit"]["n_boot"]))
    if cal.strength_mle is None or cal.breakage is None:
        raise MultiscaleError(f"{folder}: a study needs crushing.csv and fragments.csv")
    method = config["fit"]["strength_method"]
    strength = (cal.strength_mle if method == "mle" else cal.strength_lsq).best.distribution
    breakage = cal.breakage.fit.function
    timings["fit"] = time.perf_counter() - t0

    # -- single-particle DEM checks -----------------------------------------------------
    t0 = time.perf_counter()
    _say(f"single-particle DEM checks ({config['single']['n_particles']} particles)")
    single = ensemble.single_particle_checks(config, material, strength, breakage, seed0)
    timings["single"] = time.perf_counter() - t0

    # -- bed DEM ----------------------------------------------------------------------------
    t0 = time.perf_counter()
    seeds = [seed0 + k for k in range(realisations)]
    _say(f"bed DEM: {config['bed']['n_particles']} particles, "
         f"{config['bed']['compression_mm']} mm, {len(seeds)} realisation(s)")
    _check_stop(stop, again, "before the bed DEM")
    try:
        beds = ensemble.run_beds(config, material, strength, breakage, seeds,
                                 scheduler=scheduler, checkpoint_root=checkpoints, stop=stop)
    except RunInterrupted as exc:
        raise StudyInterrupted(f"{exc}. Continue with:\n  {again}",
                               exit_code=stop.exit_code) from exc
    except CheckpointError as exc:
        raise MultiscaleError(f"cannot resume: {exc}") from exc
    except DemError as exc:
        raise MultiscaleError(f"the bed DEM stopped: {exc}") from exc
    timings["bed"] = time.perf_counter() - t0
    _check_stop(stop, again, "after the bed DEM (its checkpoints are complete)")

    # -- PBM calibrated on the first realisation -------------------------------------
    t0 = time.perf_counter()
    _say("PBM on the DEM's force model and stress path")
    pbm_run = ensemble.pbm_from_bed(beds[0], config, strength, breakage)
    timings["pbm"] = time.perf_counter() - t0

    # -- comparison -------------------------------------------------------------------------
    experiment = _experiment_sieve(data)
    dem_sieves = xr.concat([b.sieve for b in beds], dim="realisation")
    sources = {}
    if experiment is not None:
        sources["experiment"] = experiment
    sources["dem"] = dem_sieves
    sources["pbm"] = pbm_run.sieve
    comparison = sieve_comparison(sources, spread={"dem": dem_sieves})
    fig13 = sieve_comparison({k: regroup(v, FIG13_APERTURES) for k, v in sources.items()},
                             spread={"dem": regroup(dem_sieves, FIG13_APERTURES)})
    curves = {"dem": (beds[0].curve_displacement,
                      np.array([np.interp(beds[0].curve_displacement, b.curve_displacement,
                                          b.curve_force) for b in beds]))}
    if "bed_curve" in data:
        bc = data["bed_curve"]
        for test in np.unique(bc["test_id"].values):
            sel = bc["test_id"].values == test
            curves[f"experiment {test}"] = (bc["displacement"].values[sel],
                                            bc["force"].values[sel])
    curve_cmp = curve_comparison(curves)

    # -- numbers and table ------------------------------------------------------------
    numbers = _numbers(cal, single, beds, pbm_run, comparison, material)
    table = _table(name, cal, numbers, fig13, config)

    # -- archive --------------------------------------------------------------------------
    t0 = time.perf_counter()
    groups = {f"recordings/{k}": v for k, v in data.items() if isinstance(v, xr.Dataset)}
    groups.update({f"fits/{k}": v for k, v in cal.datasets().items()})
    groups["dem/single"] = single.dataset
    for k, b in enumerate(beds):
        groups[f"dem/bed_{k}"] = b.dataset
    groups["dem/bed_0_contacts"] = beds[0].contacts
    groups["pbm/prediction"] = pbm_run.dataset
    groups["pbm/force_model"] = pbm_run.force_statistics.dataset
    groups["comparison/sieve"] = comparison
    groups["comparison/sieve_fig13"] = fig13
    groups["comparison/bed_curve"] = curve_cmp
    groups["comparison/broken"] = _broken_comparison(numbers)
    attrs = archive.provenance(config, seed0)
    attrs.update(title=f"multiscale study {name}", realisations=len(seeds),
                 friction_coefficient=float(config["contact"]["friction_particle"]),
                 wall_friction_coefficient=float(config["contact"]["friction_wall"]),
                 friction_source="ASSUMPTION (the paper gives none)",
                 density_kg_m3=ensemble._density(material, config),
                 density_source=material.density_source,
                 recordings=os.fspath(folder), summary_numbers=json.dumps(numbers, default=float))
    _check_stop(stop, again, "before the archive was written")
    archive_path = archive.write_archive(groups, out_dir / f"{name}.nc", attrs)
    timings["archive"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    paths = draw_figures(groups, out_dir, cal)
    timings["figures"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    return StudyResult(name, out_dir, archive_path, paths, numbers, table, timings)


def _broken_comparison(numbers: dict) -> xr.Dataset:
    """Original particles broken after the compression, per source (the paper has a number)."""
    dem = np.asarray(numbers["dem_broken"], dtype=float)
    values = [dem.mean(), numbers["pbm_broken"], float(numbers["paper_broken"])]
    sd = [dem.std(ddof=1) if dem.size > 1 else np.nan, np.nan, np.nan]
    return xr.Dataset(
        {"n_broken": ("source", np.array(values),
                      {"units": "1", "long_name": "original particles broken"}),
         "n_broken_sd": ("source", np.array(sd),
                         {"units": "1", "long_name": "standard deviation over DEM realisations"})},
        coords={"source": ("source", ["dem", "pbm", "paper"],
                           {"long_name": "source of the number"})},
        attrs={"paper_reference": "Singh et al.: 43 of ~300 broken in BGU-DEM after 5 mm"})


def _numbers(cal: Calibration, single, beds, pbm_run, comparison, material) -> dict:
    lsq = cal.strength_lsq.best
    broken = [b.n_broken for b in beds]
    out = {
        "a_lsq": lsq.params["a"], "b_lsq": lsq.params["b"], "r2_lsq": lsq.r2,
        "a_mle": cal.strength_mle.best.params["a"], "b_mle": cal.strength_mle.best.params["b"],
        "c_mean": cal.breakage.fit.c_mean, "c_min": cal.breakage.fit.c_range[0],
        "c_max": cal.breakage.fit.c_range[1],
        "paper_a": material.logistic_a, "paper_b": material.logistic_b,
        "paper_r2": material.logistic_r2, "paper_c_mean": material.c_mean,
        "single_break_force_error_max": single.max_relative_error,
        "dem_broken_mean": float(np.mean(broken)), "dem_broken": broken,
        "dem_broken_from_bulk_surface": [b.n_broken_from_bulk_surface for b in beds],
        "paper_broken": 43, "pbm_broken": pbm_run.n_broken,
        "dem_fines_mass_fraction": float(np.mean([b.fines_fraction for b in beds])),
        "force_model_alpha": pbm_run.force_statistics.alpha,
        "force_model_size_exponent": pbm_run.force_statistics.size_exponent,
    }
    if "experiment" in comparison["source"].values:
        res = comparison["residual"].sel(source="dem").values
        out["dem_minus_experiment"] = {str(c): float(r) for c, r in
                                       zip(comparison["size_class"].values, res, strict=True)}
    return out


def _table(name, cal, numbers, fig13, config) -> str:
    b = config["bed"]
    head = (f"bed ({b['n_particles']} particles, {b['compression_mm']:g} mm after first "
            "contact)")
    lines = [f"study {name}", "", cal.table(), "",
             f"{head:<50}ours        paper",
             f"  particles broken (DEM, from first contact)    {numbers['dem_broken_mean']:>8.1f}"
             f"    {numbers['paper_broken']:>6d}",
             f"  broken counted from the bulk surface          "
             f"{np.mean(numbers['dem_broken_from_bulk_surface']):>8.1f}",
             f"  particles broken (PBM)                        {numbers['pbm_broken']:>8.1f}",
             f"  load factor alpha (DEM -> PBM)                "
             f"{numbers['force_model_alpha']:>8.3f}",
             "", "sieve analysis after compression (mass %), Fig 13 classes"]
    sources = [str(s) for s in fig13["source"].values]
    lines.append("  class (mm)   " + "".join(f"{s:>12}" for s in sources))
    for k, label in enumerate(fig13["size_class"].values):
        row = "".join(f"{fig13['mass_fraction'].values[j, k] * 100:>12.2f}"
                      for j in range(len(sources)))
        lines.append(f"  {str(label):<13}{row}")
    return "\n".join(lines)


def draw_figures(groups: dict, out_dir: Path, cal: Calibration | None = None) -> list[Path]:
    """Every figure of a study from its archive groups (also used by ``multiscale show``)."""
    from multiscale import ensemble

    paths = []
    if cal is None and ("recordings/crushing" in groups or "recordings/fragments" in groups):
        # redraw from the archived recordings (the fits are deterministic without bootstrap)
        from multiscale.calibrate import fit_breakage_dataset, fit_strength_dataset

        cal = Calibration("archive", None)
        if "recordings/crushing" in groups:
            cal.strength_lsq = fit_strength_dataset(groups["recordings/crushing"], "logistic",
                                                    "lsq", n_boot=0)
        if "recordings/fragments" in groups:
            cal.breakage = fit_breakage_dataset(groups["recordings/fragments"])
    if cal is not None:
        if cal.strength_lsq is not None:
            paths.append(figures.strength_figure(cal.strength_lsq, out_dir / "fig04_strength.png"))
        if cal.breakage is not None:
            paths.append(figures.breakage_figure(cal.breakage, out_dir / "fig06_breakage.png"))
    paths += ensemble.dem_figures(groups, out_dir)
    if "comparison/sieve_fig13" in groups:
        paths.append(figures.sieve_figure(groups["comparison/sieve_fig13"],
                                          out_dir / "fig13_sieve.png"))
    if "comparison/bed_curve" in groups:
        paths.append(figures.bed_curve_figure(groups["comparison/bed_curve"],
                                              out_dir / "bed_force_displacement.png"))
    return paths


def show_archive(path: os.PathLike | str, figures_dir: os.PathLike | str | None = None) -> str:
    """Summary of a study archive; its figures are redrawn into ``figures_dir``.

    A readable netCDF file that is not a study archive (no JSON ``summary_numbers``, groups
    without the variables a study writes) is refused with :class:`MultiscaleError`."""
    groups, attrs = archive.read_archive(path)
    try:
        numbers = json.loads(attrs.get("summary_numbers", "{}"))
    except (json.JSONDecodeError, TypeError) as exc:
        raise MultiscaleError(f"{path}: not a study archive (attribute summary_numbers is "
                              f"not JSON: {exc})") from exc
    if not isinstance(numbers, dict):
        raise MultiscaleError(f"{path}: not a study archive (summary_numbers is not a table)")
    try:
        return _show(path, groups, attrs, numbers, figures_dir)
    except (KeyError, ValueError, IndexError) as exc:  # a group without the study's variables
        raise MultiscaleError(f"{path}: not a study archive (its groups lack what a study "
                              f"writes: {type(exc).__name__} {exc})") from exc


def _show(path, groups: dict, attrs: dict, numbers: dict, figures_dir) -> str:
    lines = [f"{attrs.get('title', 'archive')} ({path})",
             f"  created {attrs.get('created')}, package {attrs.get('package_version')}, "
             f"git {attrs.get('git_revision')}, seed {attrs.get('seed')}",
             "  groups: " + ", ".join(sorted(groups))]
    for key, value in numbers.items():
        if isinstance(value, float):
            lines.append(f"  {key:<36}{value:.4g}")
        elif not isinstance(value, dict):
            lines.append(f"  {key:<36}{value}")
    if "comparison/sieve_fig13" in groups:
        cmp_ = groups["comparison/sieve_fig13"]
        lines.append("  sieve after compression (mass %):")
        for src in cmp_["source"].values:
            vals = " ".join(f"{v * 100:6.2f}" for v in cmp_["mass_fraction"].sel(source=src).values)
            lines.append(f"    {str(src):<12}{vals}")
    out_dir = Path(figures_dir) if figures_dir else Path(path).with_suffix("")
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = draw_figures(groups, out_dir)
    lines += [f"  figure: {p}" for p in paths]
    return "\n".join(lines)
