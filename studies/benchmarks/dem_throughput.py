"""DEM throughput on the default 300-particle bed (no breakage), one core.

Prints particle-steps per second for the settling and the compression phase (kernel CPU time),
the whole scenario's wall time, the JIT compile time on a cold cache (a fresh NUMBA_CACHE_DIR in
a subprocess) and the peak resident memory. ``--json`` prints one JSON object with keys
settle_particle_steps_per_s, compress_particle_steps_per_s, wall_s, compile_s, peak_rss_mb.
``--liggghts`` also runs LIGGGHTS 3.8 on the same scenario (``liggghts_rate.measure_liggghts``)
and prints the ratio per phase. ``--scaling`` prints the cost per particle-step for 300, 2700
and 30 000 particles (tiles of the settled LIGGGHTS packing in a larger box, under a platen).
``--breakage`` also runs the same bed with peppercorn breakage (Table 4 strengths, Table 5
breakage function, 1 mm smallest fragment, :mod:`dem.breakage`) and prints its wall time, the
compression particle-steps per second, the number of break events and the wall time spent in
the event handler (keys under ``breakage`` in the JSON).

    python studies/benchmarks/dem_throughput.py [--json] [--liggghts] [--scaling] [--breakage]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PACKING = HERE.parents[1] / "tests" / "data" / "liggghts" / "settled_bed_seed49979687.csv"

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


def scaling(tiles=(1, 3, 10), steps=2000) -> list[dict]:
    """Cost per particle-step for k x k tiles of the settled packing (42 mm apart) in a box."""
    from dem.particles import Particles
    from dem.scenarios import load_packing
    from dem.simulation import Simulation
    from dem.walls import Plane, floor, platen

    pk = load_packing(PACKING)
    out = []
    for k in tiles:
        shifts = [(0.042 * (a - (k - 1) / 2), 0.042 * (b - (k - 1) / 2))
                  for a in range(k) for b in range(k)]
        x = np.concatenate([pk["x"] + [sx, sy, 0.0] for sx, sy in shifts])
        r = np.tile(pk["radius"], k * k)
        m = np.tile(pk["mass"], k * k)
        p = Particles(len(r))
        p.add(x, r, mass=m)
        h = 0.021 * k + 0.005
        top = float(np.max(x[:, 2] + r))
        walls = [floor(0.0, "base"), platen(top + 2e-5, 0.05),
                 Plane((-h, 0, 0), (1, 0, 0), name="x0"), Plane((h, 0, 0), (-1, 0, 0), name="x1"),
                 Plane((0, -h, 0), (0, 1, 0), name="y0"), Plane((0, h, 0), (0, -1, 0), name="y1")]
        sim = Simulation(p, walls, dt=2e-6, speed_limit=50.0,
                         box=[[-h - 1e-3, -h - 1e-3, -1e-3], [h + 1e-3, h + 1e-3, top + 5e-3]])
        sim.run(1e-4, progress=False)  # build lists, first steps
        c0, s0 = sim.kernel_seconds, sim.particle_steps
        sim.run(sim.time + steps * sim.dt, progress=False)
        ns = (sim.kernel_seconds - c0) / (sim.particle_steps - s0) * 1e9
        out.append({"n_particles": p.n, "ns_per_particle_step": ns})
    return out


def measure_liggghts() -> dict:
    spec = importlib.util.spec_from_file_location("liggghts_rate", HERE / "liggghts_rate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.measure_liggghts()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--liggghts", action="store_true")
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--breakage", action="store_true")
    args = ap.parse_args(argv)
    result = {"compile_s": compile_seconds()}
    warm_up()
    result.update(run_bed())
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if args.liggghts:
        lig = measure_liggghts()
        result["liggghts"] = {k: lig[k] for k in ("settle_particle_steps_per_s",
                                                  "compress_particle_steps_per_s", "wall_s")}
        result["ratio_settle"] = (result["settle_particle_steps_per_s"]
                                  / lig["settle_particle_steps_per_s"])
        result["ratio_compress"] = (result["compress_particle_steps_per_s"]
                                    / lig["compress_particle_steps_per_s"])
    if args.scaling:
        sc = scaling()
        result["scaling"] = sc
        result["scaling_cost_ratio"] = (sc[-1]["ns_per_particle_step"]
                                        / sc[0]["ns_per_particle_step"])
    if args.breakage:
        result["breakage"] = run_bed_breakage()
        result["breakage"]["wall_ratio"] = result["breakage"]["wall_s"] / result["wall_s"]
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
              f"{result['ratio_compress']:.2f}x")
    if args.scaling:
        for row in result["scaling"]:
            print(f"N = {row['n_particles']:6d}: "
                  f"{row['ns_per_particle_step']:.1f} ns/particle-step")
        print(f"cost ratio 30000/300: {result['scaling_cost_ratio']:.2f}")
    if args.breakage:
        br = result["breakage"]
        print(f"breakage     wall {br['wall_s']:.1f} s ({br['wall_ratio']:.2f}x no breakage), "
              f"compression {br['compress_particle_steps_per_s']:.3g} particle-steps/s, "
              f"{br['n_events']} events ({br['n_particles_final']} particles at the end), "
              f"handler {br['event_handler_s']:.2f} s "
              f"({br['event_handler_ms_per_event']:.1f} ms/event)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
