"""What a neighbour-list rebuild costs, on one thread and in threads.

    python studies/benchmarks/rebuild_speed.py [--tiles 1 3 10] [--repeats 11] [--json]

For k x k tiles of the settled bed in the set-up of ``tiles30k.in`` (``dem_throughput.py``'s
``tiles_simulation``; 10 x 10 = 30 000 spheres) the pair list is built from the same state
by the one-thread builder (:func:`dem.grid._build_pairs`, what ``Simulation(threads=1)`` and
a pending rebuild at the start of a kernel call use) and by the threaded one
(:func:`dem.parallel._build_pairs_threads`, what a rebuild within a threaded step uses) on
all cores numba may use, alternating, ``--repeats`` times each; printed: the smallest and
the median wall time of each, their ratio (from the smallest times of this one run: the
machine is noisy), the cost of the cell sort alone (serial in both) and whether both built
the same list. The state, the arrays and the old list whose histories are carried over are
those of a running simulation after its first steps.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import dem_throughput  # noqa: E402

import dem.kernel as K  # noqa: E402
from dem._jit import max_threads, set_threads  # noqa: E402
from dem.grid import _build_pairs, _sort_into_cells  # noqa: E402
from dem.parallel import _build_pairs_threads  # noqa: E402


def measure(k: int, repeats: int = 11, threads: int | None = None) -> dict:
    """Build times (s) of the pair list of k x k tiles, one thread and ``threads``."""
    threads = max_threads() if threads is None else threads
    sim = dem_throughput.tiles_simulation(k, 1, liggghts_contact=True)
    sim.run(sim.time + 50 * sim.dt, progress=False)
    p = sim.particles
    n = sim.n
    n_pairs = int(sim.iparams[K.I_NPAIRS])
    box, cell, skin = sim.box, float(sim.fparams[K.F_CELL]), float(sim.fparams[K.F_SKIN])
    lists = {name: [a.copy() for a in (sim.pair_i, sim.pair_j, sim.pair_h, sim.pair_start)]
             for name in ("one", "threads")}

    def build(name):
        pi, pj, ph, ps = (a.copy() for a in lists[name])  # the old list, as the kernel has it
        err = sim.err.copy()
        t0 = time.perf_counter()
        if name == "one":
            count = _build_pairs(n, p.x, p.radius, p.x_ref.copy(), box, cell, skin, pi, pj,
                                 ph, ps, n_pairs, n, err)
        else:
            set_threads(threads)
            count = _build_pairs_threads(n, p.x, p.radius, p.x_ref.copy(), box, cell, skin,
                                         pi, pj, ph, ps, n_pairs, n, err, threads)
        seconds = time.perf_counter() - t0
        return seconds, count, (pi[:count], pj[:count], ph[:count], ps[: n + 1])

    built = {name: build(name) for name in lists}  # compiles (or loads) both
    same = built["one"][1] == built["threads"][1] == n_pairs and all(
        np.array_equal(a, b) for a, b in zip(built["one"][2], built["threads"][2], strict=True))
    times: dict[str, list[float]] = {"one": [], "threads": [], "cells": []}
    for _ in range(repeats):
        for name in ("one", "threads"):
            times[name].append(build(name)[0])
        t0 = time.perf_counter()
        _sort_into_cells(n, p.x, box, cell, sim.err.copy())
        times["cells"].append(time.perf_counter() - t0)
    return {
        "n_particles": n, "n_pairs": n_pairs, "threads": threads, "same_list": bool(same),
        **{f"{name}_min_ms": 1e3 * min(t) for name, t in times.items()},
        **{f"{name}_median_ms": 1e3 * statistics.median(t) for name, t in times.items()},
        "speedup": min(times["one"]) / min(times["threads"]),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles", type=int, nargs="+", default=[1, 3, 10])
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--threads", type=int, default=None, help="default: all numba may use")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = [measure(k, args.repeats, args.threads) for k in args.tiles]
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'spheres':>8}{'pairs':>8}{'threads':>8}{'1 thread ms':>13}{'threads ms':>12}"
          f"{'speedup':>9}{'cell sort ms':>14}{'same list':>11}")
    for r in rows:
        print(f"{r['n_particles']:>8}{r['n_pairs']:>8}{r['threads']:>8}{r['one_min_ms']:>13.2f}"
              f"{r['threads_min_ms']:>12.2f}{r['speedup']:>9.2f}{r['cells_min_ms']:>14.2f}"
              f"{str(r['same_list']):>11}")
    print("(smallest of the repeats; medians in --json)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
