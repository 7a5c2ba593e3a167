"""Run the diagnosis blind on every recording folder of a generated study.

Reads only ``STUDY/recordings/case_*`` (never ``truth.json``) and writes one JSON report per
case to ``STUDY/results/case_*.json`` (the ``--json`` output of ``multiscale diagnose``).

Usage::

    python studies/concealed_effects/run_blind.py STUDY [--workers 2] [--n-boot 19]
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def _one(args) -> tuple[str, float, str]:
    folder, out, n_boot, seed = args
    from multiscale.diagnose import diagnose

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        report = diagnose(Path(folder), rng_seed=seed, n_boot=n_boot)
    result = report.to_json_dict()
    result["seconds"] = time.perf_counter() - t0
    Path(out).write_text(json.dumps(result, indent=1), encoding="utf-8")
    return Path(folder).name, result["seconds"], result["mechanism"]


def run(study: Path, workers: int = 2, n_boot: int = 19, seed: int = 0,
        skip_done: bool = True) -> None:
    folders = sorted((study / "recordings").glob("case_*"))
    results = study / "results"
    results.mkdir(exist_ok=True)
    jobs = [(str(f), str(results / f"{f.name}.json"), n_boot, seed) for f in folders
            if not (skip_done and (results / f"{f.name}.json").is_file())]
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            for name, sec, mech in pool.map(_one, jobs):
                print(f"{name}: {mech} ({sec:.1f} s)", flush=True)
    else:
        for job in jobs:
            name, sec, mech = _one(job)
            print(f"{name}: {mech} ({sec:.1f} s)", flush=True)
    print(f"{len(jobs)} folders in {time.perf_counter() - t0:.0f} s")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", type=Path)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--n-boot", type=int, default=19)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--redo", action="store_true", help="rerun folders that have a result")
    a = p.parse_args(argv)
    run(a.study, a.workers, a.n_boot, a.seed, not a.redo)


if __name__ == "__main__":
    main()
