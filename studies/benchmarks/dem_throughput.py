"""DEM throughput on the default 300-particle bed (no breakage), one core; and at 30 000 spheres.

Prints particle-steps per second for the settling and the compression phase (kernel CPU time),
the whole scenario's wall time, the JIT compile time on a cold cache (a fresh NUMBA_CACHE_DIR in
a subprocess) and the peak resident memory. ``--json`` prints one JSON object with keys
settle_particle_steps_per_s, compress_particle_steps_per_s, wall_s, compile_s, peak_rss_mb.
``--liggghts`` also runs LIGGGHTS 3.8 on the same scenario (``liggghts_rate.measure_liggghts``)
and prints the ratio per phase; with ``--repeats N`` the bed and LIGGGHTS run N times in turn
(medians, and the ratio of each pair of adjacent runs: ``ratio_settle_runs``,
``ratio_compress_runs``). ``--scaling`` prints the cost per particle-step (kernel
wall-clock time) for 300, 2700 and 30 000 particles (tiles of the settled LIGGGHTS packing in a
larger box, under a platen) with 1 thread and with all threads; ``--plot FILE.png`` also runs
LIGGGHTS ``tiles30k.in`` on 1 and 2 ranks and writes the scaling figure.
``--breakage`` also runs the same bed with peppercorn breakage (Table 4 strengths, Table 5
breakage function, 1 mm smallest fragment, :mod:`dem.breakage`), each run followed by one
without (``--repeats`` pairs), and prints its wall time over the run next to it
(``wall_ratio_runs``, median ``wall_ratio``), the compression particle-steps per second, the
number of break events and the wall time spent in the event handler (keys under
``breakage`` in the JSON).

``--large`` (alone) compares at 30 000 spheres: our engine on the set-up of
``shared/reference/liggghts/tiles30k/tiles30k.in`` (10 x 10 tiles, floor and side walls, the
LIGGGHTS contact constants, ``--large-steps`` steps under gravity then as many with the platen
at 0.05 m/s) with 1 thread pinned to one core (``taskset -c 0``) and with all threads, each in
its own process, and LIGGGHTS ``tiles30k.in`` with 1 rank (pinned) and 2 MPI ranks
(``mpirun --allow-run-as-root -np 2``). Rates are particle-steps per wall-clock second of the
kernel (ours) or of LIGGGHTS's ``Loop time`` line; the four runs take turns, ``--repeats``
rounds of them, and the figures are medians. JSON keys: large_1t_particle_steps_per_s,
large_nt_particle_steps_per_s, threads, parallel_efficiency, large_1t / large_nt /
liggghts_1rank / liggghts_2ranks (per phase), ratio_1core_gravity, ratio_1core_platen,
ratio_2cores_gravity, ratio_2cores_platen, and ``runs``: each round's rates, ratios and
efficiency. From the time breakdown LIGGGHTS prints for its rank 0
(``liggghts_rate.parse_loop_times``; ``<phase>_pair_s``, ``_comm_s``, ``_other_s``,
``_loop_s`` under liggghts_1rank / liggghts_2ranks):
``liggghts_pair_speedup_<phase>``, how much shorter its force loop is on two ranks than on
one (above 2: half the atoms run faster each), and ``liggghts_other_excess_<phase>``, the
share of the two-rank loop rank 0 spends in Other beyond half of one rank's (its wait for
the other rank, which LIGGGHTS 3.8 does not count in Comm).

    python studies/benchmarks/dem_throughput.py [--json] [--liggghts] [--scaling [--plot F.png]]
                                                [--breakage] [--repeats 3]
    python studies/benchmarks/dem_throughput.py --large [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PACKING = HERE.parents[1] / "tests" / "data" / "liggghts" / "settled_bed_seed49979687.csv"
#: Platen height of ``tiles30k.in``'s second run (m).
TILES30K_PLATEN_Z = 0.02188

COLD_SNIPPET = """
import time
t = time.perf_counter()
from dem.scenarios import single_particle
single_particle(travel=2e-6, gap=0.0, output_every=1)
print(time.perf_counter() - t)
"""


def compile_seconds() -> float:
    """Import + first tiny run with an empty numba cache, in a subprocess (s)."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", COLD_SNIPPET], env=env, check=True,
                             capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def warm_up() -> None:
    """Compile (or load) the engine's kernels and the break-event path (fragment sampling and
    placement) before anything is timed: ``--breakage`` then measures break events, not the
    compilation of their kernels."""
    from dem.breakage import BreakageModel, crush_until_break
    from dem.scenarios import single_particle
    from multiscale.materials import get_material

    single_particle(travel=2e-6, gap=0.0, output_every=1)
    mat = get_material("peppercorn")
    crush_until_break(BreakageModel(mat.strength(), mat.breakage(), d_min=1e-3, seed=0), 4.3e-3)


def run_bed() -> dict:
    from dem.scenarios import bed

    t0 = time.perf_counter()
    ds = bed(progress=False)
    wall = time.perf_counter() - t0
    a = ds.attrs
    return {
        "settle_particle_steps_per_s": a["settle_particle_steps"] / a["settle_kernel_s"],
        "compress_particle_steps_per_s": a["compress_particle_steps"] / a["compress_kernel_s"],
        "wall_s": wall,
        "settle_time_s": a["settle_time_s"],
        "packing_fraction": a["packing_fraction"],
        "bed_height_m": a["bed_height_m"],
        "platen_force_at_5mm_N": float(np.interp(5e-3, ds.displacement.values,
                                                 ds.platen_force.values)),
    }


def run_bed_breakage(seed: int = 0) -> dict:
    """The default bed with peppercorn breakage (what break events cost)."""
    from dem.breakage import BreakageModel
    from dem.scenarios import bed
    from multiscale.materials import get_material

    mat = get_material("peppercorn")
    model = BreakageModel(mat.strength(), mat.breakage(), d_min=1e-3, seed=seed)
    t0 = time.perf_counter()
    ds = bed(progress=False, breakage=model)
    wall = time.perf_counter() - t0
    a = ds.attrs
    return {
        "wall_s": wall,
        "compress_particle_steps_per_s": a["compress_particle_steps"] / a["compress_kernel_s"],
        "compress_kernel_s": a["compress_kernel_s"],
        "n_events": int(a["n_broken"]),
        "n_particles_final": int(ds.sizes["particle"]),
        "event_handler_s": a["breakage_event_seconds"],
        "event_handler_ms_per_event": 1e3 * a["breakage_event_seconds"] / max(a["n_broken"], 1),
        "dt_final_s": a["dt_s"],
    }


def measure_breakage(repeats: int = 1) -> dict:
    """``--breakage``: :func:`run_bed_breakage`, each run followed by one of the bed without
    breakage (:func:`run_bed`), ``repeats`` times. ``wall_ratio_runs`` gives each run's wall
    time over the one next to it (on a host whose load changes, a run is best compared with
    its neighbour), ``wall_ratio`` their median; the other figures are the last run's."""
    runs = []
    for _ in range(max(1, repeats)):
        broken = run_bed_breakage()
        runs.append((broken, run_bed()["wall_s"]))
    result = dict(runs[-1][0])
    result["wall_ratio_runs"] = [b["wall_s"] / plain for b, plain in runs]
    result["wall_ratio"] = statistics.median(result["wall_ratio_runs"])
    return result


def tiles_simulation(k: int, threads: int | None = None, liggghts_contact: bool = False):
    """k x k tiles of the settled packing (42 mm apart) in a box with side walls at
    +-(0.021 k + 0.005) m, a floor at z = 0 and a platen (named ``platen``).

    With ``liggghts_contact`` the contact constants are those of ``tiles30k.in`` (walls of the
    particle material, restitution 0.3 everywhere, LIGGGHTS damping) and the platen waits at
    rest far above the bed (set it with :func:`platen_phase`); otherwise the default contact
    model and a platen just above the bed moving down at 0.05 m/s.
    """
    from dem.contact import ContactModel
    from dem.material import PEPPERCORN
    from dem.particles import Particles
    from dem.scenarios import load_packing
    from dem.simulation import Simulation
    from dem.walls import Plane, floor, platen

    pk = load_packing(PACKING)
    shifts = [(0.042 * (a - (k - 1) / 2), 0.042 * (b - (k - 1) / 2))
              for a in range(k) for b in range(k)]
    x = np.concatenate([pk["x"] + [sx, sy, 0.0] for sx, sy in shifts])
    r = np.tile(pk["radius"], k * k)
    m = np.tile(pk["mass"], k * k)
    p = Particles(len(r))
    p.add(x, r, mass=m)
    h = 0.021 * k + 0.005
    top = float(np.max(x[:, 2] + r))
    contact = None
    plat = platen(top + 2e-5, 0.05)
    if liggghts_contact:
        contact = ContactModel(wall=PEPPERCORN, restitution_pw=0.3, damping="liggghts")
        plat = platen(top + 0.02, 0.0)
    walls = [floor(0.0, "base"), plat,
             Plane((-h, 0, 0), (1, 0, 0), name="x0"), Plane((h, 0, 0), (-1, 0, 0), name="x1"),
             Plane((0, -h, 0), (0, 1, 0), name="y0"), Plane((0, h, 0), (0, -1, 0), name="y1")]
    return Simulation(p, walls, contact, dt=2e-6, speed_limit=50.0, threads=threads,
                      box=[[-h - 1e-3, -h - 1e-3, -1e-3], [h + 1e-3, h + 1e-3, top + 0.03]])


def platen_phase(sim, z: float = TILES30K_PLATEN_Z, speed: float = 0.05) -> None:
    """Start the platen of ``tiles30k.in``: at height ``z`` (m), moving down at ``speed``."""
    sim.set_wall("platen", point=(0.0, 0.0, z), velocity=(0.0, 0.0, -speed))


def scaling(tiles=(1, 3, 6, 10), steps=2000, threads=(1,), repeats: int = 1) -> list[dict]:
    """Cost per particle-step (kernel wall-clock time) for k x k tiles of the settled packing
    in ``tiles30k.in``'s set-up (its contact constants, the platen pressing at 0.05 m/s), for
    each thread count (a call uses one thread per ``PARTICLES_PER_THREAD`` particles at most).

    Every configuration is built first; then they take turns, ``repeats`` rounds of ``steps``
    steps each (the platen goes on pressing: 0.2 mm per round of 2000 steps), so that a
    change in the host's speed falls on all of them. Per configuration: the median
    (``ns_per_particle_step``, ``particle_steps_per_s``) and the smallest and largest
    (``ns_min``, ``ns_max``) cost of the rounds."""
    sims = {}
    for k in tiles:
        for t in threads:
            sim = tiles_simulation(k, t, liggghts_contact=True)
            platen_phase(sim)
            sim.run(sim.time + 50 * sim.dt, progress=False)  # lists, first steps, compilation
            sims[k, t] = sim
    costs = {key: [] for key in sims}
    for _ in range(max(1, repeats)):
        for key, sim in sims.items():
            c0, s0 = sim.kernel_wall_seconds, sim.particle_steps
            sim.run(sim.time + steps * sim.dt, progress=False)
            costs[key].append((sim.kernel_wall_seconds - c0) / (sim.particle_steps - s0) * 1e9)
    out = []
    for key, sim in sims.items():
        ns = statistics.median(costs[key])
        out.append({"n_particles": sim.n, "threads": key[1], "kernel_threads": sim.kernel_threads,
                    "ns_per_particle_step": ns, "particle_steps_per_s": 1e9 / ns,
                    "ns_min": min(costs[key]), "ns_max": max(costs[key]),
                    "rounds": len(costs[key])})
    return out


def large_worker(threads: int, steps: int) -> dict:
    """Our engine on ``tiles30k.in``'s set-up: ``steps`` steps under gravity, then ``steps``
    with the platen; particle-steps per kernel wall-clock second of each phase."""
    warm_up()
    sim = tiles_simulation(10, threads, liggghts_contact=True)
    sim.run(10 * sim.dt, progress=False)  # compiles (or loads) the threaded kernel: not timed
    out = {"n_particles": sim.n, "threads": threads}
    seconds = 0.0
    for phase in PHASES:
        if phase == "platen":
            platen_phase(sim)
        w0, s0 = sim.kernel_wall_seconds, sim.particle_steps
        sim.run(sim.time + steps * sim.dt, progress=False)
        seconds += sim.kernel_wall_seconds - w0
        out[f"{phase}_particle_steps_per_s"] = ((sim.particle_steps - s0)
                                                / (sim.kernel_wall_seconds - w0))
    out["particle_steps_per_s"] = 2 * steps * sim.n / seconds
    out["platen_force_N"] = float(sim.wall_force_on("platen")[2])  # upward, on the platen
    return out


def _pinned(cores: int) -> list[str]:
    """``taskset -c 0`` for one core (when taskset exists), nothing for more."""
    import shutil

    taskset = shutil.which("taskset")
    return [taskset, "-c", str(min(os.sched_getaffinity(0)))] if cores == 1 and taskset else []


PHASES = ("gravity", "platen")
RATE_KEYS = tuple(f"{ph}_particle_steps_per_s" for ph in PHASES)
#: The sections of LIGGGHTS's time breakdown (rank 0's) that ``--large`` keeps
SECTIONS = ("pair", "comm", "other")
#: LIGGGHTS's loop time and those sections' seconds, per phase
BREAKDOWN_KEYS = tuple(f"{ph}_{part}_s" for ph in PHASES for part in ("loop", *SECTIONS))
#: What a run of ours gives beyond the rates (:func:`large_worker`).
OURS_KEYS = (*RATE_KEYS, "particle_steps_per_s", "platen_force_N")


def _large_run(threads: int, steps: int) -> dict:
    """One :func:`large_worker` run in its own process (pinned to one core for one thread)."""
    cmd = [*_pinned(threads), sys.executable, str(Path(__file__).resolve()), "--large-worker",
           str(threads), "--large-steps", str(steps)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _large_ratios(ours1: dict, oursn: dict, lig1: dict, lig2: dict, nt: int) -> dict:
    """The ratios and the parallel efficiency of one set of the four runs (or of medians)."""
    res = {"parallel_efficiency": oursn["particle_steps_per_s"]
           / (nt * ours1["particle_steps_per_s"])}
    for key in RATE_KEYS:
        phase = key.split("_", 1)[0]
        res[f"ratio_1core_{phase}"] = ours1[key] / lig1[key]
        res[f"ratio_2cores_{phase}"] = oursn[key] / lig2[key]
    return res


def _liggghts_scaling(lig1: dict, lig2: dict) -> dict:
    """How LIGGGHTS's two ranks gain on its one, per phase, from rank 0's time breakdown:
    ``liggghts_pair_speedup_<phase>`` (Pair seconds on 1 rank over Pair on 2: 2 if the
    force loop halves, more if half the atoms also fit the caches better) and
    ``liggghts_other_excess_<phase>`` (rank 0's Other on 2 ranks less half of Other on 1, as
    a fraction of the 2-rank loop: the fixes' share of the work halves too, so the excess is
    an estimate of rank 0 waiting for rank 1 outside Comm)."""
    out = {}
    for ph in PHASES:
        out[f"liggghts_pair_speedup_{ph}"] = lig1[f"{ph}_pair_s"] / lig2[f"{ph}_pair_s"]
        out[f"liggghts_other_excess_{ph}"] = ((lig2[f"{ph}_other_s"]
                                               - 0.5 * lig1[f"{ph}_other_s"])
                                              / lig2[f"{ph}_loop_s"])
    return out


def measure_large(steps: int = 3000, repeats: int = 1, threads: int | None = None) -> dict:
    """``--large``: ours with 1 thread (pinned to one core) and all threads, and LIGGGHTS
    ``tiles30k.in`` on 1 rank (pinned) and 2 MPI ranks, the four runs in turn ``repeats``
    times; medians, and the ratios and efficiency of each round (``runs``: on a host whose
    load changes, a run is best compared with the ones next to it)."""

    from dem._jit import max_threads

    nt = max_threads() if threads is None else threads
    rounds = []
    for _ in range(max(1, repeats)):
        rounds.append({"ours_1t": _large_run(1, steps), "ours_nt": _large_run(nt, steps),
                       "liggghts_1rank": _liggghts_tiles30k_run(1, steps),
                       "liggghts_2ranks": _liggghts_tiles30k_run(2, steps)})

    def median(name: str, keys) -> dict:
        return {k: statistics.median(r[name][k] for r in rounds) for k in keys}

    ours1 = median("ours_1t", OURS_KEYS)
    oursn = median("ours_nt", OURS_KEYS)
    lig1 = {"ranks": 1, **median("liggghts_1rank", RATE_KEYS + BREAKDOWN_KEYS)}
    lig2 = {"ranks": 2, **median("liggghts_2ranks", RATE_KEYS + BREAKDOWN_KEYS)}
    res = {"threads": nt, "n_particles": 30000, "steps_per_phase": steps,
           "repeats": len(rounds),
           "large_1t_particle_steps_per_s": ours1["particle_steps_per_s"],
           "large_nt_particle_steps_per_s": oursn["particle_steps_per_s"],
           "large_1t": ours1, "large_nt": oursn, "liggghts_1rank": lig1,
           "liggghts_2ranks": lig2, **_large_ratios(ours1, oursn, lig1, lig2, nt),
           **_liggghts_scaling(lig1, lig2)}
    res["runs"] = [{**{name: {k: r[name][k] for k in RATE_KEYS} for name in r},
                    **_large_ratios(r["ours_1t"], r["ours_nt"], r["liggghts_1rank"],
                                    r["liggghts_2ranks"], nt)} for r in rounds]
    return res


def _liggghts_tiles30k_run(ranks: int, steps: int = 3000) -> dict:
    """One LIGGGHTS ``tiles30k.in`` run on ``ranks`` MPI ranks (1: pinned to one core, no
    mpirun): particle-steps per second of its gravity and platen runs (atoms x steps / loop
    time)."""
    import shutil

    lr = _liggghts_rate()
    binary = lr.find_binary()
    ref = lr.find_reference_dir() / "tiles30k"
    with tempfile.TemporaryDirectory(prefix="liggghts_tiles30k_") as tmp:
        work = Path(tmp)
        shutil.copy(ref / "tiles30k.in", work / "tiles30k.in")
        subprocess.run([sys.executable, str(ref / "make_data.py"),
                        str(work / "tiles30k.data")], check=True, capture_output=True)
        cmd = [binary, "-in", "tiles30k.in", "-var", "NSTEP", str(steps)]
        if ranks == 1:
            cmd = [*_pinned(1), *cmd]
        else:
            cmd = [shutil.which("mpirun") or "mpirun", "--allow-run-as-root", "-np",
                   str(ranks), *cmd]
        env = dict(os.environ, OMP_NUM_THREADS="1")
        proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, env=env)
        log = (work / "log.liggghts").read_text(errors="replace") \
            if (work / "log.liggghts").exists() else proc.stdout
        if proc.returncode != 0:
            raise RuntimeError(f"LIGGGHTS failed ({proc.returncode}): {' '.join(cmd)}\n"
                               f"{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
        loops = lr.parse_loop_times(log)
        if len(loops) != 2:
            raise RuntimeError(f"expected 2 LIGGGHTS runs in tiles30k.in, found {len(loops)}")
        out = {}
        for ph, r in zip(PHASES, loops, strict=True):
            out[f"{ph}_particle_steps_per_s"] = r["atoms"] * r["steps"] / r["loop_time"]
            out[f"{ph}_loop_s"] = r["loop_time"]
            out.update({f"{ph}_{name}_s": r["sections"].get(name, float("nan"))
                        for name in SECTIONS})
        return out


def liggghts_tiles30k(ranks: int, steps: int = 3000, repeats: int = 1) -> dict:
    """:func:`_liggghts_tiles30k_run` ``repeats`` times: the medians."""
    runs = [_liggghts_tiles30k_run(ranks, steps) for _ in range(max(1, repeats))]
    return {"ranks": ranks, **{k: statistics.median(r[k] for r in runs) for k in RATE_KEYS}}


def _liggghts_rate():
    spec = importlib.util.spec_from_file_location("liggghts_rate", HERE / "liggghts_rate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def measure_liggghts() -> dict:
    return _liggghts_rate().measure_liggghts()


def measure_bed(repeats: int = 1, liggghts: bool = False) -> dict:
    """The bed's rates (:func:`run_bed`), medians over ``repeats`` runs; with ``liggghts``
    each run is followed by one of LIGGGHTS, and the ratios are given per pair of adjacent
    runs (``ratio_settle_runs``, ``ratio_compress_runs``: on a host whose load changes, a run
    is best compared with the one next to it) and of the medians (``ratio_settle``,
    ``ratio_compress``)."""
    rates = ("settle_particle_steps_per_s", "compress_particle_steps_per_s")
    ours, theirs = [], []
    for _ in range(max(1, repeats)):
        ours.append(run_bed())
        if liggghts:
            theirs.append(measure_liggghts())
    result = dict(ours[-1])
    for k in rates + ("wall_s",):
        result[k] = statistics.median(r[k] for r in ours)
    result["repeats"] = len(ours)
    if liggghts:
        result["liggghts"] = {k: statistics.median(r[k] for r in theirs)
                              for k in rates + ("wall_s",)}
        for phase, k in (("settle", rates[0]), ("compress", rates[1])):
            result[f"ratio_{phase}"] = result[k] / result["liggghts"][k]
            result[f"ratio_{phase}_runs"] = [a[k] / b[k] for a, b in zip(ours, theirs,
                                                                          strict=True)]
    return result


def plot_scaling(rows: list[dict], liggghts: dict, path) -> None:
    """PNG: particle-steps per second against particle count, ours per thread count (lines:
    the median of :func:`scaling`'s rounds, bars from the slowest to the fastest) and
    LIGGGHTS tiles30k per MPI rank count (markers: its platen phase)."""
    import matplotlib

    from dem.simulation import PARTICLES_PER_THREAD

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for t in sorted({r["threads"] for r in rows}):
        sel = [r for r in rows if r["threads"] == t]
        label = f"ours, {t} thread{'s' if t > 1 else ''}"
        if t > 1:
            label += f" (one below {2 * PARTICLES_PER_THREAD} particles)"
        rate = np.array([r["particle_steps_per_s"] for r in sel])
        spread = [rate - 1e9 / np.array([r["ns_max"] for r in sel]),
                  1e9 / np.array([r["ns_min"] for r in sel]) - rate]
        ax.errorbar([r["n_particles"] for r in sel], rate, yerr=spread, fmt="o-", capsize=3,
                    label=label)
    for ranks, lg in sorted(liggghts.items()):
        ax.plot([30000], [lg["platen_particle_steps_per_s"]], "s", ms=8,
                label=f"LIGGGHTS 3.8 tiles30k.in, {ranks} MPI rank{'s' if ranks > 1 else ''}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("particles")
    ax.set_ylabel("particle-steps per second (wall clock)")
    rounds = max(r["rounds"] for r in rows)
    ax.set_title("DEM throughput, 2-core machine: tiles of the settled bed under\n"
                 "the platen of tiles30k.in (same contact constants); "
                 f"median of {rounds} round{'s' if rounds > 1 else ''},\n"
                 "bars from the slowest to the fastest", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _print_large(res: dict) -> None:
    nt = res["threads"]
    print(f"30 000 spheres, {res['steps_per_phase']} steps gravity + {res['steps_per_phase']} "
          f"platen, medians of {res['repeats']}")
    for name, d in (("ours 1 thread ", res["large_1t"]), (f"ours {nt} threads", res["large_nt"]),
                    ("LIGGGHTS 1 rank", res["liggghts_1rank"]),
                    ("LIGGGHTS 2 ranks", res["liggghts_2ranks"])):
        print(f"  {name:17s} gravity {d['gravity_particle_steps_per_s']:.3g}, platen "
              f"{d['platen_particle_steps_per_s']:.3g} particle-steps/s")
    print(f"  ratio 1 core   gravity {res['ratio_1core_gravity']:.2f}x, platen "
          f"{res['ratio_1core_platen']:.2f}x")
    print(f"  ratio {nt} cores  gravity {res['ratio_2cores_gravity']:.2f}x, platen "
          f"{res['ratio_2cores_platen']:.2f}x")
    print(f"  parallel efficiency {100 * res['parallel_efficiency']:.0f} % on {nt} threads")
    print("  LIGGGHTS 2 ranks over 1 (rank 0): Pair time "
          + ", ".join(f"{res[f'liggghts_pair_speedup_{ph}']:.2f}x shorter ({ph})"
                      for ph in PHASES)
          + "; Other beyond half of one rank's "
          + ", ".join(f"{100 * res[f'liggghts_other_excess_{ph}']:.0f} %" for ph in PHASES)
          + " of the loop (waiting)")
    if len(res["runs"]) > 1:
        print(f"  round by round (1 core gravity / platen, {nt} cores gravity / platen, "
              "efficiency): " + "; ".join(
                  f"{r['ratio_1core_gravity']:.2f}x / {r['ratio_1core_platen']:.2f}x, "
                  f"{r['ratio_2cores_gravity']:.2f}x / {r['ratio_2cores_platen']:.2f}x, "
                  f"{100 * r['parallel_efficiency']:.0f} %" for r in res["runs"]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--liggghts", action="store_true")
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--plot", type=Path, default=None,
                    help="with --scaling: write the scaling figure (PNG) here")
    ap.add_argument("--breakage", action="store_true")
    ap.add_argument("--large", action="store_true",
                    help="only the 30 000-sphere tiles30k comparison (1 and all threads)")
    ap.add_argument("--large-steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=1, help="runs per figure (median); the "
                    "bed's runs alternate with LIGGGHTS's under --liggghts")
    ap.add_argument("--threads", type=int, default=None, help="--large/--scaling: thread count "
                    "of the multi-threaded runs (default all cores)")
    ap.add_argument("--large-worker", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.large_worker is not None:
        print(json.dumps(large_worker(args.large_worker, args.large_steps)))
        return 0
    if args.large:
        res = measure_large(args.large_steps, args.repeats, args.threads)
        if args.json:
            print(json.dumps(res))
        else:
            _print_large(res)
        return 0
    result = {"compile_s": compile_seconds()}
    warm_up()
    result.update(measure_bed(args.repeats, args.liggghts))
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if args.scaling:
        from dem._jit import max_threads

        nt = max_threads() if args.threads is None else args.threads
        sc = scaling(threads=(1, nt) if nt > 1 else (1,), repeats=args.repeats)
        result["scaling"] = sc
        one = [r for r in sc if r["threads"] == 1]
        result["scaling_cost_ratio"] = (one[-1]["ns_per_particle_step"]
                                        / one[0]["ns_per_particle_step"])
        if args.plot is not None:
            lig30k = {ranks: liggghts_tiles30k(ranks, repeats=args.repeats) for ranks in (1, 2)}
            result["scaling_liggghts_tiles30k"] = lig30k
            plot_scaling(sc, lig30k, args.plot)
    if args.breakage:
        result["breakage"] = measure_breakage(args.repeats)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"settling     {result['settle_particle_steps_per_s']:.3g} particle-steps/s")
    print(f"compression  {result['compress_particle_steps_per_s']:.3g} particle-steps/s")
    print(f"wall time    {result['wall_s']:.1f} s (settled after {result['settle_time_s']:.3f} s,"
          f" packing fraction {result['packing_fraction']:.3f})")
    print(f"compile      {result['compile_s']:.1f} s (cold cache)")
    print(f"peak memory  {result['peak_rss_mb']:.0f} MB")
    if args.liggghts:
        lg = result["liggghts"]
        print(f"LIGGGHTS     settling {lg['settle_particle_steps_per_s']:.3g}, compression "
              f"{lg['compress_particle_steps_per_s']:.3g} particle-steps/s")
        print(f"ratio        settling {result['ratio_settle']:.2f}x, compression "
              f"{result['ratio_compress']:.2f}x (medians of {result['repeats']} runs each)")
        if result["repeats"] > 1:
            print("  run by run " + ", ".join(
                f"{a:.2f}x / {b:.2f}x" for a, b in zip(result["ratio_settle_runs"],
                                                       result["ratio_compress_runs"],
                                                       strict=True)))
    if args.scaling:
        for row in result["scaling"]:
            print(f"N = {row['n_particles']:6d}, {row['threads']} thread(s): "
                  f"{row['ns_per_particle_step']:.1f} ns/particle-step")
        print(f"cost ratio 30000/300: {result['scaling_cost_ratio']:.2f}")
    if args.breakage:
        br = result["breakage"]
        print(f"breakage     wall {br['wall_s']:.1f} s ({br['wall_ratio']:.2f}x the run without "
              f"next to it; median of {len(br['wall_ratio_runs'])}), "
              f"compression {br['compress_particle_steps_per_s']:.3g} particle-steps/s, "
              f"{br['n_events']} events ({br['n_particles_final']} particles at the end), "
              f"handler {br['event_handler_s']:.2f} s "
              f"({br['event_handler_ms_per_event']:.1f} ms/event)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
