"""The time step of an earlier commit against this checkout's, in one process.

    python studies/benchmarks/kernel_ab.py --base REV [--tiles 10 [--sorted] | --bed]
                                           [--threads 1 2]
                                           [--chunks 10] [--steps 150] [--pending-rebuild]
                                           [--json]

On a shared host separate processes can differ by 10-40 % within minutes, more than most
changes to the kernel. This script copies ``dem/`` of commit ``REV`` (``git archive``) into
a temporary directory as the package ``dem_base``, builds one state with this checkout's
engine (``dem_throughput.py``'s ``tiles_simulation``: k x k tiles of the settled bed, the
contact constants of ``tiles30k.in``, the platen started; 10 x 10 = 30 000 spheres), gives
each engine and thread count its own copy of the state's arrays, and runs their kernels
(``_advance``, ``_advance_threads``) in turn, ``--chunks`` calls of ``--steps`` steps each.
Printed per engine and thread count: the smallest and the median wall time per
particle-step, the two-thread efficiency of each engine (from its smallest times), and
whether every copy ended in the same bits (positions, velocities, angular velocities,
forces and torques). ``--bed`` takes the state of the 300-sphere bed of
``dem_throughput.py --liggghts`` at the end of its compression (``dem.scenarios.bed()``,
the platen still moving) in place of the tiles; the bed runs on one thread, so give it
``--threads 1``. ``--sorted`` numbers the tiles at random and
then sorts them into rows of cells (``Simulation.sort_particles``), as ``bed()`` numbers
4000 spheres or more: unlike the tiles' own order, the threads' ranges then have pairs
between them. ``--pending-rebuild`` starts
every call with a rebuild pending, as a call after break events does (``--steps 1``: the
cost of such a call).

The kernels' arguments are matched by name, so a base whose kernels take an array this
checkout no longer keeps (``pair_c`` before 2026-12-22) gets a zero array of its shape, and a
base from before the wall-major shear histories (2026-12-24) gets them particle-major. The
base is compiled on first use (its numba cache lives in the temporary directory).
"""

from __future__ import annotations

import argparse
import inspect
import io
import json
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import dem_throughput  # noqa: E402

import dem.kernel as K  # noqa: E402
from dem._jit import set_threads  # noqa: E402
from dem.checkpoint import _particle_major  # noqa: E402

#: Arrays that older kernels took and this checkout no longer keeps: name -> columns.
RETIRED = {"pair_c": 8}
#: Kernel argument name -> Simulation or Particles attribute.
PARTICLE_ARGS = {"x": "x", "v": "v", "w": "omega", "f": "f", "tq": "torque",
                 "radius": "radius", "mass": "mass", "inv_mass": "inv_mass",
                 "inv_inertia": "inv_inertia", "strength": "strength", "damage": "damage",
                 "family": "family", "sib": "sibling_flag", "max_fn": "max_normal_force",
                 "sum_fn": "sum_normal_force", "n_fn": "n_normal", "x_ref": "x_ref",
                 "break_idx": "break_index"}


def copy_base(rev: str, into: Path, name: str = "dem_base") -> None:
    """``dem/`` of ``rev`` as the package ``name`` under ``into``."""
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=HERE, check=True,
                          capture_output=True, text=True).stdout.strip()
    tar = subprocess.run(["git", "archive", rev, "dem"], cwd=root, check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        # our own repository's files; the "data" filter where this Python has it (3.11.4+)
        t.extractall(into, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    (into / "dem").rename(into / name)
    pattern = re.compile(r"\b(from|import) dem(\.| import)")
    for py in (into / name).glob("*.py"):
        py.write_text(pattern.sub(lambda m: f"{m.group(1)} {name}{m.group(2)}",
                                  py.read_text()))


def state(sim) -> dict:
    """Copies of every array a kernel takes, by argument name."""
    p = sim.particles
    arrays = {name: getattr(p, attr).copy() for name, attr in PARTICLE_ARGS.items()}
    for name in ("pw_c", "pair_i", "pair_j", "pair_h", "pair_start", "wall_kind",
                 "wall_geom", "wall_vel", "wall_h", "wall_force", "wall_force_sum", "box",
                 "consts", "fparams", "iparams", "err"):
        arrays[name] = getattr(sim, name).copy()
    for name, columns in RETIRED.items():
        arrays[name] = np.zeros((sim.pair_i.shape[0], columns))
    return arrays


def call(kernel, arrays: dict, steps: int, threads: int) -> int:
    names = list(inspect.signature(kernel.py_func).parameters)
    # the threads' argument: n_threads, n_chunks before the ranges per thread (an older base)
    threaded = names[-1] in ("n_threads", "n_chunks")
    args = [steps] + [arrays[n] for n in names[1:-1 if threaded else None]]
    if threaded:
        set_threads(threads)
        args.append(threads)
    return int(kernel(*args))


def compressed_bed():
    """The default bed (:func:`dem.scenarios.bed`) at the end of its compression."""
    from dem.scenarios import bed

    _, sim = bed(progress=False, record_contacts=True)
    sim.contact_records.clear()
    return sim


def tiles_state(tiles: int = 10, threads: int = 1, sorted_cells: bool = False):
    """``tiles`` x ``tiles`` tiles of the settled bed in ``tiles30k.in``'s set-up
    (``dem_throughput.tiles_simulation``), 50 steps under gravity, then the platen started and
    100 steps more: the state the tiles' benchmarks start from. ``sorted_cells`` numbers the
    tiles at random and sorts them into rows of cells first, as ``bed()`` numbers 4000 spheres
    or more."""
    sim = dem_throughput.tiles_simulation(tiles, threads, liggghts_contact=True)
    if sorted_cells:
        sim.renumber(np.random.default_rng(20261223).permutation(sim.n))
        sim.sort_particles()
    sim.run(sim.time + 50 * sim.dt, progress=False)
    dem_throughput.platen_phase(sim)
    sim.run(sim.time + 100 * sim.dt, progress=False)
    return sim


def measure(base: str, tiles: int = 10, threads=(1, 2), chunks: int = 10,
            steps: int = 150, pending_rebuild: bool = False, use_bed: bool = False,
            sorted_cells: bool = False) -> dict:
    with tempfile.TemporaryDirectory(prefix="kernel_ab_") as tmp:
        copy_base(base, Path(tmp))
        sys.path.insert(0, tmp)
        import dem_base.kernel as BK
        import dem_base.parallel as BP

        import dem.parallel as P

        if use_bed:
            sim = compressed_bed()
        else:
            sim = tiles_state(tiles, max(threads), sorted_cells)
        kernels = {"base": (BK._advance, BP._advance_threads), "head": (K._advance,
                                                                       P._advance_threads)}
        cases = [(engine, t) for engine in kernels for t in threads]
        arrays = {case: state(sim) for case in cases}
        if "row = p * nw + kw" in (Path(tmp) / "dem_base" / "forces.py").read_text():
            for t in threads:  # a base before the wall-major histories: the checkpoints' rows
                arrays["base", t]["wall_h"] = _particle_major(
                    arrays["base", t]["wall_h"].reshape(sim.wall_history().shape))
        for engine, t in cases:  # compile (or load), and the first steps
            assert call(kernels[engine][t > 1], arrays[engine, t], 10, t) == 0
        ns = {case: [] for case in cases}
        flag = {"base": BK.I_REBUILD, "head": K.I_REBUILD}
        for _ in range(chunks):
            for engine, t in cases:
                if pending_rebuild:
                    arrays[engine, t]["iparams"][flag[engine]] = 1
                t0 = time.perf_counter()
                status = call(kernels[engine][t > 1], arrays[engine, t], steps, t)
                ns[engine, t].append((time.perf_counter() - t0) / (steps * sim.n) * 1e9)
                if status != 0:
                    raise RuntimeError(f"{engine}, {t} threads: kernel status {status}")
        ref = arrays[cases[0]]
        same = all(np.array_equal(arrays[c][k], ref[k]) for c in cases
                   for k in ("x", "v", "w", "f", "tq"))
        sys.path.remove(tmp)
    rows = [{"engine": engine, "threads": t, "min_ns": min(ns[engine, t]),
             "median_ns": statistics.median(ns[engine, t])} for engine, t in cases]
    out = {"base": base, "n_particles": sim.n, "sorted_cells": bool(sorted_cells),
           "steps_per_chunk": steps, "chunks": chunks,
           "pending_rebuild": bool(pending_rebuild), "same_bits": bool(same), "rows": rows}
    if len(threads) > 1 and 1 in threads:
        t = max(threads)
        out["efficiency"] = {engine: min(ns[engine, 1]) / (t * min(ns[engine, t]))
                             for engine in kernels}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the earlier commit (any git revision)")
    ap.add_argument("--tiles", type=int, default=10)
    ap.add_argument("--bed", action="store_true",
                    help="the compressed 300-sphere bed in place of the tiles")
    ap.add_argument("--sorted", action="store_true",
                    help="the tiles numbered at random, then sorted into rows of cells")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--chunks", type=int, default=10)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--pending-rebuild", action="store_true",
                    help="every call starts with a rebuild pending (as after break events)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.sorted and args.bed:
        ap.error("--sorted renumbers the tiles; the bed (--bed) keeps its own numbering")
    out = measure(args.base, args.tiles, tuple(args.threads), args.chunks, args.steps,
                  args.pending_rebuild, args.bed, args.sorted)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{out['n_particles']} spheres{' sorted into cells' if out['sorted_cells'] else ''}, "
          f"{out['chunks']} chunks of {out['steps_per_chunk']} "
          f"steps in turn{', each after a pending rebuild' if out['pending_rebuild'] else ''}; "
          f"base = {out['base']}, head = this checkout")
    for r in out["rows"]:
        print(f"  {r['engine']:5s} {r['threads']} thread(s): min {r['min_ns']:.1f}, median "
              f"{r['median_ns']:.1f} ns per particle-step")
    for engine, e in out.get("efficiency", {}).items():
        print(f"  {engine} efficiency on {max(args.threads)} threads: {e:.2f}")
    print(f"  same bits in every copy: {out['same_bits']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
