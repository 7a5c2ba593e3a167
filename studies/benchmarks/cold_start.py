"""Cold start: what numba's compilation costs the first run of ``multiscale study peppercorn``.

Runs the study twice, each time in a fresh interpreter with the same new, empty
``NUMBA_CACHE_DIR``: the first run (cold) compiles every kernel it calls and writes the cache,
the second (warm) loads them. Their difference is the compile cost (wall and CPU seconds of
each interpreter; the CPU figures are the robust ones on a shared machine).

In the cold run a listener on numba's ``numba:compile`` event (fired on a cache miss only)
times every compilation in CPU seconds: per compiled function, summed over its signatures,
the inclusive seconds (with the functions it compiled on the way: ``_advance`` compiles
``_rebuild``, ...) and the exclusive ones (its own share). Numba internals (``numba.*``
overloads such as ``np.zeros``) are summed per overload name. The script lists the functions
compiled for more than one signature (e.g. once for a literal argument) and numba's "cannot
cache" warnings (a kernel that would recompile at every run). The warm run reports how many
kernels were loaded from the cache and whether anything compiled.

The study's own summary numbers (DEM broken, PBM broken) are printed too, so that a change
that speeds up the start can be checked not to move them.

    python studies/benchmarks/cold_start.py [--json] [--quick] [--top N]

``--quick`` runs ``multiscale study peppercorn --quick`` (smaller; compiles the same kernels).
The machine may be shared: compare the cold and warm figures of one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import json, sys, time, warnings
t_start, c_start = time.perf_counter(), time.process_time()
from numba.core import event

class CompileTimer(event.Listener):
    def __init__(self):
        self.stack, self.rows = [], []
    def on_start(self, ev):
        self.stack.append([time.process_time(), 0.0])
    def on_end(self, ev):
        t0, nested = self.stack.pop()
        seconds = time.process_time() - t0
        if self.stack:
            self.stack[-1][1] += seconds
        f = ev.data["dispatcher"].py_func
        self.rows.append({"function": f"{f.__module__}.{f.__qualname__}",
                          "signature": str(ev.data["args"]),
                          "inclusive_s": seconds, "exclusive_s": seconds - nested,
                          "top_level": not self.stack})

timer = CompileTimer()
event.register("numba:compile", timer)
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from multiscale.cli import main
    import contextlib, io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["study", "peppercorn", "--output", sys.argv[1], "--json"] + sys.argv[2:])
t_total, c_total = time.perf_counter() - t_start, time.process_time() - c_start
summary = json.loads(buf.getvalue().strip().splitlines()[-1])
import numba
from numba.core.registry import CPUDispatcher
hits = misses = 0
import gc
for obj in gc.get_objects():
    if isinstance(obj, CPUDispatcher):
        hits += sum(obj.stats.cache_hits.values())
        misses += sum(obj.stats.cache_misses.values())
cannot = sorted({str(w.message) for w in caught if "cache" in str(w.message).lower()})
print(json.dumps({"exit_code": code, "total_s": t_total, "cpu_s": c_total,
                  "compiles": timer.rows,
                  "cache_hits": hits, "cache_misses": misses, "cannot_cache": cannot,
                  "numbers": summary.get("numbers", {}), "timings": summary.get("timings", {}),
                  "numba": numba.__version__}))
"""


def _child(cache: str, output: str, quick: bool) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    args = [sys.executable, "-c", CHILD, output] + (["--quick"] if quick else [])
    t0 = time.perf_counter()
    out = subprocess.run(args, env=env, check=True, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result["wall_s"] = wall  # interpreter start and imports included
    return result


def _per_kernel(rows: list[dict]) -> list[dict]:
    """One row per compiled function: signatures compiled, inclusive and exclusive seconds
    (summed over its signatures); numba internals summed by overload name."""
    table: dict[str, dict] = {}
    for r in rows:
        name = r["function"]
        if name.startswith("numba."):
            name = "numba internals (" + name.split(".<locals>")[0].rsplit(".", 1)[-1] + ")"
        row = table.setdefault(name, {"function": name, "signatures": 0, "inclusive_s": 0.0,
                                      "exclusive_s": 0.0})
        row["signatures"] += 1
        row["inclusive_s"] += r["inclusive_s"]
        row["exclusive_s"] += r["exclusive_s"]
    return sorted(table.values(), key=lambda r: -r["exclusive_s"])


def measure(quick: bool = False) -> dict:
    """Cold and warm runs of the study (module docstring)."""
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        cold = _child(cache, str(Path(out) / "cold"), quick)
        warm = _child(cache, str(Path(out) / "warm"), quick)
    kernels = _per_kernel(cold["compiles"])
    compile_s = sum(r["exclusive_s"] for r in kernels)
    own = [r for r in kernels if not r["function"].startswith("numba internals")]
    return {
        "study": "peppercorn" + (" --quick" if quick else ""),
        "cold_s": cold["wall_s"], "warm_s": warm["wall_s"],
        "cold_minus_warm_s": cold["wall_s"] - warm["wall_s"],
        "cold_cpu_s": cold["cpu_s"], "warm_cpu_s": warm["cpu_s"],
        "cold_minus_warm_cpu_s": cold["cpu_s"] - warm["cpu_s"],
        "compile_s": compile_s,
        "n_compiled_functions": len(own),
        "n_compiled_signatures": sum(r["signatures"] for r in kernels),
        "functions_compiled_more_than_once": [r["function"] for r in own if r["signatures"] > 1],
        "per_kernel_compile_s": kernels,
        "cold_stage_timings_s": cold["timings"], "warm_stage_timings_s": warm["timings"],
        "warm_compiles": len(warm["compiles"]), "warm_cache_hits": warm["cache_hits"],
        "cannot_cache_warnings": sorted(set(cold["cannot_cache"]) | set(warm["cannot_cache"])),
        "dem_broken": cold["numbers"].get("dem_broken"),
        "pbm_broken": cold["numbers"].get("pbm_broken"),
        "same_numbers_warm": cold["numbers"] == warm["numbers"],
        "numba": cold["numba"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="the study's --quick variant")
    ap.add_argument("--top", type=int, default=15, help="kernels listed (text output)")
    args = ap.parse_args(argv)
    r = measure(quick=args.quick)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"multiscale study {r['study']}: cold {r['cold_s']:.1f} s, warm {r['warm_s']:.1f} s "
          f"wall (difference {r['cold_minus_warm_s']:.1f} s); CPU cold {r['cold_cpu_s']:.1f} s, "
          f"warm {r['warm_cpu_s']:.1f} s (difference {r['cold_minus_warm_cpu_s']:.1f} s)")
    print(f"compilation {r['compile_s']:.1f} s CPU in {r['n_compiled_signatures']} signatures "
          f"of {r['n_compiled_functions']} functions")
    print(f"warm run: {r['warm_compiles']} compilations, {r['warm_cache_hits']} cache loads; "
          f"'cannot cache' warnings: {r['cannot_cache_warnings'] or 'none'}")
    print(f"compiled more than once: {r['functions_compiled_more_than_once'] or 'none'}")
    print(f"numbers: DEM broken {r['dem_broken']}, PBM broken {r['pbm_broken']} "
          f"(warm run the same: {r['same_numbers_warm']})")
    print(f"{'function (CPU seconds)':62s} {'sigs':>4s} {'own s':>7s} {'incl s':>7s}")
    for row in r["per_kernel_compile_s"][:args.top]:
        print(f"{row['function'][:62]:62s} {row['signatures']:4d} {row['exclusive_s']:7.2f} "
              f"{row['inclusive_s']:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
