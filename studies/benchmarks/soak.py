"""Soak test of break events: many beds in sequence, checked after every event (issue 8).

Each bed is the settled LIGGGHTS 300-sphere packing (``tests/data/liggghts``), rotated about
the cylinder axis by a seeded random angle (an exact rigid motion: no new overlap, still inside
the cylinder), with peppercorn elasticity, a logistic strength with Table 4's ``b`` and a
scale ``a`` that cycles from bed to bed through 0.1, 1, 10 and 56.44 N (Table 4's value): the
weak beds break under their own weight and give many events at small contact energies, the
strong ones break under the platen with large contact energies (fragments moved inwards, fast
neighbours); Table 5's breakage function, 1 mm smallest fragment and secondary breakage on.
The platen descends at 0.05 m/s from 0.2 mm above the highest particle for ``compression``
(default 8 mm) past that start. Beds follow one another (each with its own strength/fragment
seed and angle from one seeded generator) until at least
``events`` break events (one per broken parent) have been handled; the last bed is stopped at
the event that reaches the target.

Checked after EVERY event (each broken parent separately: the break batch of a step is handed
to the real :class:`dem.breakage.BreakageHandler` one parent at a time, in ascending id - the
order the handler itself uses):

* mass: ``(particle mass + fines reservoir - m0) / m0`` with ``m0`` the packing's mass summed
  here, and the handler's own ``mass_balance()["relative_error"]``; the larger magnitude above
  ``tolerance`` (1e-12) raises :class:`MassBalanceError` (exit status 1 from the command line);
* the event count grows by exactly one per parent;
* energy, from the handler's event log: ``delta_ke = kinetic_energy_after -
  kinetic_energy_before`` (whole system, fines' share included) and ``delta_elastic =
  elastic_energy_after - elastic_energy_before`` (Hertz energy in the fragments' contacts minus
  the parent's: every other contact is unchanged by the event). The **energy injection** of an
  event is ``delta_ke + delta_elastic``, the change of the system's mechanical energy (kinetic +
  Hertz elastic) caused by the event; > 0 means the event created energy. Also kept: the
  fragments' contact energy ``elastic_energy_after`` against its design bound
  ``1/2 (m_p - m_fines) release_speed^2`` (:mod:`dem.breakage`), and the fastest particle.

Memory: current RSS (``/proc/self/statm``) and peak RSS (``getrusage`` max RSS) after a
warm-up bed (compilation, allocator high-water mark) and after the last bed, plus the current
RSS after every bed, each after ``gc.collect()`` (a simulation and its handler form reference
cycles, freed only by the cyclic collector); ``rss_growth_mb`` = current RSS after - before,
and ``rss_slope_mb_per_bed`` the least-squares slope of the per-bed RSS: a leak grows both
across beds. The per-event record kept for the figures takes 56 bytes per event.

    python studies/benchmarks/soak.py [--json] [--events N] [--seed S] [--no-progress]
                                      [--json-file PATH] [--warm-up-events N]

``--json`` prints one JSON object instead of the table, ``--json-file`` also writes it to a
file (keys ``events``, ``max_mass_error``,
``max_energy_injection_J``, ``rss_growth_mb`` and the other figures). From Python:
``soak(events=10_000, seed=0, ...) -> dict``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import resource
import sys
import time
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PACKING = HERE.parents[1] / "tests" / "data" / "liggghts" / "settled_bed_seed49979687.csv"

#: Relative mass error allowed after any event (the project's conservation rule).
TOLERANCE = 1.0e-12
CYLINDER_RADIUS = 0.020  # m, the LIGGGHTS reference cylinder
PLATEN_GAP = 2.0e-4  # m above the highest particle at the start
PLATEN_SPEED = 0.05  # m/s (dem.scenarios.DEFAULT_SPEED)
DT = 2.0e-6  # s, the paper's step (0.5 x Rayleigh time of a 1 mm peppercorn fragment)
SPEED_LIMIT = 100.0  # m/s: fragments may fly (dem.scenarios.bed docstring); overlap still guarded


class MassBalanceError(RuntimeError):
    """The mass balance failed after a break event."""


def mass_balance_failure(exc: BaseException) -> MassBalanceError | None:
    """The :class:`MassBalanceError` behind ``exc`` (itself or a cause/context: the event
    loop may wrap a failing handler's exception), else None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, MassBalanceError):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


@dataclass(frozen=True)
class SoakSetup:
    """The beds of the soak (see the module docstring); SI units."""

    strength_a: tuple = (0.1, 1.0, 10.0, 56.44)  # N, logistic scale of bed k: [k % len]
    strength_b: float | None = None  # logistic shape; None = Table 4's peppercorn value
    compression: float = 8.0e-3  # m of platen travel past the start
    d_min: float = 1.0e-3  # m, smallest simulated fragment (paper)
    secondary: bool = True


def current_rss_mb() -> float:
    """Resident set size of this process now (MiB), from ``/proc/self/statm``."""
    with open("/proc/self/statm") as f:
        resident_pages = int(f.read().split()[1])
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    """Largest resident set size so far (MiB): ``getrusage`` max RSS (kB on Linux), or the
    current RSS if larger (the kernel updates its high-water mark lazily)."""
    return max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, current_rss_mb())


def _model(setup: SoakSetup, seed: int, strength_a: float):
    from dem.breakage import BreakageModel
    from multiscale.comminution.strength import Logistic
    from multiscale.materials import get_material

    pepper = get_material("peppercorn")
    b = pepper.logistic_b if setup.strength_b is None else setup.strength_b
    return BreakageModel(Logistic(strength_a, b), pepper.breakage(), d_min=setup.d_min,
                         seed=seed, secondary=setup.secondary)


def _bed_simulation(packing: dict, angle: float):
    """The packing rotated by ``angle`` about the cylinder axis, in the cylinder under a platen
    ``PLATEN_GAP`` above it (not yet moving). Returns (simulation, initial mass)."""
    from dem.contact import ContactModel
    from dem.particles import Particles
    from dem.simulation import Simulation
    from dem.walls import Cylinder, floor, platen
    from multiscale.materials import get_material

    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    x = packing["x"] @ rot.T
    v = packing["v"] @ rot.T
    r = packing["radius"]
    n = r.size
    p = Particles(n)
    p.add(x, r, mass=packing["mass"], v=v)
    top = float(np.max(x[:, 2] + r))
    height = top + PLATEN_GAP + 2.0e-3
    rc = CYLINDER_RADIUS
    walls = [floor(0.0, "base"), Cylinder(rc, name="cylinder"),
             platen(top + PLATEN_GAP, 0.0, "platen")]
    box = np.array([[-rc - 1e-3, -rc - 1e-3, -1e-3], [rc + 1e-3, rc + 1e-3, height + 1e-3]])
    contact = ContactModel(particle=get_material("peppercorn").elastic())
    sim = Simulation(p, walls, contact, dt=DT, box=box, speed_limit=SPEED_LIMIT)
    return sim, float(np.sum(packing["mass"]))


class CheckedHandler:
    """``sim.break_handler`` that hands each broken parent to the real handler and checks the
    mass balance, the event count and the event's energies after it (module docstring).

    Parameters
    ----------
    handler : dem.breakage.BreakageHandler
        Attached to the simulation.
    initial_mass : float
        Mass of the bed before any event (kg), summed independently of the handler.
    stats : dict
        Shared accumulator (:func:`_new_stats`): ``events`` (int), float arrays ``mass_error``,
        ``delta_ke``, ``delta_elastic``, ``fragment_energy``, ``release_bound``, ``max_speed``.
    target : int
        Stop the simulation (after the current batch) once ``stats["events"]`` reaches it.
    tolerance : float
        Largest accepted relative mass error.
    bar : tqdm or None
        Progress bar advanced by one per event.
    """

    def __init__(self, handler, initial_mass: float, stats: dict, target: int,
                 tolerance: float = TOLERANCE, bar=None):
        self.handler = handler
        self.initial_mass = initial_mass
        self.stats = stats
        self.target = target
        self.tolerance = tolerance
        self.bar = bar

    def __call__(self, sim, indices) -> None:
        p = sim.particles
        h = self.handler
        st = self.stats
        release = h.model.release_speed
        for pid in np.sort(p.id[np.asarray(indices, dtype=np.int64)]):
            n_before = h.n_broken
            h(sim, np.flatnonzero(p.id[: p.n] == pid))
            if h.n_broken != n_before + 1:
                raise MassBalanceError(f"particle id {pid}: {h.n_broken - n_before} events "
                                       "logged for one broken parent")
            own = (float(np.sum(p.mass[: p.n])) + h.fines_mass - self.initial_mass) \
                / self.initial_mass
            reported = float(h.mass_balance(sim)["relative_error"])
            err = own if abs(own) >= abs(reported) else reported
            ev = h.events
            st["events"] += 1
            st["mass_error"].append(err)
            st["delta_ke"].append(ev["kinetic_energy_after"][-1]
                                  - ev["kinetic_energy_before"][-1])
            st["delta_elastic"].append(ev["elastic_energy_after"][-1]
                                       - ev["elastic_energy_before"][-1])
            st["fragment_energy"].append(ev["elastic_energy_after"][-1])
            st["release_bound"].append(0.5 * (ev["parent_mass"][-1] - ev["fines_mass"][-1])
                                       * release**2)
            st["max_speed"].append(float(np.sqrt(np.max(np.sum(p.v[: p.n] ** 2, axis=1)))))
            if self.bar is not None:
                self.bar.update(1)
            if not abs(err) <= self.tolerance:  # also catches NaN
                raise MassBalanceError(
                    f"event {st['events']} (particle id {pid}, t = {sim.time:.6g} s): relative "
                    f"mass error {err:.3e} (own {own:.3e}, handler {reported:.3e}) exceeds "
                    f"{self.tolerance:.0e}")
        if st["events"] >= self.target:
            sim.stop()


def run_bed(packing: dict, setup: SoakSetup, seed: int, angle: float, strength_a: float,
            stats: dict, target: int, tolerance: float = TOLERANCE, bar=None) -> dict:
    """Compress one bed with checked break events until the platen has travelled
    ``setup.compression`` or ``stats["events"]`` reaches ``target``; returns the bed's figures
    (events, particles at the end, simulated and wall time, time-step changes, ...)."""
    from dem.breakage import BreakageHandler
    from dem.material import rayleigh_time

    t0 = time.perf_counter()
    first = len(stats["mass_error"])
    sim, m0 = _bed_simulation(packing, angle)
    handler = BreakageHandler(_model(setup, seed, strength_a)).attach(sim)
    sim.break_handler = CheckedHandler(handler, m0, stats, target, tolerance, bar)
    sim.set_wall("platen", velocity=(0.0, 0.0, -PLATEN_SPEED))
    try:
        sim.run(setup.compression / PLATEN_SPEED, progress=False)
    except Exception as exc:
        failure = mass_balance_failure(exc)
        if failure is None or failure is exc:
            raise
        raise failure from exc
    p = sim.particles
    r_min = float(p.radius[: p.n].min())
    gen = handler.events["parent_generation"]
    frag = np.asarray(stats["fragment_energy"][first:])
    bound = np.asarray(stats["release_bound"][first:])
    inj = np.add(stats["delta_ke"][first:], stats["delta_elastic"][first:])
    return {"seed": seed, "angle_rad": angle, "strength_a_N": strength_a,
            "events": handler.n_broken,
            "max_speed_m_s": max(stats["max_speed"][first:], default=0.0),
            "max_energy_injection_J": float(inj.max()) if inj.size else math.nan,
            "max_fragment_energy_over_bound": _ratio_max(frag, bound),
            "particles_end": int(p.n), "sim_time_s": sim.time,
            "wall_s": time.perf_counter() - t0, "kernel_s": sim.kernel_seconds,
            "handler_s": handler.event_seconds, "dt_changes": len(handler.dt_changes),
            "dt_end_s": sim.dt, "dt_over_rayleigh_end": sim.dt / rayleigh_time(
                r_min, sim.contact.particle),
            "max_parent_generation": int(max(gen)) if gen else -1,
            "fines_fraction": handler.fines_mass / m0,
            "fragments_moved": int(np.sum(handler.events["n_fragments_moved"]))}


def _ratio_max(energy: np.ndarray, bound: np.ndarray) -> float:
    """Largest energy / bound (0/0 = 0, x/0 = inf; nan for no events)."""
    if energy.size == 0:
        return math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(bound > 0, energy / bound, np.where(energy > 0, np.inf, 0.0))
    return float(ratio.max())


def _warm_up(packing: dict, setup: SoakSetup, events: int | None = None) -> None:
    """One bed with the first strength scale (the weakest by default, the most fragments),
    whole (``events`` None) or until ``events`` events: compiles the kernels and (whole) brings
    the allocator to a bed's high-water mark, so that the memory measured after it is the
    steady state of the beds that follow."""
    stats = _new_stats()
    run_bed(packing, setup, seed=2**31 - 1, angle=0.0, strength_a=setup.strength_a[0],
            stats=stats, target=2**62 if events is None else events)


def _new_stats() -> dict:
    """The per-event accumulator of :class:`CheckedHandler` (compact float arrays: 56 bytes
    per event, so that the record itself does not look like a leak)."""
    names = ("mass_error", "delta_ke", "delta_elastic", "fragment_energy", "release_bound",
             "max_speed")
    stats: dict = {name: array("d") for name in names}
    stats["events"] = 0
    return stats


def soak(events: int = 10_000, seed: int = 0, setup: SoakSetup | None = None,
         tolerance: float = TOLERANCE, progress: bool = True, max_beds: int = 10_000,
         warm_up_events: int | None = None) -> dict:
    """Run beds in sequence until ``events`` break events; every event checked.

    Parameters
    ----------
    events : int
        Target number of break events (>= 1); the run stops at the event that reaches it.
    seed : int
        Seeds the generator of every bed's strength/fragment seed and rotation angle.
    setup : SoakSetup, optional
        The beds (default ``SoakSetup()``).
    tolerance : float
        Largest accepted relative mass error after any event (:class:`MassBalanceError`).
    progress : bool
        A tqdm bar over the events (stderr).
    max_beds : int
        Give up (RuntimeError) if this many beds did not reach the target.
    warm_up_events : int, optional
        End the warm-up bed after this many events (default: the whole bed; a short warm-up
        only compiles, so the first beds' allocations then count as RSS growth).

    Returns
    -------
    dict
        ``events``, ``beds``, ``max_mass_error`` (largest |relative error|), energy figures
        (J): ``max_energy_injection_J`` (largest ``delta_ke + delta_elastic``),
        ``energy_injection_percentiles_J``, ``n_positive_injection``, ``max_delta_ke_J``,
        ``max_fragment_energy_J`` and ``max_fragment_energy_over_bound``; ``max_speed_m_s``;
        memory (MiB): ``rss_before_mb``, ``rss_after_mb``, ``rss_growth_mb``,
        ``peak_rss_before_mb``, ``peak_rss_after_mb``, ``rss_slope_mb_per_bed``; times
        ``wall_s``, ``cpu_s`` (process CPU time of the beds), ``warm_up_s``,
        ``events_per_s``; ``per_bed`` (list of dicts).
    """
    from dem.scenarios import load_packing

    if events < 1:
        raise ValueError("events must be >= 1")
    setup = setup or SoakSetup()
    packing = load_packing(PACKING)
    t_w = time.perf_counter()
    _warm_up(packing, setup, warm_up_events)
    warm_up_s = time.perf_counter() - t_w
    gc.collect()
    rss_before, peak_before = current_rss_mb(), peak_rss_mb()

    rng = np.random.default_rng(seed)
    stats = _new_stats()
    beds: list[dict] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=events, unit="event", desc="soak", mininterval=2.0, file=sys.stderr)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        while stats["events"] < events:
            if len(beds) >= max_beds:
                raise RuntimeError(f"{max_beds} beds gave only {stats['events']} events")
            bed_seed = int(rng.integers(0, 2**31 - 1))
            angle = float(rng.uniform(0.0, 2.0 * math.pi))
            strength_a = float(setup.strength_a[len(beds) % len(setup.strength_a)])
            beds.append(run_bed(packing, setup, bed_seed, angle, strength_a, stats, events,
                                tolerance, bar))
            gc.collect()  # a bed's simulation and handler form reference cycles
            beds[-1]["rss_mb"] = current_rss_mb()
            if bar is not None:
                bar.set_postfix(beds=len(beds), particles=beds[-1]["particles_end"],
                                rss_mb=f"{beds[-1]['rss_mb']:.0f}", refresh=False)
    finally:
        if bar is not None:
            bar.close()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    gc.collect()
    rss_after, peak_after = current_rss_mb(), peak_rss_mb()
    return _figures(stats, beds, setup, wall, cpu, warm_up_s, rss_before, rss_after, peak_before,
                    peak_after, seed, tolerance)


def _figures(stats, beds, setup, wall, cpu, warm_up_s, rss_before, rss_after, peak_before,
             peak_after, seed, tolerance) -> dict:
    err = np.abs(np.asarray(stats["mass_error"]))
    inj = np.asarray(stats["delta_ke"]) + np.asarray(stats["delta_elastic"])
    frag = np.asarray(stats["fragment_energy"])
    bound = np.asarray(stats["release_bound"])
    rss = np.array([b["rss_mb"] for b in beds])
    slope = float(np.polyfit(np.arange(rss.size), rss, 1)[0]) if rss.size >= 3 else math.nan
    q = (0, 1, 50, 99, 100)
    return {
        "events": int(stats["events"]), "beds": len(beds), "seed": seed,
        "max_mass_error": float(err.max()),
        "mass_tolerance": tolerance,
        "energy_injection_definition": "delta kinetic (whole system, fines' share) + delta "
                                       "Hertz elastic (fragments' contacts - parent's), per "
                                       "event; > 0 = energy created",
        "max_energy_injection_J": float(inj.max()),
        "energy_injection_percentiles_J": {f"p{k}": float(np.percentile(inj, k)) for k in q},
        "n_positive_injection": int(np.sum(inj > 0)),
        "max_delta_ke_J": float(np.max(stats["delta_ke"])),
        "max_fragment_energy_J": float(frag.max()),
        "max_fragment_energy_over_bound": _ratio_max(frag, bound),
        "by_strength": _by_strength(beds),
        "max_speed_m_s": float(np.max(stats["max_speed"])),
        "wall_s": wall, "cpu_s": cpu, "warm_up_s": warm_up_s,
        "events_per_s": stats["events"] / wall,
        "rss_before_mb": rss_before, "rss_after_mb": rss_after,
        "rss_growth_mb": rss_after - rss_before, "rss_slope_mb_per_bed": slope,
        "peak_rss_before_mb": peak_before, "peak_rss_after_mb": peak_after,
        "max_particles": int(max(b["particles_end"] for b in beds)),
        "dt_changes": int(sum(b["dt_changes"] for b in beds)),
        "max_dt_over_rayleigh": float(max(b["dt_over_rayleigh_end"] for b in beds)),
        "max_parent_generation": int(max(b["max_parent_generation"] for b in beds)),
        "fragments_moved": int(sum(b["fragments_moved"] for b in beds)),
        "handler_s": float(sum(b["handler_s"] for b in beds)),
        "kernel_s": float(sum(b["kernel_s"] for b in beds)),
        "setup": {"strength_a_N": list(setup.strength_a), "strength_b": setup.strength_b,
                  "compression_m": setup.compression, "d_min_m": setup.d_min,
                  "secondary": setup.secondary, "dt_s": DT, "platen_speed_m_s": PLATEN_SPEED},
        "per_bed": beds,
    }


def _by_strength(beds: list[dict]) -> list[dict]:
    """Beds grouped by strength scale: beds, events, fastest particle, largest injection and
    fragment energy / bound."""
    out = []
    for a in sorted({b["strength_a_N"] for b in beds}):
        g = [b for b in beds if b["strength_a_N"] == a and b["events"]]
        out.append({"strength_a_N": a,
                    "beds": sum(b["strength_a_N"] == a for b in beds),
                    "events": sum(b["events"] for b in g),
                    "max_particles": max((b["particles_end"] for b in g), default=0),
                    "max_speed_m_s": max((b["max_speed_m_s"] for b in g), default=math.nan),
                    "max_energy_injection_J": max((b["max_energy_injection_J"] for b in g),
                                                  default=math.nan),
                    "max_fragment_energy_over_bound": max(
                        (b["max_fragment_energy_over_bound"] for b in g), default=math.nan),
                    "fragments_moved": sum(b["fragments_moved"] for b in g)})
    return out


def _table(r: dict) -> str:
    pct = r["energy_injection_percentiles_J"]
    per = r["per_bed"]
    ev = np.array([b["events"] for b in per])
    rows = [
        ("events", f"{r['events']} in {r['beds']} beds (per bed min/median/max "
                   f"{ev.min()}/{int(np.median(ev))}/{ev.max()}), seed {r['seed']}"),
        ("wall time", f"{r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s "
                      f"({r['events_per_s']:.1f} events/s; kernel "
                      f"{r['kernel_s']:.1f} s, handler {r['handler_s']:.1f} s; warm-up "
                      f"{r['warm_up_s']:.1f} s)"),
        ("max |mass error|", f"{r['max_mass_error']:.2e} relative (tolerance "
                             f"{r['mass_tolerance']:.0e}, checked after every event)"),
        ("energy injection", f"max {r['max_energy_injection_J']:.3e} J; percentiles "
                             + ", ".join(f"{k} {v:.2e}" for k, v in pct.items())
                             + f"; {r['n_positive_injection']} events > 0"),
        ("  definition", r["energy_injection_definition"]),
        ("max delta KE", f"{r['max_delta_ke_J']:.3e} J"),
        ("fragment energy", f"max {r['max_fragment_energy_J']:.3e} J, max/bound "
                            f"{r['max_fragment_energy_over_bound']:.3f} (bound 1/2 m v_r^2)"),
        ("fastest particle", f"{r['max_speed_m_s']:.3f} m/s (at an event)"),
        ("particles", f"up to {r['max_particles']} per bed; parent generation up to "
                      f"{r['max_parent_generation']}; {r['fragments_moved']} fragments moved "
                      "inwards"),
        ("time step", f"{r['dt_changes']} changes; dt / Rayleigh(smallest) at the end up to "
                      f"{r['max_dt_over_rayleigh']:.3f}"),
        ("RSS", f"before {r['rss_before_mb']:.1f} MiB, after {r['rss_after_mb']:.1f} MiB "
                f"(growth {r['rss_growth_mb']:+.1f} MiB, slope "
                f"{r['rss_slope_mb_per_bed']:+.2f} MiB/bed)"),
        ("peak RSS", f"before {r['peak_rss_before_mb']:.1f} MiB, after "
                     f"{r['peak_rss_after_mb']:.1f} MiB"),
    ]
    w = max(len(k) for k, _ in rows)
    lines = [f"{k:<{w}}  {v}" for k, v in rows]
    lines.append("")
    lines.append(f"{'a (N)':>7} {'beds':>5} {'events':>7} {'max n':>6} {'v_max m/s':>10} "
                 f"{'max inj J':>11} {'frag E/bound':>12} {'moved':>6}")
    for g in r["by_strength"]:
        lines.append(f"{g['strength_a_N']:>7.4g} {g['beds']:>5d} {g['events']:>7d} "
                     f"{g['max_particles']:>6d} {g['max_speed_m_s']:>10.3f} "
                     f"{g['max_energy_injection_J']:>11.3e} "
                     f"{g['max_fragment_energy_over_bound']:>12.3f} {g['fragments_moved']:>6d}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--events", type=int, default=10_000, help="target number of break events")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    ap.add_argument("--json-file", type=Path, help="also write the JSON object to this file")
    ap.add_argument("--warm-up-events", type=int, default=None,
                    help="end the warm-up bed after N events (default: the whole bed)")
    args = ap.parse_args(argv)
    try:
        result = soak(events=args.events, seed=args.seed, tolerance=TOLERANCE,
                      progress=not args.no_progress, warm_up_events=args.warm_up_events)
    except MassBalanceError as exc:
        print(f"MASS BALANCE FAILED: {exc}", file=sys.stderr)
        return 1
    if args.json_file is not None:
        args.json_file.write_text(json.dumps(result, indent=1) + "\n")
    if args.json:
        print(json.dumps(result))
    else:
        print(_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
