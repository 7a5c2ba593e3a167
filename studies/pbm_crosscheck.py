"""Cross-check: the PBM calibrated on one DEM bed predicts other DEM beds (issue 5).

One DEM run of the 300-peppercorn bed (the default study's set-up, seed ``--calibrate``)
supplies the PBM's force model (:func:`multiscale.coupling.contact_force_statistics`: the load
factor and the shape of each particle's running-maximum contact force). With that one force
model the PBM then predicts the other runs - other seeds, compressed 3, 5 and 7 mm after first
contact - each from its own feed and its own platen-force path. Reported per sieve class: the
PBM-DEM difference in mass fraction beside the DEM's seed-to-seed spread (sd over the
prediction seeds), and the number of original particles broken (DEM count; PBM count from
the broken mass of the feed classes).

Run: ``python studies/pbm_crosscheck.py [--seeds 5] [--json OUT.json]`` (about a minute per
seed on one core; ``--workers 2`` runs the DEM seeds on a dask LocalCluster).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys

import numpy as np

from multiscale import ensemble
from multiscale.calibrate import calibrate_folder
from multiscale.config import load_config
from multiscale.coupling import contact_force_statistics
from multiscale.materials import get_material
from multiscale.recordings import builtin_recordings
from multiscale.sieves import DEFAULT_APERTURES, class_labels

DEPTHS_MM = (3.0, 5.0, 7.0)


def _run(config, material, strength, breakage, seeds, workers):
    if workers > 1 and len(seeds) > 1:
        from dask.distributed import Client, LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=":0") as cl, \
                Client(cl) as client:
            futures = [client.submit(ensemble.run_bed, config, material, strength, breakage, s,
                                     False, pure=False) for s in seeds]
            return client.gather(futures)
    return [ensemble.run_bed(config, material, strength, breakage, s, False) for s in seeds]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="prediction seeds (besides calibration)")
    ap.add_argument("--calibrate", type=int, default=1000, help="seed of the calibration run")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", help="write the numbers to this file")
    args = ap.parse_args(argv)

    config = load_config("peppercorn")
    config["bed"]["compression_mm"] = max(DEPTHS_MM)
    material = get_material("peppercorn")
    cal = calibrate_folder(builtin_recordings("peppercorn"), n_boot=0)
    strength = cal.strength_mle.best.distribution
    breakage = cal.breakage.fit.function
    seeds = [args.calibrate] + [args.calibrate + 1 + k for k in range(args.seeds)]
    runs = _run(config, material, strength, breakage, seeds, args.workers)
    die = float(config["bed"]["die_diameter_mm"]) * 1e-3
    calib = runs[0]
    stats = contact_force_statistics(calib.contacts, calib.dataset, die)
    print(f"force model from seed {calib.seed}: alpha = {stats.alpha:.3f}, size exponent "
          f"{stats.size_exponent:.2f}, unloaded share {stats.fraction_unloaded:.3f}")
    labels = class_labels(DEFAULT_APERTURES)
    out = {"calibration_seed": calib.seed, "alpha": stats.alpha,
           "size_exponent": stats.size_exponent, "classes": labels, "depths": {}}
    for depth in DEPTHS_MM:
        c = depth * 1e-3
        dem = np.array([ensemble.bed_sieve_at(r, c)["mass_fraction"].values for r in runs[1:]])
        pbm_runs = [ensemble.pbm_from_bed(r, copy.deepcopy(config), strength, breakage,
                                          force_statistics=stats, compression=c)
                    for r in runs[1:]]
        pbm = np.array([p.sieve["mass_fraction"].values for p in pbm_runs])
        diff = (pbm - dem).mean(axis=0)
        spread = dem.std(axis=0, ddof=1) if len(runs) > 2 else np.full(diff.shape, np.nan)
        n_dem = [ensemble.broken_by(r, c) for r in runs[1:]]
        n_pbm = [p.n_broken for p in pbm_runs]
        print(f"\n{depth:.0f} mm after first contact: broken DEM {np.mean(n_dem):.1f} "
              f"(sd {np.std(n_dem, ddof=1) if len(n_dem) > 1 else float('nan'):.1f}), "
              f"PBM {np.mean(n_pbm):.1f}")
        print(f"  {'class (mm)':<12}{'DEM %':>8}{'PBM %':>8}{'PBM-DEM':>9}{'DEM sd':>8}"
              f"{'|diff|/sd':>10}")
        for k, label in enumerate(labels):
            ratio = abs(diff[k]) / spread[k] if spread[k] > 0 else float("nan")
            print(f"  {label:<12}{dem[:, k].mean() * 100:>8.2f}{pbm[:, k].mean() * 100:>8.2f}"
                  f"{diff[k] * 100:>9.2f}{spread[k] * 100:>8.2f}{ratio:>10.2f}")
        out["depths"][f"{depth:g}"] = {
            "dem_mass_fraction": dem.mean(axis=0).tolist(),
            "pbm_mass_fraction": pbm.mean(axis=0).tolist(),
            "pbm_minus_dem": diff.tolist(), "dem_sd": spread.tolist(),
            "dem_broken": n_dem, "pbm_broken": n_pbm}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
