"""Where two threads lose against one: a timeline of each step of the threaded kernel.

    python studies/benchmarks/thread_timeline.py [--rev HEAD] [--tiles 10] [--threads 2]
                                                 [--calls 10] [--steps 150] [--json]

A timer around the parts of a step from Python sees only whole kernel calls, and ``perf``
samples (``kernel_profile.py``) do not say which thread waited for which. This script copies
``dem/`` of commit ``--rev`` (``kernel_ab.copy_base``) as the package ``dem_timeline``,
inserts reads of the CPU's cycle counter (``llvm.readcyclecounter``) into the copy's
:func:`dem.parallel._advance_threads` - at each step's start, before and after the forces'
parallel loop, when the walls are summed, and at the start and end of each range with the
thread that ran it - and runs it on ``kernel_ab.py``'s state (30 000 spheres in tiles, the
platen started) with one thread and with ``--threads``, in turn (1, N, N, 1, ...), each call
``--steps`` steps from a copy of that state. The copy is the kernel of ``--rev`` plus a few
stores per range: ~20 per step.

Printed per thread count, over every step but each call's first and last (median, 10th and
90th percentile, microseconds): the step, the forces' loop, each thread's busy time (the
sum of its ranges), the wait of each thread from its last range to the loop's end (the wall
sum of :func:`dem.parallel._walls_in_order` included), the loop's start (from entering it
to the first range) and end (from the last range or wall sum to leaving it), the ranges
taken over from another thread, and the serial rest of the step. Then the summary:
``work_inflation`` (the threads' summed busy time over one thread's, per step: the cores
slowing each other), ``wait_fraction`` (the mean wait at the loop's end over the loop) and
the efficiency of the median steps.

The anchors of the insertions are lines of ``dem/parallel.py``; when they change, the script
stops and names the one it did not find.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import kernel_ab  # noqa: E402

from dem._jit import set_threads  # noqa: E402

#: (anchor in dem/parallel.py, what replaces it): the cycle counter, and its reads
#: prof[step] = (step start, forces start, loop start, loop end, walls summed, step end),
#: ranges[step, c] = (start, end, thread)
PATCHES = (
    ("from numba.extending import intrinsic\n",
     "from numba.extending import intrinsic\nfrom llvmlite import ir\n"
     "from numba.np.ufunc.parallel import get_thread_id\n\n\n"
     "@intrinsic\ndef _cycles(typingctx):\n    sig = types.int64()\n\n"
     "    def codegen(context, builder, signature, args):\n"
     "        fnty = ir.FunctionType(ir.IntType(64), [])\n"
     "        fn = cgutils.get_or_insert_function(builder.module, fnty, "
     "'llvm.readcyclecounter')\n"
     "        return builder.call(fn, [])\n\n    return sig, codegen\n"),
    ("drift, n_threads):\n", "drift, n_threads, prof, ranges, step):\n"),
    ("    for t in prange(n_threads):", "    prof[step, 2] = _cycles()\n"
     "    for t in prange(n_threads):"),
    ("            p0 = bounds[c]\n            p1 = bounds[c + 1]\n            _init_range(",
     "            ranges[step, c, 0] = _cycles()\n            ranges[step, c, 2] = "
     "get_thread_id()\n            p0 = bounds[c]\n            p1 = bounds[c + 1]\n"
     "            _init_range("),
    ("            _publish(claimed, n_ranges + c)\n",
     "            ranges[step, c, 1] = _cycles()\n            _publish(claimed, n_ranges + c)\n"),
    ("            _walls_in_order(wall_force, wbuf, wany, chunk_out[:, 4], bounds, claimed)\n",
     "            _walls_in_order(wall_force, wbuf, wany, chunk_out[:, 4], bounds, claimed)\n"
     "            prof[step, 4] = _cycles()\n"),
    ("    last_pair_over = -1\n", "    prof[step, 3] = _cycles()\n    last_pair_over = -1\n"),
    ("break_idx, err,\n                     n_threads):",
     "break_idx, err,\n                     n_threads, prof, ranges):"),
    ("    for step in range(n_steps):\n", "    for step in range(n_steps):\n"
     "        prof[step, 0] = _cycles()\n"),
    ("advanced, n_threads)\n", "advanced, n_threads, prof, ranges, step)\n"),
    ("        advanced = _fuses(mode, step, n_steps)\n",
     "        advanced = _fuses(mode, step, n_steps)\n        prof[step, 1] = _cycles()\n"),
    ("break_idx, err)\n        if st >= 0:",
     "break_idx, err)\n        prof[step, 5] = _cycles()\n        if st >= 0:"),
)


def instrumented_copy(rev: str, into: Path):
    """``dem/`` of ``rev`` as ``dem_timeline`` with the reads of :data:`PATCHES`; returns its
    ``parallel`` module."""
    kernel_ab.copy_base(rev, into, "dem_timeline")
    path = into / "dem_timeline" / "parallel.py"
    text = path.read_text()
    for anchor, new in PATCHES:
        if text.count(anchor) != 1:
            raise SystemExit(f"{path} (from {rev}): the anchor {anchor.strip()!r} is found "
                             f"{text.count(anchor)} times, not once: update PATCHES")
        text = text.replace(anchor, new)
    path.write_text(text)
    sys.path.insert(0, str(into))
    import dem_timeline.parallel as TP

    return TP


def _steps(prof: np.ndarray, ranges: np.ndarray, n_threads: int, hz: float) -> np.ndarray:
    """Per step (each call's first and last left out): step, loop, busy of each thread, wait
    of each thread, loop start, loop end, ranges taken over, serial rest (us)."""
    us = 1e6 / hz
    n_ranges = ranges.shape[1]
    owner = np.arange(n_ranges) * n_threads // n_ranges
    rows = []
    for s in range(1, prof.shape[0] - 1):
        loop0, loop1 = prof[s, 2], prof[s, 3]
        busy = np.zeros(n_threads)
        last = np.full(n_threads, loop0)
        first = loop1
        for c in range(n_ranges):
            t = ranges[s, c, 2]
            busy[t] += ranges[s, c, 1] - ranges[s, c, 0]
            last[t] = max(last[t], ranges[s, c, 1])
            first = min(first, ranges[s, c, 0])
        done = max(last.max(), prof[s, 4])
        wait = loop1 - last  # from its last range (or the wall sum's start) on
        rows.append([(prof[s + 1, 0] - prof[s, 0]) * us, (loop1 - loop0) * us, *(busy * us),
                     *(wait * us), (first - loop0) * us, (loop1 - done) * us,
                     float(np.sum(ranges[s, :, 2] != owner)),
                     ((prof[s + 1, 0] - prof[s, 0]) - (loop1 - loop0)) * us])
    return np.array(rows)


def measure(rev: str = "HEAD", tiles: int = 10, threads: int = 2, calls: int = 10,
            steps: int = 150) -> dict:
    """The timelines of one and ``threads`` threads (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="thread_timeline_") as tmp:
        TP = instrumented_copy(rev, Path(tmp))
        sim = kernel_ab.tiles_state(tiles, threads)
        base = kernel_ab.state(sim)
        names = list(inspect.signature(TP._advance_threads.py_func).parameters)[1:-3]
        rows = {1: [], threads: []}
        hz = []
        for k in range(calls + 1):
            for t in (1, threads, threads, 1):
                arrays = {a: b.copy() for a, b in base.items()}
                prof = np.zeros((steps, 6), dtype=np.int64)
                ranges = np.zeros((steps, TP.RANGES_PER_THREAD * t, 3), dtype=np.int64)
                set_threads(t)
                w0 = time.perf_counter()
                status = TP._advance_threads(steps, *[arrays[a] for a in names], t, prof,
                                             ranges)
                w1 = time.perf_counter()
                if status != 0:
                    raise RuntimeError(f"{t} threads: kernel status {status}")
                if k == 0:  # compilation, first steps
                    continue
                # the counter's rate: its ticks over the call's wall time (steps 0 .. end)
                hz.append((prof[-1, 5] - prof[0, 0]) / (w1 - w0))
                rows[t].append((prof, ranges))
        sys.path.remove(tmp)
    rate = float(np.median(hz))
    out = {"rev": rev, "n_particles": sim.n, "threads": threads, "steps_per_call": steps,
           "calls": calls, "counter_hz": rate, "by_threads": {}}
    per = {t: np.vstack([_steps(p, r, t, rate) for p, r in runs]) for t, runs in rows.items()}
    for t, steps_t in per.items():
        cols = (["step_us", "loop_us"] + [f"busy{i}_us" for i in range(t)]
                + [f"wait{i}_us" for i in range(t)] + ["loop_start_us", "loop_end_us",
                                                       "taken_over", "serial_us"])
        out["by_threads"][t] = {c: {"median": float(np.median(steps_t[:, j])),
                                    "p10": float(np.percentile(steps_t[:, j], 10)),
                                    "p90": float(np.percentile(steps_t[:, j], 90))}
                                for j, c in enumerate(cols)}
    one, many = per[1], per[threads]
    out["work_inflation"] = float(np.median(many[:, 2:2 + threads].sum(axis=1))
                                  / np.median(one[:, 2]))
    out["wait_fraction"] = float(many[:, 2 + threads:2 + 2 * threads].mean()
                                 / many[:, 1].mean())
    out["efficiency"] = float(np.median(one[:, 0]) / (threads * np.median(many[:, 0])))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="HEAD", help="the commit whose kernel is timed")
    ap.add_argument("--tiles", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--calls", type=int, default=10)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.threads < 2 or args.steps < 3 or args.calls < 1:
        ap.error("--threads 2 or more, --steps 3 or more, --calls 1 or more")
    out = measure(args.rev, args.tiles, args.threads, args.calls, args.steps)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"{out['n_particles']} spheres, {args.calls} x 4 calls of {args.steps} steps, "
          f"{args.rev}; microseconds per step (median, p10-p90)")
    for t, cols in out["by_threads"].items():
        print(f"{t} thread(s):")
        for c, q in cols.items():
            print(f"  {c:>14} {q['median']:9.1f}  ({q['p10']:.1f}-{q['p90']:.1f})")
    print(f"work inflation {out['work_inflation']:.3f} (busy time summed over the threads / "
          f"one thread's); waiting at the loop's end {100 * out['wait_fraction']:.1f} % of "
          f"the loop; efficiency of the median steps {out['efficiency']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
