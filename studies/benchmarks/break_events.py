"""Break events: what breakage costs the bed, and what one event costs.

Runs the default 300-sphere bed (:func:`dem.scenarios.bed`, the bed of ``dem_throughput.py``)
twice in one process: without breakage, then with the peppercorn breakage of
``dem_throughput.py --breakage`` (Table 4 strengths, Table 5 breakage function, 1 mm smallest
fragment, seed 0). Same bed, same insertion, same number of steps (checked: ``same_steps``).
Every kernel is loaded first (a single-particle run and one single-particle crush to its break),
so that no compilation is timed; ``--cold`` adds the same measurement in a subprocess with an
empty numba cache where only the engine's kernels are warmed up (as ``dem_throughput.py``
does), so that the break-event kernels compile inside the breakage run.

Prints the wall (and CPU) time of both runs and their ratio, the number of break events and
the handler's cost per event, split (seconds per event):

* ``sampling``: the fragment sampler (``BreakageFunction.fragments``);
* ``placement``: fragment placement and packing (:func:`dem.fragmentation.place_fragments`)
  plus the release bound (:func:`dem.energy.limit_release`);
* ``pair_rebuild``: removal of the parent and insertion of the fragments (particle arrays,
  pair-history compaction, strengths) plus the engine's pair-list rebuild and force
  recomputation that the event triggers. The benchmark does that rebuild right after the
  handler (``sim._call_kernel(0)``, the same rebuild and forces the next kernel call would do
  first), so it can be timed; the run is unchanged by this (event log identical to the last bit);
* ``energy``: kinetic and elastic energy and momentum bookkeeping (:mod:`dem.energy`);
* ``python_overhead``: the rest of the handler (criterion values, checks, the event log).

``handler_s_per_event`` is the handler alone (``breakage_event_seconds / n_broken``);
``event_s_per_event`` adds the rebuild. The machine may be shared: compare ratios of one run.

    python studies/benchmarks/break_events.py [--json] [--cold]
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


def _model():
    from dem.breakage import BreakageModel
    from multiscale.materials import get_material

    mat = get_material("peppercorn")
    return BreakageModel(mat.strength(), mat.breakage(), d_min=1e-3, seed=0)


def warm_up(breakage: bool = True) -> None:
    """Load (or compile) the engine's kernels and, with ``breakage``, the break-event ones."""
    from dem.breakage import crush_until_break
    from dem.scenarios import single_particle

    single_particle(travel=2e-6, gap=0.0, output_every=1)
    if breakage:
        crush_until_break(_model(), 4.3e-3)


class _RebuildTimer:
    """Wraps ``BreakageHandler.__call__``: times the handler and the pair-list rebuild the
    event triggers (done at once, as the next kernel call would do first), and keeps the
    handler for its phase timings."""

    def __init__(self):
        from dem.breakage import BreakageHandler

        self.cls = BreakageHandler
        self.original = BreakageHandler.__call__
        self.handler = None
        self.calls = 0
        self.rebuild_s = 0.0
        self.first_call_s = 0.0

    def __enter__(self):
        timer = self

        def call(handler, sim, indices):
            t0 = time.perf_counter()
            timer.original(handler, sim, indices)
            t1 = time.perf_counter()
            status = sim._call_kernel(0)
            if status != 0:
                raise RuntimeError(f"pair-list rebuild after a break returned status {status}")
            timer.rebuild_s += time.perf_counter() - t1
            if timer.calls == 0:
                timer.first_call_s = t1 - t0
            timer.calls += 1
            timer.handler = handler

        self.cls.__call__ = call
        return self

    def __exit__(self, *exc):
        self.cls.__call__ = self.original
        return False


def _steps(ds) -> int:
    """Steps of the whole bed run (settling + compression) at its constant time step."""
    if ds.attrs.get("n_dt_changes", 0):
        return -1  # not comparable: the time step changed
    return int(round(float(ds["time"].values[-1]) / float(ds.attrs["dt_s"])))


def measure(warm_breakage: bool = True) -> dict:
    """Both beds in this process (see the module docstring); returns the figures."""
    from dem.scenarios import bed

    warm_up(breakage=warm_breakage)
    t0, c0 = time.perf_counter(), time.process_time()
    plain = bed(progress=False)
    wall0, cpu0 = time.perf_counter() - t0, time.process_time() - c0
    model = _model()
    with _RebuildTimer() as timer:
        t0, c0 = time.perf_counter(), time.process_time()
        broken = bed(progress=False, breakage=model)
        wall1, cpu1 = time.perf_counter() - t0, time.process_time() - c0
    a = broken.attrs
    n = int(a["n_broken"])
    phases = dict(timer.handler.phase_seconds) if timer.handler else {}
    handler_s = float(a["breakage_event_seconds"])
    per = max(n, 1)
    split = {
        "sampling": phases.get("sampling", 0.0) / per,
        "placement": (phases.get("placement", 0.0) + phases.get("release", 0.0)) / per,
        "pair_rebuild": (phases.get("insertion", 0.0) + timer.rebuild_s) / per,
        "energy": phases.get("energy", 0.0) / per,
    }
    timed = sum(v for k, v in phases.items() if k != "other")  # "other" is Python overhead
    split["python_overhead"] = (handler_s - timed) / per
    return {
        "wall_no_breakage_s": wall0,
        "wall_breakage_s": wall1,
        "wall_ratio": wall1 / wall0,
        "cpu_no_breakage_s": cpu0,
        "cpu_breakage_s": cpu1,
        "cpu_ratio": cpu1 / cpu0,
        "steps_no_breakage": _steps(plain),
        "steps_breakage": _steps(broken),
        "same_steps": _steps(plain) == _steps(broken) > 0,
        "n_events": n,
        "handler_calls": timer.calls,
        "n_particles_final": int(broken.sizes["particle"]),
        "handler_s": handler_s,
        "handler_s_per_event": handler_s / per,
        "event_s_per_event": (handler_s + timer.rebuild_s) / per,
        "first_event_handler_s": timer.first_call_s,
        "per_event_s": split,
        "handler_phase_s": phases,
        "release_s_per_event": phases.get("release", 0.0) / per,
        "kernel_rebuild_s_per_event": timer.rebuild_s / per,
        "compress_kernel_s_no_breakage": float(plain.attrs["compress_kernel_s"]),
        "compress_kernel_s_breakage": float(a["compress_kernel_s"]),
        "warm_breakage_kernels": warm_breakage,
    }


def measure_cold() -> dict:
    """:func:`measure` in a subprocess with an empty numba cache, break kernels not warmed."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache,
                   PYTHONPATH=os.pathsep.join([str(ROOT)] + [
                       p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        out = subprocess.run([sys.executable, __file__, "--child-cold"], env=env, check=True,
                             capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--cold", action="store_true",
                    help="also measure with an empty numba cache (break kernels compile)")
    ap.add_argument("--child-cold", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_cold:
        print(json.dumps(measure(warm_breakage=False)))
        return 0
    result = measure()
    if args.cold:
        result["cold"] = measure_cold()
    if args.json:
        print(json.dumps(result))
        return 0
    rows = [("warm", result)] + ([("cold cache", result["cold"])] if args.cold else [])
    for label, r in rows:
        s = r["per_event_s"]
        print(f"{label:10s} wall {r['wall_no_breakage_s']:.2f} s without, "
              f"{r['wall_breakage_s']:.2f} s with breakage: {r['wall_ratio']:.3f}x "
              f"(CPU {r['cpu_ratio']:.3f}x), {r['n_events']} events, "
              f"{r['n_particles_final']} particles at the end, same steps: {r['same_steps']}")
        print(f"{'':10s} per event {1e3 * r['event_s_per_event']:.2f} ms (handler "
              f"{1e3 * r['handler_s_per_event']:.2f} ms): sampling {1e3 * s['sampling']:.3f}, "
              f"placement {1e3 * s['placement']:.3f}, pair rebuild "
              f"{1e3 * s['pair_rebuild']:.3f}, energy {1e3 * s['energy']:.3f}, Python "
              f"{1e3 * s['python_overhead']:.3f} ms; first event "
              f"{r['first_event_handler_s']:.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
