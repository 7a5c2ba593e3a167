"""Impact breakage predicted at a speed the fit never saw (real Stuttgart single-impact tests).

For each of the three speeds of ``shared/real/stuttgart_impact/stainless_steel/impact_psd.csv``
(103.4, 165.1, 215.1 m/s; 8 angles each) the strength distribution, the breakage function
and the tangential weight are fitted through the Hertz equivalence function on the tests at
the two other speeds, and the eight held-out tests are predicted from their own ``before``
distributions. The score per test is the Kolmogorov distance between the measured and the
predicted ``after`` distribution; the naive answer is the measured ``after`` distribution at
the nearest calibration speed and the same angle. The held-out middle speed is an
interpolation, the two outer ones are extrapolations.

Variants: ``kappa`` fitted (the default model) and ``kappa = 0`` (the normal speed alone, pure
Hertz) to show what the tangential term buys.

DEM beside PBM and experiment (``--dem``, on by default): with the parameters fitted to all
tests, the normal (90 degree) test at each speed is also run in the DEM (300 spheres drawn
from its feed, elastic contact so that the peak contact force is the equivalent force); the
DEM's primary break count is compared with the selection's expectation, and its secondary
breaks (fragments loaded again in the same impact, which the one-stage PBM leaves out) are
counted.

    python studies/stuttgart_impact.py [--data FILE] [--out DIR] [--json]

Writes ``DIR/stuttgart_impact.json`` and ``DIR/stuttgart_impact.png`` (default
``results/stuttgart_impact``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from multiscale.figures import impact_figure
from multiscale.impact import fit_impact_file

DATA = Path(__file__).resolve().parents[1].parent / "shared/real/stuttgart_impact/" \
    "stainless_steel/impact_psd.csv"
SPEEDS = (103.4, 165.1, 215.1)


def run(data: Path = DATA) -> dict:
    """Fit on two speeds, predict the third, for each speed and both variants."""
    rows, predictions = [], []
    for variant, tangential in (("kappa fitted", True), ("normal only (kappa = 0)", False)):
        for v in SPEEDS:
            t0 = time.perf_counter()
            fit = fit_impact_file(data, hold_out_speed=v, fit_tangential=tangential)
            d = [p["kolmogorov"] for p in fit.predictions]
            naive = [p["naive_kolmogorov"] for p in fit.predictions]
            rows.append({"variant": variant, "held_out_speed_m_s": v,
                         "kind": "interpolation" if v == SPEEDS[1] else "extrapolation",
                         "kolmogorov_mean": float(np.mean(d)),
                         "kolmogorov_max": float(np.max(d)),
                         "naive_kolmogorov_mean": float(np.mean(naive)),
                         "naive_kolmogorov_max": float(np.max(naive)),
                         "tests_better_than_naive": int(np.sum(np.array(d) < np.array(naive))),
                         "tests": len(d), "params": fit.params, "intervals_95": fit.intervals,
                         "per_test": [{k: p[k] for k in ("test", "angle_deg", "kolmogorov",
                                                          "naive_kolmogorov")}
                                      for p in fit.predictions],
                         "seconds": time.perf_counter() - t0})
            if tangential:
                predictions += fit.predictions
    return {"data": str(data), "basis": fit.basis_note, "rows": rows,
            "predictions": predictions}


def dem_side_by_side(data: Path = DATA, n_particles: int = 300, seed: int = 0) -> list[dict]:
    """DEM, PBM and measurement of the normal test at each speed (parameters from all tests)."""
    from multiscale.comminution.equivalence import ImpactSelection
    from multiscale.folders import read_kind
    from multiscale.impact import dem_impact, impact_tests, kolmogorov

    fit = fit_impact_file(data)
    pbm = {p["test"]: p for p in fit.predictions}
    selection = ImpactSelection(fit.strength(), fit.equivalence)
    out = []
    for t in impact_tests(read_kind(data, "size_distribution")[0]):
        if abs(t.angle - np.pi / 2) > 1e-9:
            continue
        q, ds = dem_impact(t, fit, n_particles=n_particles, seed=seed)
        gen = ds["parent_generation"].values
        d0 = ds["shot_diameter"].values
        out.append({"test": t.label, "speed_m_s": t.speed,
                    "dem_kolmogorov": kolmogorov(t.after, q),
                    "pbm_kolmogorov": pbm[t.label]["kolmogorov"],
                    "dem_vs_pbm": kolmogorov(q, pbm[t.label]["predicted"]),
                    "primary_breaks": int(np.sum(gen == 0)),
                    "primary_expected": float(selection.probability(d0, t.speed,
                                                                    t.angle).sum()),
                    "secondary_breaks": int(np.sum(gen > 0)), "shot": n_particles})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--out", type=Path, default=Path("results/stuttgart_impact"))
    ap.add_argument("--json", action="store_true", help="print the summary as JSON")
    ap.add_argument("--no-dem", action="store_true", help="skip the DEM side-by-side runs")
    args = ap.parse_args(argv)
    result = run(args.data)
    result["dem"] = [] if args.no_dem else dem_side_by_side(args.data)
    args.out.mkdir(parents=True, exist_ok=True)
    impact_figure(result["predictions"], args.out / "stuttgart_impact.png")
    summary = {k: v for k, v in result.items() if k != "predictions"}
    (args.out / "stuttgart_impact.json").write_text(json.dumps(summary, indent=1))
    if args.json:
        print(json.dumps([{k: r[k] for k in ("variant", "held_out_speed_m_s", "kind",
                                              "kolmogorov_mean", "naive_kolmogorov_mean",
                                              "tests_better_than_naive")}
                          for r in result["rows"]] + result["dem"], indent=1))
        return 0
    print(f"basis: {result['basis']}")
    print(f"{'variant':<26}{'held out':>9}  {'kind':<14}{'D mean':>7}{'D max':>7}"
          f"{'naive mean':>11}{'naive max':>10}  better")
    for r in result["rows"]:
        print(f"{r['variant']:<26}{r['held_out_speed_m_s']:>9.1f}  {r['kind']:<14}"
              f"{r['kolmogorov_mean']:>7.3f}{r['kolmogorov_max']:>7.3f}"
              f"{r['naive_kolmogorov_mean']:>11.3f}{r['naive_kolmogorov_max']:>10.3f}"
              f"  {r['tests_better_than_naive']}/{r['tests']}")
    if result["dem"]:
        print("\nDEM beside PBM (normal tests, parameters from all tests, elastic contact):")
        print(f"{'test':<14}{'D DEM':>7}{'D PBM':>7}{'DEM-PBM':>9}{'primary':>9}"
              f"{'expected':>9}{'secondary':>10}")
        for r in result["dem"]:
            print(f"{r['test']:<14}{r['dem_kolmogorov']:>7.3f}{r['pbm_kolmogorov']:>7.3f}"
                  f"{r['dem_vs_pbm']:>9.3f}{r['primary_breaks']:>9}"
                  f"{r['primary_expected']:>9.1f}{r['secondary_breaks']:>10}")
    print(f"figure: {args.out / 'stuttgart_impact.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
