"""Can this host show the speed targets? Its noise, and how much its two cores slow each other.

    python studies/benchmarks/host_check.py [--seconds 15] [--liggghts [--liggghts-steps 1500]]
                                            [--json]

A ratio against LIGGGHTS, or a parallel efficiency, is evidence only on a host that runs a
fixed workload at a steady rate and where one core's work does not slow the other's. Virtual
machines share their caches, memory and cores' time with other tenants, and on the machines of
2026-12-23 the same kernel on the same state took from 57 to 175 ns per particle-step within
hours. This script measures the host, not the code, with two workloads of our one-thread kernel
(``dem.kernel._advance`` on ``kernel_ab.py``'s states, 150-step calls, each call from a copy of
the state):

* ``cache``: the 300-sphere bed at the end of its compression (``kernel_ab.compressed_bed``),
  whose arrays fit in a core's own caches;
* ``memory``: 30 000 spheres (10 x 10 tiles in ``tiles30k.in``'s set-up, the platen started),
  ~10 MB of arrays per step, which the cores share in the third-level cache and memory;

and with ``--liggghts`` LIGGGHTS ``tiles30k.in`` on one rank (``--liggghts-steps`` steps per
phase; its rate from its ``Loop time``).

Each workload runs alone on the first core, alone on the second, then on both at once (two
processes pinned one per core, released together once both have built their state), for
``--seconds`` each. Printed per workload:

* ``alone_ns``, ``together_ns``: median cost per particle-step (LIGGGHTS: its rates), and
  each core's own median (a core slower than the other while both run is what a static
  split of the particles between two threads waits for);
* ``slowdown``: together / alone. 1.0 means the two cores do not share what the workload needs.
  Two threads of the same work cannot beat an efficiency of about 1 / slowdown of the
  ``memory`` workload, however good the code;
* ``spread``: interquartile range over median of the calls run alone: the host's noise within
  the run (0.02 on a quiet host).

``--json`` prints one JSON object: ``cores``, ``seconds`` and one entry per workload with those
keys (``runs``: each alone or together run's median).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

WORKLOADS = ("cache", "memory")
#: Spread (interquartile range over median of the calls run alone) of a host quiet enough to
#: compare separate runs (a judgement: changes of a few per cent are what A/B runs look for).
QUIET_SPREAD = 0.05


def _state(workload: str):
    """(state arrays, number of particles) of a workload (module docstring)."""
    import kernel_ab

    sim = kernel_ab.compressed_bed() if workload == "cache" else kernel_ab.tiles_state(10)
    return kernel_ab.state(sim), sim.n


def worker(workload: str, core: int, seconds: float, liggghts_steps: int) -> None:
    """One pinned process: build the workload, say ``ready``, wait for ``go`` on stdin, run it
    for ``seconds`` and print its result as one JSON line."""
    os.sched_setaffinity(0, {core})
    if workload == "liggghts":
        from dem_throughput import _liggghts_tiles30k_run

        print("ready", flush=True)
        sys.stdin.readline()
        rates = _liggghts_tiles30k_run(1, liggghts_steps)
        print(json.dumps({"rates": rates}), flush=True)
        return
    import kernel_ab

    import dem.kernel as K

    start, n = _state(workload)
    steps = 150
    if kernel_ab.call(K._advance, {k: a.copy() for k, a in start.items()}, 10, 1) != K.OK:
        raise SystemExit(f"{workload}: the kernel stopped in its first steps")
    print("ready", flush=True)
    sys.stdin.readline()
    ns = []
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end or not ns:
        arrays = {k: a.copy() for k, a in start.items()}
        t0 = time.perf_counter()
        status = kernel_ab.call(K._advance, arrays, steps, 1)
        ns.append((time.perf_counter() - t0) / (steps * n) * 1e9)
        if status != K.OK:
            raise SystemExit(f"{workload}: kernel status {status} ({K.STATUS_NAMES[status]})")
    print(json.dumps({"ns": ns}), flush=True)


def _run(workload: str, cores: list[int], seconds: float, liggghts_steps: int) -> list[dict]:
    """The workload on each of ``cores`` at once: start the pinned workers, release them
    together once all are ready, and return their results."""
    procs = [subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--worker", workload, "--core", str(c),
         "--seconds", str(seconds), "--liggghts-steps", str(liggghts_steps)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for c in cores]
    try:
        for p in procs:
            line = p.stdout.readline()
            if line.strip() != "ready":
                raise RuntimeError(f"{workload} worker failed before it was ready: {line!r}")
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        out = [json.loads(p.stdout.read().strip().splitlines()[-1]) for p in procs]
    except BaseException:
        for p in procs:  # a worker that is still waiting for "go" would never end
            p.kill()
        raise
    finally:
        for p in procs:
            p.wait()
    for p in procs:
        if p.returncode != 0:
            raise RuntimeError(f"{workload} worker exited with {p.returncode}")
    return out


def _quartiles(values: list[float]) -> tuple[float, float, float]:
    q = statistics.quantiles(values, n=4) if len(values) > 1 else [values[0]] * 3
    return q[0], q[1], q[2]


def measure(seconds: float = 15.0, liggghts: bool = False,
            liggghts_steps: int = 1500) -> dict:
    """Each workload alone on each of two cores, then on both at once (module docstring)."""
    cores = sorted(os.sched_getaffinity(0))[:2]
    if len(cores) < 2:
        raise SystemExit("host_check.py needs two cores it may run on")
    res = {"cores": cores, "seconds": seconds}
    for workload in (*WORKLOADS, *(("liggghts",) if liggghts else ())):
        alone = [_run(workload, [c], seconds, liggghts_steps)[0] for c in cores]
        together = _run(workload, cores, seconds, liggghts_steps)
        if workload == "liggghts":  # a rate per run: slowdown of the rates' mean
            def mean_rate(r: dict) -> float:
                return statistics.fmean(r["rates"].values())
            a = statistics.fmean(mean_rate(r) for r in alone)
            t = statistics.fmean(mean_rate(r) for r in together)
            res[workload] = {"alone_particle_steps_per_s": a,
                             "together_particle_steps_per_s": t, "slowdown": a / t,
                             "runs": {"alone": [r["rates"] for r in alone],
                                      "together": [r["rates"] for r in together]}}
            continue
        calls_alone = [ns for r in alone for ns in r["ns"]]
        calls_together = [ns for r in together for ns in r["ns"]]
        q1, med, q3 = _quartiles(calls_alone)
        med_t = statistics.median(calls_together)
        res[workload] = {"alone_ns": med, "together_ns": med_t, "slowdown": med_t / med,
                         "spread": (q3 - q1) / med,
                         "runs": {"alone": [statistics.median(r["ns"]) for r in alone],
                                  "together": [statistics.median(r["ns"]) for r in together]}}
    return res


def _print(res: dict) -> None:
    print(f"host check on cores {res['cores']}, {res['seconds']:g} s per run")
    for workload in (*WORKLOADS, "liggghts"):
        d = res.get(workload)
        if d is None:
            continue
        if workload == "liggghts":
            print(f"  liggghts: {d['alone_particle_steps_per_s']:.3g} particle-steps/s alone, "
                  f"{d['together_particle_steps_per_s']:.3g} on both cores at once: "
                  f"slowdown {d['slowdown']:.2f}")
            continue
        alone, together = (", ".join(f"{v:.1f}" for v in d["runs"][k])
                           for k in ("alone", "together"))
        print(f"  {workload:>8}: {d['alone_ns']:.1f} ns per particle-step alone (cores: {alone}), "
              f"{d['together_ns']:.1f} on both at once ({together}): slowdown "
              f"{d['slowdown']:.2f}, spread {d['spread']:.2f}")
    mem = res["memory"]
    if mem["slowdown"] > 1.0:
        print(f"  two threads at 30 000 spheres can reach at most ~{1 / mem['slowdown']:.0%} "
              f"parallel efficiency on this host now")
    spread = max(res[w]["spread"] for w in WORKLOADS)
    if spread > QUIET_SPREAD:
        print(f"  noisy: the same calls vary by {spread:.0%} (interquartile range over median); "
              f"rates from separate runs are not evidence of a change below that")
    else:
        print("  quiet enough to compare separate runs")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--liggghts", action="store_true")
    ap.add_argument("--liggghts-steps", type=int, default=1500)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--worker", choices=(*WORKLOADS, "liggghts"), help=argparse.SUPPRESS)
    ap.add_argument("--core", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker, args.core, args.seconds, args.liggghts_steps)
        return 0
    res = measure(args.seconds, args.liggghts, args.liggghts_steps)
    if args.json:
        print(json.dumps(res))
    else:
        _print(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
