"""Make the built-in *synthetic* bed recording of the peppercorn bulk test (sieve, bed curve).

The paper prints no sieve numbers for its bulk test (Fig 13 is a bar chart only), so the
"experiment" the default study compares with is synthetic, made here, and says so in every
file. It comes from a DEM *richer* than the default study's, with the physics the paper itself
names as missing from its simulation (its reasons i and ii under Fig 13):

* a levelled bed: the experiment's surface was levelled, so the 5 mm of compression count
  from the bulk surface, not from the first contact with one protruding particle;
* finer fragments: the smallest simulated fragment is 0.5 mm instead of 1 mm.

Like the default study, fragments break again, as strong in stress as their parent (strength
x (d_fragment/d_parent)^2). Everything else is the default study's (fitted strength and
breakage function from the built-in single-particle recordings, 300 peppercorns of
3.34-5.15 mm, 40 mm die, 0.05 m/s).
Three beds (seeds 101-103) are "sieved" before and after compression (masses in g, to the
0.1 mg of a laboratory balance) and their platen force curves recorded (every 0.05 mm).

Run: ``python studies/make_bed_recording.py [OUT_DIR]`` (default: the built-in peppercorn
folder). Deterministic: the same files every time.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from multiscale import ensemble
from multiscale.calibrate import calibrate_folder
from multiscale.config import load_config
from multiscale.materials import get_material
from multiscale.recordings import builtin_recordings

SEEDS = (101, 102, 103)
RICHER = {"compression_reference": "bulk_surface", "smallest_fragment_mm": 0.5}
HEADER = [
    "# material: peppercorn",
    "# provenance: SYNTHETIC - made by studies/make_bed_recording.py from a DEM richer than the "
    "default study (levelled bed: 5 mm counted from the bulk surface; smallest fragment 0.5 mm; "
    "secondary breakage with fragment strength ~ d^2 as in the default); not measurements",
    "# synthetic: true",
    "# apparatus: 40 mm die, platen at 0.05 m/s (the paper's experiment: Instron, 1 mm/min)",
]


def main(out_dir: Path | None = None) -> Path:
    folder = builtin_recordings("peppercorn")
    out = Path(out_dir) if out_dir is not None else folder
    out.mkdir(parents=True, exist_ok=True)
    config = load_config("peppercorn")
    config["bed"].update(RICHER)
    material = get_material("peppercorn")
    cal = calibrate_folder(folder, n_boot=0)
    strength = cal.strength_mle.best.distribution
    breakage = cal.breakage.fit.function
    sieve_rows, curve_rows = [], []
    for test, seed in enumerate(SEEDS, start=1):
        run = ensemble.run_bed(config, material, strength, breakage, seed)
        print(f"bed {test} (seed {seed}): {run.n_broken_from_bulk_surface} broken "
              f"(5 mm below the bulk surface)", flush=True)
        for stage, sieve in (("before", run.sieve_before), ("after", run.sieve)):
            for a, m in zip(sieve["aperture"].values, sieve["mass_retained"].values,
                            strict=True):
                sieve_rows.append(f"{test},{stage},{a * 1e3:.2f},{m * 1e3:.4f}")
        grid = np.arange(0.0, float(config["bed"]["compression_mm"]) + 1e-9, 0.05) * 1e-3
        force = np.interp(grid, run.curve_displacement, run.curve_force)
        curve_rows += [f"{test},{x * 1e3:.3f},{f:.2f}" for x, f in zip(grid, force, strict=True)]
    (out / "sieve.csv").write_text(
        "\n".join(HEADER + ["# content: sieve analysis before and after 5 mm of compression",
                            "test_id,stage,aperture_mm,mass_g"] + sieve_rows) + "\n")
    (out / "bed_curve.csv").write_text(
        "\n".join(HEADER + ["# content: platen force against displacement from the bulk "
                            "surface (50-step mean)", "test_id,displacement_mm,force_N"]
                  + curve_rows) + "\n")
    return out


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
