"""The paper's own mismatch: its DEM underestimated the < 1.7 mm and 2.36-3.35 mm classes.

Set-up of the paper's bulk test: ~300 peppercorns (3.34-5.15 mm) in a 40 mm die, compressed
5 mm, ~43 broken (14 %), smallest fragment 1 mm; peppercorn strength (Table 4) and breakage
c = 6.38 (Table 5).  The *simulation* is the single-break PBM of that set-up with the 1 mm
smallest fragment (mass below it is not tracked), written as a study archive.  Two
*recordings* are made with physics the simulation left out, three beds each (the paper had
one; a handful makes the statistics meaningful), with 100 crushing tests and 10 fragmented
particles beside them:

* ``fines``      the same set-up without the 1 mm cut (fines kept);
* ``rebreak``    no cut, and half of the fresh fragments broken again in the bed.

The diagnosis runs on each with ``--simulation``; the script prints what it says and writes
``OUT/<variant>/report.json`` and ``report.png``.

Usage::

    python studies/concealed_effects/paper_mismatch.py OUT
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import generate as world  # noqa: E402  (the world simulator of this study)

from multiscale.archive import write_archive  # noqa: E402
from multiscale.comminution.breakage import BreakageFunction  # noqa: E402
from multiscale.comminution.selection import Selection  # noqa: E402
from multiscale.comminution.strength import make_strength  # noqa: E402
from multiscale.recordings import write_csv  # noqa: E402
from multiscale.sieves import DEFAULT_APERTURES, sieve_analysis  # noqa: E402
from pbm.compression import CompressionModel  # noqa: E402
from pbm.grid import SizeGrid  # noqa: E402
from pbm.stress import StressPath  # noqa: E402

C_PEPPERCORN = 6.38
D_MIN = 1e-3
N_PARTICLES = 300
STRESS = 6.5e5


def _feed(rng):
    d = rng.uniform(*world.BED_RANGE, N_PARTICLES)
    return sieve_analysis(d, world.DENSITY * math.pi / 6 * d**3,
                          apertures=DEFAULT_APERTURES)["mass_retained"].values


def simulation_archive(path: Path, rng) -> None:
    """Single-break PBM with the 1 mm smallest fragment: the paper's DEM set-up."""
    ap = np.asarray(DEFAULT_APERTURES)
    grid = SizeGrid(np.concatenate([SizeGrid.sieves(ap).edges, [D_MIN]]))
    model = CompressionModel(grid, Selection(make_strength("logistic", world.A, world.B_SHAPE)),
                             BreakageFunction(C_PEPPERCORN, world.DMAX_RATIO))
    feed = np.concatenate([_feed(rng), [0.0]])
    res = model.predict(feed, StressPath(np.array([world.COMPRESSION]), np.array([STRESS])))
    mass = res.mass[-1][:-1]  # below 1 mm: not tracked (lost)
    ds = sieve_analysis(np.zeros(0), np.zeros(0), apertures=ap)
    ds["mass_retained"].values[:] = mass
    ds["mass_fraction"].values[:] = mass / mass.sum()
    ds.attrs.update({"smallest_fragment": D_MIN, "model": "single-break PBM, 1 mm smallest "
                     "fragment (mass below not tracked), the paper's DEM set-up",
                     "broken_mass_fraction": float(res.broken.sum() / feed.sum())})
    write_archive({"pbm/sieve": ds}, path, {"title": "paper bulk test, simulated"})


def recording(folder: Path, rng, variant: str) -> None:
    world.C_BREAK = C_PEPPERCORN
    folder.mkdir(parents=True, exist_ok=True)
    write_csv(world.crushing(rng, "null", {}), folder / "crushing.csv")
    write_csv(world.fragments(rng, "null", {}), folder / "fragments.csv")
    ap = np.asarray(DEFAULT_APERTURES)
    grid = SizeGrid.sieves(ap)
    selection = Selection(make_strength("logistic", world.A, world.B_SHAPE))
    truth = {"rebreak_fraction": 0.5} if variant == "rebreak" else {}
    mech = "secondary_breakage" if variant == "rebreak" else "null"
    rows = {"test": [], "stage": [], "aperture": [], "mass": [], "layer": []}
    for bed in range(1, 4):
        feed = _feed(rng)
        after = world._bed_world(feed, grid, selection, STRESS, mech, truth)
        frac = rng.dirichlet(np.maximum(400 * after / after.sum(), 1e-6))
        for stage, mass in (("before", feed), ("after", frac * after.sum())):
            for a, m in zip(ap, mass, strict=True):
                rows["test"].append(bed)
                rows["stage"].append(stage)
                rows["aperture"].append(a)
                rows["mass"].append(round(m * 1e3, 4) * 1e-3)
                rows["layer"].append(0)
    ds = world._sieve_dataset(rows).drop_vars("layer")
    write_csv(ds, folder / "sieve.csv")
    (folder / "recording.toml").write_text(
        'material = "peppercorn"\ndie_diameter_mm = 40\nbed_height_mm = 18\n'
        f"max_stress_Pa = {STRESS}\n", encoding="utf-8")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--seed", type=int, default=13)
    p.add_argument("--n-boot", type=int, default=19)
    a = p.parse_args(argv)
    from multiscale.diagnose import diagnose

    rng = np.random.default_rng(a.seed)
    a.out.mkdir(parents=True, exist_ok=True)
    archive = a.out / "simulation.nc"
    simulation_archive(archive, rng)
    for variant in ("fines", "rebreak"):
        folder = a.out / variant / "recordings"
        recording(folder, rng, variant)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rep = diagnose(folder, simulation=archive, rng_seed=a.seed, n_boot=a.n_boot)
        (a.out / variant / "report.json").write_text(json.dumps(rep.to_json_dict(), indent=1))
        rep.plot(a.out / variant / "report.png")
        print(f"=== recording with the missing physics: {variant}")
        print(rep.summary())


if __name__ == "__main__":
    main()
