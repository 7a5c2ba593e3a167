"""What the particles' numbering costs at 30 000 spheres, and what sorting them gives back.

The 10 x 10 tiles of ``tiles30k.in``'s set-up (``dem_throughput.tiles_simulation``, its
contact constants, under gravity), numbered three ways: in tile order (as the benchmark
builds them: neighbours are rarely more than one tile, 300 rows, apart), at random (as a
packing generator or another code may write a packing; seeded), and at random then sorted
by :meth:`dem.simulation.Simulation.sort_particles` (rows of cells,
:func:`dem.grid.cell_order`). Each runs on
one thread and on ``--threads`` (default all cores numba may use): first 300 steps that
build the lists and load the kernels, then ``--rounds`` chunks of ``--steps`` steps, the
three numberings taking turns (the host's speed drifts by 1.5x within minutes); printed:
the best chunk's particle-steps per kernel wall-clock second. The three are the same bed,
so the rates compare the order the engine visits particles and pairs in (and, on several
threads, how many pairs cross the threads' ranges).

    python studies/benchmarks/numbering.py [--steps 300] [--rounds 5] [--threads 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import dem_throughput  # noqa: E402

from dem._jit import max_threads  # noqa: E402

NUMBERINGS = ("tiles", "random", "sorted")


def simulations(threads: int) -> dict:
    """The bed in its three numberings, each run 300 steps (lists built, kernels loaded)."""
    sims = {}
    for numbering in NUMBERINGS:
        sim = dem_throughput.tiles_simulation(10, threads, liggghts_contact=True)
        if numbering != "tiles":
            sim.renumber(np.random.default_rng(20261222).permutation(sim.n))
        if numbering == "sorted":
            sim.sort_particles()
        sim.run(sim.time + 300 * sim.dt, progress=False)
        sims[numbering] = sim
    return sims


def rates(threads: int, steps: int, rounds: int) -> dict:
    """Best particle-steps per kernel wall-clock second of each numbering over ``rounds``
    chunks of ``steps`` steps, the numberings taking turns (the host's speed drifts by
    1.5x within minutes: turns give each numbering the same fast and slow minutes)."""
    sims = simulations(threads)
    best = dict.fromkeys(NUMBERINGS, 0.0)
    for _ in range(rounds):
        for numbering, sim in sims.items():
            w0, s0 = sim.kernel_wall_seconds, sim.particle_steps
            sim.run(sim.time + steps * sim.dt, progress=False)
            best[numbering] = max(best[numbering], (sim.particle_steps - s0)
                                  / (sim.kernel_wall_seconds - w0))
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300, help="steps per chunk")
    parser.add_argument("--rounds", type=int, default=5, help="chunks per numbering")
    parser.add_argument("--threads", type=int, default=None,
                        help="the multi-threaded runs' thread count (default all cores)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    threads = max_threads() if args.threads is None else args.threads
    dem_throughput.warm_up()
    out: dict = {"n_particles": 30000, "steps": args.steps, "rounds": args.rounds,
                 "threads": threads}
    for t in sorted({1, threads}):
        for numbering, r in rates(t, args.steps, args.rounds).items():
            out[f"{numbering}_{t}t_particle_steps_per_s"] = r
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"30 000 spheres under gravity, best of {args.rounds} chunks of {args.steps} steps: "
          "particle-steps per second")
    for t in sorted({1, threads}):
        row = [out[f"{k}_{t}t_particle_steps_per_s"] for k in ("tiles", "random", "sorted")]
        print(f"  {t} thread(s): tile order {row[0]:.3g}   random {row[1]:.3g}   "
              f"random, then sorted {row[2]:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
