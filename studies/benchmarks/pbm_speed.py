"""Speed of the PBM: a prediction for 100 classes and 200 load steps (target <= 1 ms).

Prints the PBM time (full prediction: selection table + staged solve, ``pbm_s``), its parts
(the selection table alone, ``pbm_table_s``, most of it in the selection object's own
``probability``; the compiled solve, ``pbm_solve_s``), the same prediction through the NumPy
reference solver the kernel replaced (``pbm_reference_s``, ``pbm_solve_reference_s``: the
old path, timed in the same loop), a warm breakage-matrix build (``pbm_matrix_s``, what a
diagnosis fit pays per new breakage parameter set), the DEM time for the same bed (the
``dem.scenarios.bed`` scenario: ~300 peppercorns, 3.34-5.15 mm, 40 mm die, 5 mm
compression) and the ratio ``pbm_s / dem_s`` (target <= 3e-4).  ``--json`` prints one
object with those keys; ``dem_s`` is null (with a message on stderr) when the DEM scenario
is unavailable or skipped with ``--no-dem``, never a made-up number.

    python studies/benchmarks/pbm_speed.py [--json] [--no-dem] [--repeat 50]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

import numpy as np

from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.selection import Selection
from multiscale.comminution.strength import Logistic
from pbm import CompressionModel, PowerLawBed, SizeGrid, StressPath, breakage_matrix
from pbm.compression import _solve_reference

N_CLASSES, N_STEPS = 100, 200
TARGET_PBM_S, TARGET_RATIO = 1e-3, 3e-4


def pbm_case():
    """Peppercorn bed: Table 4 logistic strength, Table 5 mean c, 100 classes, 200 steps."""
    grid = SizeGrid.geometric(8e-3, 0.5e-3, N_CLASSES)
    rng = np.random.default_rng(0)
    feed = grid.bin(rng.uniform(3.34e-3, 5.15e-3, 300))
    path = StressPath.from_law(PowerLawBed(modulus=2e7, exponent=1.5, height=0.02),
                               np.linspace(0.0, 5e-3, N_STEPS))
    selection = Selection(Logistic(56.44, 3.57))
    breakage = BreakageFunction(c=6.38, dmax_ratio=0.8)
    return grid, feed, path, selection, breakage


def time_pbm(repeat: int) -> dict:
    """Best of ``repeat`` of each figure, the fast and the reference path in the same loop."""
    grid, feed, path, selection, breakage = pbm_case()
    t0 = time.perf_counter()
    model = CompressionModel(grid, selection, breakage)
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.predict(feed, path)  # the kernel's first call: compiles or loads numba's cache
    first = time.perf_counter() - t0
    keys = ("pbm_s", "pbm_table_s", "pbm_solve_s", "pbm_solve_reference_s", "pbm_matrix_s")
    best = dict.fromkeys(keys, float("inf"))
    for _ in range(repeat):
        t0 = time.perf_counter()
        table = model.table(path)
        t1 = time.perf_counter()
        res = model.predict(feed, path, table)
        t2 = time.perf_counter()
        ref_mass, _ = _solve_reference(feed, model.matrix, table, path.stress, model.memory)
        t3 = time.perf_counter()
        breakage_matrix(grid, breakage, model.parent_points)
        t4 = time.perf_counter()
        for key, value in zip(keys, (t2 - t0, t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            best[key] = min(best[key], value)
    best["pbm_reference_s"] = best["pbm_table_s"] + best["pbm_solve_reference_s"]
    mass_error = float(np.max(np.abs(res.mass.sum(axis=1) / feed.sum() - 1.0)))
    vs_reference = float(np.max(np.abs(res.mass - ref_mass)) / np.max(np.abs(ref_mass)))
    return {**best, "pbm_setup_s": setup, "pbm_first_call_s": first, "mass_error": mass_error,
            "solve_vs_reference_rel": vs_reference}


def time_dem() -> float | None:
    """Wall time of the DEM's prediction of the same bed: insert, settle and compress 300
    peppercorns 5 mm with break events driven by the same function objects as the PBM."""
    try:
        from dem.breakage import BreakageModel
        from dem.contact import ContactModel
        from dem.scenarios import bed
        from multiscale.materials import get_material
    except ImportError as err:
        print(f"dem_s: null (no DEM bed scenario: {err})", file=sys.stderr)
        return None
    _, _, _, selection, breakage = pbm_case()
    material = get_material("peppercorn")
    model = BreakageModel(selection.strength, breakage, d_min=1e-3, seed=0,
                          fragment_size_exponent=2.0)
    with warnings.catch_warnings():  # a 20-particle warm-up (compiles outside the timing)
        warnings.simplefilter("ignore")
        bed(seed=0, progress=False, compression=1e-4, n_particles=20, settle_max=0.05,
            settle_min=0.01)
    t0 = time.perf_counter()
    bed(seed=0, progress=False, contact=ContactModel(particle=material.elastic()),
        breakage=model, speed_limit=50.0)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-dem", action="store_true", help="skip the DEM run (dem_s null)")
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args(argv)
    out = {"n_classes": N_CLASSES, "n_steps": N_STEPS, **time_pbm(args.repeat),
           "target_pbm_s": TARGET_PBM_S, "target_ratio": TARGET_RATIO}
    if args.no_dem:
        print("dem_s: null (DEM run skipped with --no-dem)", file=sys.stderr)
        dem_s = None
    else:
        dem_s = time_dem()
    out["dem_s"] = dem_s
    out["ratio"] = out["pbm_s"] / dem_s if dem_s else None
    if args.json:
        print(json.dumps(out))
    else:
        ms = {k: out[k] * 1e3 for k in out if k.startswith("pbm_")}
        print(f"PBM prediction, {N_CLASSES} classes x {N_STEPS} steps: {ms['pbm_s']:.3f} ms "
              f"(target <= {TARGET_PBM_S * 1e3:g} ms): selection table {ms['pbm_table_s']:.3f} "
              f"ms + solve {ms['pbm_solve_s']:.3f} ms")
        print(f"NumPy reference solver: {ms['pbm_reference_s']:.3f} ms (solve "
              f"{ms['pbm_solve_reference_s']:.3f} ms), "
              f"{out['pbm_reference_s'] / out['pbm_s']:.2f}x the prediction's time, "
              f"{out['pbm_solve_reference_s'] / out['pbm_solve_s']:.1f}x the solve's; results "
              f"apart by {out['solve_vs_reference_rel']:.1e} relative")
        print(f"breakage matrix (warm) {ms['pbm_matrix_s']:.3f} ms; model setup "
              f"{ms['pbm_setup_s']:.3f} ms; first prediction {ms['pbm_first_call_s']:.1f} ms "
              "(numba compile or cache load)")
        print(f"relative mass error: {out['mass_error']:.2e}")
        if dem_s is None:
            print("DEM time: null")
        else:
            print(f"DEM bed: {dem_s:.1f} s;  PBM/DEM ratio: {out['ratio']:.2e} "
                  f"(target <= {TARGET_RATIO:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
