"""What checkpoints cost: the default study's bed with and without them, in one run.

    python studies/benchmarks/checkpoint_cost.py [--intervals 0.1 0.02] [--json]

For each checkpoint interval (simulated seconds; "none" = no checkpoints) the bed realisation
of ``multiscale study peppercorn`` is run once; printed: wall time, number of checkpoints,
time spent writing them (mean per file), the newest file's size, the overhead against the run
without checkpoints (a ratio measured in this one run: the machine is noisy), and the time to
load the newest periodic checkpoint and resume the run from it. Every checkpointed run is
also checked to end bit-identical to the run without checkpoints.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import dem.checkpoint as C
from dem.checkpoint import checkpoint_files, load_checkpoint
from multiscale.config import load_config
from multiscale.ensemble import run_bed
from multiscale.materials import get_material


def _same(a, b) -> bool:
    return all(np.array_equal(a.dataset[v].values, b.dataset[v].values)
               for v in a.dataset.variables)


@contextlib.contextmanager
def _timed_saves():
    """While open, every checkpoint written appends (seconds, bytes) to the yielded list
    (``run_bed`` builds its own :class:`Checkpointer`; a subclass takes its place)."""
    written: list[tuple[float, int]] = []

    class Timed(C.Checkpointer):
        def save(self, phase):
            t = time.perf_counter()
            path = super().save(phase)
            written.append((time.perf_counter() - t, path.stat().st_size))
            return path

    original = C.Checkpointer
    C.Checkpointer = Timed
    try:
        yield written
    finally:
        C.Checkpointer = original


def measure(intervals: list[float], seed: int = 20261212) -> dict:
    config = load_config("peppercorn")
    mat = get_material("peppercorn")
    strength, breakage = mat.strength(), mat.breakage()
    run_bed(config, mat, strength, breakage, seed, progress=False)  # warm-up (compile)
    t0 = time.perf_counter()
    plain = run_bed(config, mat, strength, breakage, seed, progress=False)
    base = time.perf_counter() - t0
    rows = [{"interval_s": None, "wall_s": base, "checkpoints": 0}]
    for interval in intervals:
        cfg = load_config("peppercorn")
        cfg["bed"]["checkpoint_interval_s"] = interval
        with tempfile.TemporaryDirectory() as tmp, _timed_saves() as written:
            t0 = time.perf_counter()
            run = run_bed(cfg, mat, strength, breakage, seed, progress=False,
                          checkpoint_dir=tmp)
            wall = time.perf_counter() - t0
            first = list(written)  # the saves of this run (the resumed run adds more)
            files = checkpoint_files(tmp)
            t0 = time.perf_counter()
            load_checkpoint(files[-1])
            load = time.perf_counter() - t0
            # resume from the older kept file (the periodic/"settled" one before the last)
            Path(files[0]).unlink()
            t0 = time.perf_counter()
            resumed = run_bed(cfg, mat, strength, breakage, seed, progress=False,
                              checkpoint_dir=tmp)
            resume_wall = time.perf_counter() - t0
        seconds = [w for w, _ in first]
        rows.append({"interval_s": interval, "wall_s": wall, "checkpoints": len(first),
                     "write_s_total": float(np.sum(seconds)),
                     "write_ms_mean": 1e3 * float(np.mean(seconds)),
                     "largest_file_mb": max(s for _, s in first) / 1e6,
                     "overhead_ratio": wall / base, "load_s": load,
                     "resume_from_previous_s": resume_wall,
                     "identical_to_plain": _same(run, plain) and _same(resumed, plain)})
    return {"particles": int(config["bed"]["n_particles"]), "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intervals", type=float, nargs="+", default=[0.1, 0.02])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = measure(args.intervals)
    if args.json:
        print(json.dumps(out))
        return
    print(f"bed of {out['particles']} particles (the default study's realisation)")
    print(f"{'interval (s)':>13}{'wall (s)':>10}{'files':>7}{'write (s)':>11}{'ms/file':>9}"
          f"{'MB':>7}{'ratio':>8}{'load (s)':>10}{'resume (s)':>12}{'identical':>11}")
    for r in out["rows"]:
        if r["interval_s"] is None:
            print(f"{'none':>13}{r['wall_s']:>10.2f}{0:>7}")
            continue
        print(f"{r['interval_s']:>13g}{r['wall_s']:>10.2f}{r['checkpoints']:>7}"
              f"{r['write_s_total']:>11.2f}{r['write_ms_mean']:>9.0f}"
              f"{r['largest_file_mb']:>7.1f}{r['overhead_ratio']:>8.2f}{r['load_s']:>10.2f}"
              f"{r['resume_from_previous_s']:>12.2f}{str(r['identical_to_plain']):>11}")


if __name__ == "__main__":
    main()
