"""Wall time of a full ``multiscale diagnose`` on one core (target: <= 5 s for a folder with all
five recording kinds, the built-in ``peppercorn`` folder).

For each folder the script runs, pinned to one core (``os.sched_setaffinity``; ``--core``):

* ``cold_cli_s``: a fresh ``python -m multiscale.cli diagnose FOLDER --json`` process, start
  to exit (interpreter start, imports, reading, the analysis, printing);
* ``cold_cli_cpu_s``: the CPU time (user + system) of that process (on a shared machine
  the wall time includes waiting for the core; the CPU time does not);
* in a second fresh process: ``import_s`` (``import multiscale.diagnose`` and the readers),
  ``first_s`` (the first :func:`multiscale.diagnose.diagnose` call: reading, any lazy
  imports or compilation, the analysis) and ``warm_s`` (the same call again in that process:
  the analysis alone, with everything imported), with their CPU times ``first_cpu_s`` and
  ``warm_cpu_s`` (``time.process_time``). ``same_result`` says whether the two calls
  gave the same report (mechanisms, AIC, parameters), as they must. ``heavy_imports``
  lists which of ``scipy.stats``, ``dask`` and ``pint`` the process had imported by then:
  the diagnosis itself imports none of them (``tests/test_diagnose_pvalues.py``), but
  xarray imports ``dask.array`` (~0.3 s) at its first ``Variable`` when dask is installed
  (the ``ensemble`` extra) and ``pint`` (~0.1 s) at its first index, to recognise their
  arrays.

Folders: the built-in peppercorn folder (crushing, curves, fragments, sieve, bed curve) and,
when present, the real rock folders of ``<repo>/../shared/real/rae2020`` (``--real DIR``;
``--no-real`` skips them). ``--json`` prints one JSON object
``{"core", "folders": {name: {...}}, "target_s", "target_met"}``.

    python studies/benchmarks/diagnose_speed.py [--json] [--core 0] [--no-real] [--folder DIR]

Timings on a shared machine vary by 10-20 %; compare figures of one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PEPPERCORN = REPO / "multiscale" / "data" / "recordings" / "peppercorn"
REAL = REPO.parent / "shared" / "real" / "rae2020"
TARGET_S = 5.0

#: the child of the in-process measurement: prints {"import_s", "first_s", "warm_s", ...}
_CHILD = r"""
import json, sys, time, warnings
from pathlib import Path
t0 = time.perf_counter()
from multiscale.diagnose import diagnose
import multiscale.recordings
t1 = time.perf_counter()

def run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t, c = time.perf_counter(), time.process_time()
        rep = diagnose(Path(sys.argv[1]))
        return time.perf_counter() - t, time.process_time() - c, rep.to_json_dict()

first, first_cpu, a = run()
warm, warm_cpu, b = run()

def key(d):
    return json.dumps({k: d[k] for k in ("mechanisms", "fit_before", "fit_after")},
                      sort_keys=True, default=float)

print(json.dumps({"import_s": t1 - t0, "first_s": first, "warm_s": warm,
                  "first_cpu_s": first_cpu, "warm_cpu_s": warm_cpu,
                  "same_result": key(a) == key(b),
                  "heavy_imports": [m for m in ("scipy.stats", "dask", "pint")
                                    if sys.modules.get(m) is not None],
                  "mechanisms": [m["mechanism"] + " (" + m["data"] + ")"
                                 for m in a["mechanisms"]]}))
"""


def _pinned(core: int):
    def pin() -> None:
        os.sched_setaffinity(0, {core})
    return pin


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    return env


def measure(folder: Path, core: int = 0) -> dict:
    """Cold CLI wall time and in-process import / first / warm times of one folder (s)."""
    t0 = time.perf_counter()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cli = subprocess.run([sys.executable, "-m", "multiscale.cli", "diagnose", str(folder),
                          "--json"], capture_output=True, text=True, env=_env(),
                         preexec_fn=_pinned(core), cwd=REPO)
    cold = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cold_cpu = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
    if cli.returncode != 0:
        raise RuntimeError(f"{folder}: multiscale diagnose failed:\n{cli.stderr[-2000:]}")
    child = subprocess.run([sys.executable, "-c", _CHILD, str(folder)], capture_output=True,
                           text=True, env=_env(), preexec_fn=_pinned(core), cwd=REPO)
    if child.returncode != 0:
        raise RuntimeError(f"{folder}: in-process measurement failed:\n{child.stderr[-2000:]}")
    out = {"cold_cli_s": cold, "cold_cli_cpu_s": cold_cpu}
    out.update(json.loads(child.stdout.strip().splitlines()[-1]))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--core", type=int, default=0, help="the one core to run on")
    parser.add_argument("--real", type=Path, default=REAL,
                        help="folder of the real rock recordings (rae2020)")
    parser.add_argument("--no-real", action="store_true", help="only the peppercorn folder")
    parser.add_argument("--folder", type=Path, action="append", default=[],
                        help="a further folder to measure (repeatable)")
    args = parser.parse_args(argv)
    folders = {"peppercorn": PEPPERCORN}
    if not args.no_real:
        if args.real.is_dir():
            folders.update({p.name: p for p in sorted(args.real.iterdir()) if p.is_dir()})
        else:
            print(f"{args.real}: no real recordings; measuring peppercorn only",
                  file=sys.stderr)
    folders.update({p.name: p for p in args.folder})
    results = {name: measure(path, args.core) for name, path in folders.items()}
    out = {"core": args.core, "target_s": TARGET_S, "folders": results,
           "target_met": results["peppercorn"]["cold_cli_s"] <= TARGET_S}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"multiscale diagnose on core {args.core} (target: peppercorn <= {TARGET_S:g} s, "
          "the whole CLI)")
    for name, r in results.items():
        print(f"  {name:30s} cold CLI {r['cold_cli_s']:6.2f} s (CPU {r['cold_cli_cpu_s']:6.2f} s)"
              f"   import {r['import_s']:5.2f} s   first {r['first_s']:6.2f} s   "
              f"warm {r['warm_s']:6.2f} s (CPU {r['warm_cpu_s']:6.2f} s)   "
              f"{', '.join(r['mechanisms']) or 'none'}"
              f"   imported: {', '.join(r['heavy_imports']) or 'none of scipy.stats/dask/pint'}"
              + ("" if r["same_result"] else "   (RESULTS DIFFER between calls)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
