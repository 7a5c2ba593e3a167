"""DEM and PBM runs of a study: single-particle checks, bed realisations (dask), the PBM.

The functions here take the fitted comminution objects (the same ones for the DEM and the
PBM) and a study configuration (:mod:`multiscale.config`), and return small picklable records
(:class:`SingleChecks`, :class:`BedRun`, :class:`PBMRun`) holding xarray Datasets, so that
bed realisations can run on dask.distributed workers (``--realisations N``; a LocalCluster by
default, ``--scheduler ADDRESS`` for an existing cluster).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from multiscale.coupling import ForceStatistics, contact_force_statistics
from multiscale.sieves import DEFAULT_APERTURES, sieve_analysis

__all__ = ["BedRun", "PBMRun", "SingleChecks", "pbm_from_bed", "run_beds",
           "single_particle_checks"]


def _contact_model(material, config: dict | None = None):
    """The DEM contact model: the material's elasticity with the ``[contact]`` section's
    density, restitution and friction (the material's own values where it is absent)."""
    import dataclasses

    from dem.contact import ContactModel

    c = (config or {}).get("contact", {})
    particle = dataclasses.replace(material.elastic(), density=_density(material, config))
    kw = {name: float(c[key]) for name, key in (
        ("restitution_pp", "restitution_particle"), ("restitution_pw", "restitution_wall"),
        ("friction_pp", "friction_particle"), ("friction_pw", "friction_wall")) if key in c}
    return ContactModel(particle=particle, **kw)


def apertures(config: dict | None) -> np.ndarray:
    """Sieve apertures of a study (m, descending, pan 0 last) from ``sieve.apertures_mm``."""
    mm = (config or {}).get("sieve", {}).get("apertures_mm")
    if mm is None:
        return np.asarray(DEFAULT_APERTURES)
    return np.append(np.sort(np.asarray(mm, dtype=float))[::-1] * 1e-3, 0.0)


def _density(material, config: dict | None) -> float:
    """Particle density (kg/m^3): ``contact.density_kg_m3``, else the material's."""
    return float((config or {}).get("contact", {}).get("density_kg_m3", material.density))


def _breakage_model(config: dict, strength, breakage, seed: int, secondary: bool | None = None):
    from dem.breakage import BreakageModel

    bed = config["bed"]
    return BreakageModel(strength, breakage, d_min=float(bed["smallest_fragment_mm"]) * 1e-3,
                         criterion=bed["criterion"], seed=int(seed),
                         secondary=bool(bed["secondary_breakage"] if secondary is None
                                        else secondary),
                         fragment_size_exponent=float(bed["fragment_strength_exponent"]))


# ----------------------------------------------------------------------------- single
@dataclass
class SingleChecks:
    """Single-particle DEM breaks (paper Figs 7-9): break force against assigned strength."""

    dataset: xr.Dataset
    max_relative_error: float
    fragment_ratio: np.ndarray
    fragment_mass: np.ndarray
    c: float


def single_particle_checks(config: dict, material, strength, breakage, seed: int) -> SingleChecks:
    """Crush ``single.n_particles`` particles one by one (sizes uniform over Table 2's range).

    Each run stops shortly after the primary break; the dataset holds, per particle, the
    drawn strength, the force at which it broke, the platen force then and its fragments'
    count, and the pooled fragment sizes relative to ``d_max`` for Fig 9.
    """
    from dem.breakage import crush_until_break

    n = int(config["single"]["n_particles"])
    speed = float(config["single"]["platen_speed_m_s"])
    rng = np.random.default_rng(seed)
    lo, hi = material.size_range
    diameters = rng.uniform(lo, hi, n)
    contact = _contact_model(material, config)
    rows = {k: np.full(n, np.nan) for k in ("strength", "break_force", "platen_force_at_break",
                                            "break_displacement", "n_fragments", "fines_mass")}
    ratios, masses = [], []
    for k, d in enumerate(diameters):
        model = _breakage_model(config, strength, breakage, seed + 1000 + k, secondary=False)
        info = crush_until_break(model, float(d), contact=contact, speed=speed)
        for key in ("strength", "break_force", "platen_force_at_break", "break_displacement",
                    "fines_mass"):
            rows[key][k] = info[key]
        rows["n_fragments"][k] = len(info["diameters"])
        if info["broken"] and len(info["diameters"]):
            d_max = float(np.max(info["diameters"]))  # the break's largest fragment (Fig 9)
            ratios.append(np.append(info["diameters"] / d_max, 0.0))
            masses.append(np.append(info["masses"], info["fines_mass"]))
    err = np.abs(rows["break_force"] - rows["strength"]) / rows["strength"]
    meta = {"strength": ("N", "strength drawn for the particle"),
            "break_force": ("N", "largest normal contact force when it broke"),
            "platen_force_at_break": ("N", "platen force in the break step"),
            "break_displacement": ("m", "platen travel after contact at the break"),
            "n_fragments": ("1", "fragments above the smallest simulated size"),
            "fines_mass": ("kg", "mass below the smallest simulated size")}
    ds = xr.Dataset(
        {k: ("particle", v, {"units": meta[k][0], "long_name": meta[k][1]})
         for k, v in rows.items()},
        coords={"particle": ("particle", np.arange(n), {"long_name": "single-particle run"}),
                "diameter": ("particle", diameters, {"units": "m",
                                                     "long_name": "particle diameter"})},
        attrs={"platen_speed_m_s": speed, "material": material.name,
               "breakage_c": float(breakage.c), "dmax_ratio": float(breakage.dmax_ratio)},
    )
    ds["relative_error"] = ("particle", err, {"units": "1", "long_name":
                                              "|break force - strength| / strength"})
    ratio = np.concatenate(ratios) if ratios else np.zeros(0)
    mass = np.concatenate(masses) if masses else np.zeros(0)
    ds["fragment_ratio"] = ("fragment", ratio, {"units": "1", "long_name":
                                                "fragment d / d_max (fines at 0), pooled"})
    ds["fragment_mass"] = ("fragment", mass, {"units": "kg", "long_name": "fragment mass"})
    return SingleChecks(ds, float(np.nanmax(err)) if n else math.nan, ratio, mass,
                        float(breakage.c))


# ----------------------------------------------------------------------------- PBM
@dataclass
class PBMRun:
    """A PBM prediction on a DEM bed's force model and stress path."""

    dataset: xr.Dataset
    sieve: xr.Dataset
    force_statistics: ForceStatistics
    n_broken: float


def pbm_from_bed(bed: BedRun, config: dict, strength, breakage,
                 force_statistics: ForceStatistics | None = None,
                 compression: float | None = None) -> PBMRun:
    """Predict the bed's sieve shift with the PBM on the DEM run's force model and stress.

    Parameters
    ----------
    bed : BedRun
        Supplies the feed (particles before compression), the platen force along the
        displacement and (unless ``force_statistics`` is given) the contact forces.
    force_statistics : ForceStatistics, optional
        A force model calibrated on another run (the cross-check); default: this run's.
    compression : float, optional
        Predict up to this displacement after first contact (m); default the run's end.
    """
    from multiscale.comminution.selection import Selection
    from pbm import CompressionModel, SizeGrid, StressPath

    die = float(config["bed"]["die_diameter_mm"]) * 1e-3
    stats = force_statistics or contact_force_statistics(bed.contacts, bed.dataset, die)
    grid = SizeGrid.sieves(bed.apertures[:-1], top=8.0e-3).refine(4)
    feed = grid.bin(bed.feed_diameter, bed.feed_mass)
    x, f = bed.curve_displacement, bed.curve_force
    end = float(x[-1]) if compression is None else float(compression)
    keep = (x >= 0) & (x <= end + 1e-12)
    path = StressPath.from_force(x[keep], f[keep], math.pi * die**2 / 4,
                                 n_stages=int(config["pbm"]["n_stages"]))
    model = CompressionModel(grid, Selection(strength, stats.force_model()), breakage)
    result = model.predict(feed, path)
    ds = result.to_dataset(density=bed.density)
    from pbm import regroup

    on_sieves = regroup(ds, bed.apertures)
    sieve = on_sieves[["mass_retained", "mass_fraction", "cumulative_passing"]].isel(
        displacement=-1, drop=True)
    feed_classes = grid.bin(bed.feed_diameter) > 0
    n_broken = float(ds["n_broken"].isel(displacement=-1).values[feed_classes].sum())
    return PBMRun(ds, sieve, stats, n_broken)


# ----------------------------------------------------------------------------- bed
@dataclass
class BedRun:
    """One DEM realisation of the bed with break events."""

    seed: int
    dataset: xr.Dataset
    contacts: xr.Dataset
    sieve: xr.Dataset
    sieve_before: xr.Dataset
    feed_diameter: np.ndarray
    feed_mass: np.ndarray
    curve_displacement: np.ndarray
    curve_force: np.ndarray
    n_broken: int
    n_broken_from_bulk_surface: int
    fines_fraction: float
    density: float
    apertures: np.ndarray = field(default_factory=lambda: np.asarray(DEFAULT_APERTURES))


def run_beds(config: dict, material, strength, breakage, seeds: list[int],
             scheduler: str | None = None, checkpoint_root: os.PathLike | str | None = None,
             stop=None) -> list[BedRun]:
    """Run one bed realisation per seed; in parallel on dask.distributed when more than one.

    ``checkpoint_root``: each realisation checkpoints into ``<root>/bed_<seed>/`` and
    continues from its newest checkpoint there. A realisation whose worker dies is run again
    by dask (up to its ``allowed-failures``) from that checkpoint, so the result is the same;
    if dask gives up, :class:`~multiscale.errors.MultiscaleError` says which seed was lost.
    Only finished realisations are returned - never a partial one. ``stop``: a
    :class:`multiscale.interrupt.StopRequest` (workers watch its stop file); on a request
    every realisation checkpoints and :class:`dem.errors.RunInterrupted` is raised.
    """
    from pathlib import Path

    from dem.errors import RunInterrupted
    from multiscale.errors import MultiscaleError

    def where(seed):
        return None if checkpoint_root is None else Path(checkpoint_root) / f"bed_{seed}"

    if len(seeds) == 1:
        return [run_bed(config, material, strength, breakage, seeds[0],
                        checkpoint_dir=where(seeds[0]), stop=stop)]
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover - extra not installed
        raise MultiscaleError("--realisations > 1 needs dask.distributed: "
                              "pip install 'multiscale-breakage[ensemble]'") from exc
    from multiscale.interrupt import children_ignore_sigint, stop_file_exists

    worker_stop = (stop_file_exists(stop.stop_file)
                   if stop is not None and stop.stop_file is not None else None)
    if scheduler:
        client = Client(scheduler)
        cluster = None
    else:
        workers = min(len(seeds), os.cpu_count() or 1)
        with children_ignore_sigint():
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0")
        client = Client(cluster)
    try:
        futures = {client.submit(_run_bed_task, config, material, strength, breakage, s,
                                 where(s), worker_stop, pure=False): s for s in seeds}
        from dem.progress import progress_iter

        done, interrupted = {}, []
        for fut in progress_iter(as_completed(futures), len(futures), "bed realisations",
                                 "realisation", leave=False):
            seed = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:
                if type(exc).__name__ != "KilledWorker":
                    raise
                raise MultiscaleError(
                    f"bed realisation seed {seed} was lost: its dask worker died repeatedly "
                    f"({exc}); no partial result is used - rerun with --resume to continue "
                    f"from its checkpoints") from exc
            if isinstance(result, RunInterrupted):
                interrupted.append(result)
            else:
                done[seed] = result
        if interrupted:
            first = interrupted[0]
            raise RunInterrupted(f"{len(interrupted)} of {len(seeds)} realisation(s) stopped "
                                 f"on request ({first})", first.checkpoint, first.time)
        return [done[s] for s in seeds]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_bed_task(config, material, strength, breakage, seed, checkpoint_dir, stop):
    """:func:`run_bed` on a dask worker; a stop request comes back as a value (the
    :class:`~dem.errors.RunInterrupted`), not as a failed task with a logged traceback."""
    from dem.errors import RunInterrupted

    try:
        return run_bed(config, material, strength, breakage, seed, progress=False,
                       checkpoint_dir=checkpoint_dir, stop=stop)
    except RunInterrupted as exc:
        return exc


def _cumulative_fines(ds: xr.Dataset, t: float) -> float:
    if "event_time" not in ds:
        return 0.0
    sel = ds["event_time"].values <= t + 1e-12
    return float(ds["fines_mass"].values[sel].sum())


def _state_at(contacts: xr.Dataset, t: float) -> xr.Dataset:
    """The particles of the record nearest ``t`` (one row per particle: two outputs at the
    same time, e.g. the end of settling and the start of compression, count once)."""
    times = contacts["time"].values
    rows = np.nonzero(times == times[np.argmin(np.abs(times - t))])[0]
    ids = contacts["particle_id"].values[rows]
    _, last = np.unique(ids[::-1], return_index=True)
    return contacts.isel(record=np.sort(rows[::-1][last]))


def _sieve_at_time(ds: xr.Dataset, contacts: xr.Dataset, density: float, t: float,
                   apertures_m=DEFAULT_APERTURES):
    """Sieve analysis of the particle record nearest ``t`` plus the fines reservoir then."""
    state = _state_at(contacts, t)
    d = state["diameter"].values
    return sieve_analysis(d, density * np.pi / 6.0 * d**3,
                          fines_mass=_cumulative_fines(ds, float(state["time"].values[0])),
                          apertures=apertures_m)


def bed_sieve_at(run: BedRun, displacement: float) -> xr.Dataset:
    """Sieve analysis of a bed realisation at a platen displacement after first contact (m)."""
    ds = run.dataset
    t = float(np.interp(displacement, ds["displacement"].values, ds["time"].values))
    return _sieve_at_time(ds, run.contacts, run.density, t, run.apertures)


def _broken_by(ds: xr.Dataset, displacement: float) -> int:
    if "event_time" not in ds:
        return 0
    disp = np.interp(ds["event_time"].values, ds["time"].values, ds["displacement"].values)
    return int(np.sum((ds["parent_generation"].values == 0) & (disp <= displacement)))


def broken_by(run: BedRun, displacement: float) -> int:
    """Original particles broken by a platen displacement after first contact (m)."""
    return _broken_by(run.dataset, displacement)


def run_bed(config: dict, material, strength, breakage, seed: int,
            count_from_bulk_surface: bool = True, progress: bool | None = None,
            checkpoint_dir: os.PathLike | str | None = None, stop=None) -> BedRun:
    """One bed realisation: insert, settle, compress with break events (paper Figs 10-13).

    The platen descends until ``bed.compression_mm`` past first contact and, with
    ``count_from_bulk_surface``, as far below the bulk surface, so that the number broken is
    known against both references; the sieve analysis and the force curve are taken at
    ``compression_mm`` past first contact (the paper's definition) or below the bulk surface
    (``bed.compression_reference = "bulk_surface"``, a levelled bed). ``progress``: a tqdm
    bar per DEM phase (None: when the phase looks longer than a few seconds).

    ``checkpoint_dir``: write checkpoints there (every ``bed.checkpoint_interval_s`` simulated
    seconds and at the end of settling and compression) and, if it already holds a valid
    one of this realisation, continue from the newest - bit-identically. ``stop``: a callable
    asked after every event; true writes a checkpoint and raises
    :class:`dem.errors.RunInterrupted`.
    """
    from dem.scenarios import bed as dem_bed

    b = config["bed"]
    compression = float(b["compression_mm"]) * 1e-3
    die = float(b["die_diameter_mm"]) * 1e-3
    model = _breakage_model(config, strength, breakage, seed)
    checkpoint = resume = None
    if checkpoint_dir is not None:
        from dem.checkpoint import Checkpointer, newest_checkpoint

        resume = newest_checkpoint(checkpoint_dir)
        checkpoint = Checkpointer(checkpoint_dir, interval=float(b["checkpoint_interval_s"]),
                                  stop_requested=stop)
    ds, sim = dem_bed(
        n_particles=int(b["n_particles"]), d_min=float(b["d_min_mm"]) * 1e-3,
        d_max=float(b["d_max_mm"]) * 1e-3, cylinder_radius=die / 2, compression=compression,
        speed=float(b["platen_speed_m_s"]), dt=float(b["time_step_s"]),
        contact=_contact_model(material, config), seed=int(seed),
        output_interval=float(b["output_interval_s"]), record_contacts=True,
        progress=progress, breakage=model, speed_limit=float(b["speed_limit_m_s"]),
        below_bulk=count_from_bulk_surface or b["compression_reference"] == "bulk_surface",
        checkpoint=checkpoint, resume=resume)
    contacts = sim.contact_statistics()
    t_start = float(ds["time"].values[0])
    contacts = contacts.isel(record=np.nonzero(contacts["time"].values >= t_start - 1e-12)[0])
    density = _density(material, config)
    sieves = apertures(config)
    first = _state_at(contacts, t_start)
    feed_d = first["diameter"].values
    feed_m = density * np.pi / 6.0 * feed_d**3
    x = ds["displacement"].values
    f = ds["platen_force"].values
    if b.get("compression_reference", "first_contact") == "bulk_surface":
        # the experiment's levelled bed: displacement counted from the bulk surface
        z = ds.attrs["platen_start_z_m"] - ds["platen_displacement"].values
        x = ds.attrs["bed_height_m"] - z
    t_end = float(np.interp(compression, x, ds["time"].values))
    sieve = _sieve_at_time(ds, contacts, density, t_end, sieves)
    sieve_before = sieve_analysis(feed_d, feed_m, apertures=sieves)
    speed = float(b["platen_speed_m_s"])
    ev_t = ds["event_time"].values if "event_time" in ds else np.zeros(0)
    original = ds["parent_generation"].values == 0 if "event_time" in ds else np.zeros(0, bool)
    z_platen = ds.attrs["platen_start_z_m"] - speed * (ev_t - t_start)
    below_bulk = ds.attrs["bed_height_m"] - z_platen
    n_fc = _broken_by(ds, compression)
    reached = float(ds.attrs["bed_height_m"] - ds.attrs["platen_start_z_m"]
                    + ds["platen_displacement"].values[-1]) >= compression - 1e-9
    n_bulk = int(np.sum(original & (below_bulk <= compression))) if reached else -1
    keep = (x >= 0) & (x <= compression + 1e-12)
    ds.attrs.update(study_seed=int(seed), broken_from_first_contact=n_fc,
                    broken_from_bulk_surface=n_bulk, sieve_at_time_s=t_end,
                    compression_reference=b.get("compression_reference", "first_contact"))
    return BedRun(int(seed), ds, contacts, sieve, sieve_before, feed_d, feed_m, x[keep], f[keep],
                  n_fc, n_bulk, float(sieve["mass_retained"].values[-1]
                                      / sieve["mass_retained"].values.sum()), density,
                  sieves)


def dem_figures(groups: dict, out_dir) -> list:
    """Figures drawn from the DEM groups of a study archive (Figs 9, 11, 12)."""
    from pathlib import Path

    from multiscale import figures

    out_dir = Path(out_dir)
    paths = []
    single = groups.get("dem/single")
    if single is not None and single.sizes.get("fragment", 0):
        label = str(single.attrs.get("material", "")).replace("_", " ")
        paths.append(figures.fragment_distribution_figure(
            {label: (single["fragment_ratio"].values, single["fragment_mass"].values,
                     float(single.attrs["breakage_c"]))}, out_dir / "fig09_fragments.png"))
    bed = groups.get("dem/bed_0")
    contacts = groups.get("dem/bed_0_contacts")
    if bed is not None and contacts is not None:
        t0 = float(bed["time"].values[0])
        first = _state_at(contacts, t0)
        populations = {"DEM bed": ("particles", first["diameter"].values,
                                   first["diameter"].values ** 3)}
        before = groups.get("recordings/sieve")
        if before is not None:
            from multiscale.sieves import sieve_fractions

            frac = sieve_fractions(before)
            if "before" in [str(s) for s in frac["stage"].values]:
                cp = frac["cumulative_passing"].sel(stage="before").mean("test")
                populations["experiment (sieve, before)"] = (
                    "sieve", frac["aperture"].values, cp.values)
        paths.append(figures.size_distribution_figure(populations,
                                                      out_dir / "fig11_initial_sizes.png"))
        t_end = float(bed.attrs.get("sieve_at_time_s", bed["time"].values[-1]))
        broken_ids = set()
        if "parent_id" in bed:
            gen0 = bed["parent_generation"].values == 0
            done = bed["event_time"].values <= t_end + 1e-12
            broken_ids = set(bed["parent_id"].values[gen0 & done].tolist())
        last = _state_at(contacts, t_end)
        before_state = {"position": first["position"].values,
                        "diameter": first["diameter"].values,
                        "broken": np.isin(first["particle_id"].values, list(broken_ids))}
        after_state = {"position": last["position"].values, "diameter": last["diameter"].values,
                       "broken": last["generation"].values > 0}
        paths.append(figures.bed_figure(before_state, after_state, out_dir / "fig12_bed.png",
                                        die_radius=float(bed.attrs["cylinder_radius_m"])))
    return paths
