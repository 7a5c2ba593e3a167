"""Generate recording folders with one concealed mechanism each (and null folders).

A simulator of the *world*, kept apart from the diagnosis code: it uses the package's
comminution objects and PBM to synthesise recordings, never :mod:`multiscale.diagnose`.
Each case folder holds ``crushing.csv`` (100 tests), ``fragments.csv`` (10 broken
particles), ``curves.csv`` (10 force-displacement curves), ``sieve.csv`` (4 beds x 3 layers
sieved before/after) and ``bed_curve.csv``, plus ``recording.toml`` - all written by
:func:`multiscale.recordings.write_csv`.  Exactly one file carries the hidden effect (or
none).  Case folders are named ``case_000`` ... in shuffled order; the truth is written to
``truth.json`` *beside* the ``recordings/`` directory, which is all the blind run sees.

World (peppercorn, paper Tables 2-6):

* strength logistic a = 56.44 N, b = 3.57; 5 % of tests stopped early (censored) at a random
  force; half the cases have preloaded tests (preload_N 0.3-0.6 a, preload_cycles 1-50)
  without effect unless ``fatigue`` is hidden;
  size_effect: a(d) = a (d/d_ref)^k, k ~ U(1.5, 2.5);
  fatigue: strength x exp(-beta n P/a), beta ~ U(0.03, 0.08);
  non_breaking_fraction: phi ~ U(0.1, 0.25) of the particles never break, recorded
  broken = 0 at the 294.3 N load-cell limit;
* fragments: mass-space tiling of B (the sampler of
  :meth:`~multiscale.comminution.breakage.BreakageFunction.fragments`, here for any B),
  d_max/d_p = 0.63, fragments below 0.2 mm not seen, Feret diameters = sphere diameters x
  lognormal(0, 0.05).  Breakage parameter c = 2.71 (Table 5, cane sugar) rather than the
  peppercorn 6.38: with c = 6.38 fragments below the 1.18 mm sieve carry under 0.5 % of
  the broken mass, so no fines mechanism has a signature at these sizes (run
  ``--breakage-c 6.38`` to see it); the strength, sizes and bed are the peppercorn's;
  bimodal_breakage: B = (1 - w) x^c + w x^c_f, w ~ U(0.15, 0.3), c_f ~ U(0.8, 1.5);
* curves: Hertz (E = 0.54 GPa +- 10 %, nu 0.252, steel platens), noise 0.02 N, 500 Hz at
  1 mm/s; elastoplastic_contact: Thornton branch above p_y ~ U(40, 80) MPa;
* beds: 100 particles 3.34-5.15 mm per layer sample, single-break PBM at the bed stress
  that breaks ~15 % of the mass, Dirichlet noise (concentration 400) on the after fractions;
  secondary_breakage: a fraction s ~ U(0.3, 0.8) of the fresh fragments breaks again by B;
  wall_friction: stress exp(-4 muK z / D), muK ~ U(0.2, 0.5), D = 40 mm, H = 18 mm;
  fines_truncation: mass below d_cut ~ U(0.8, 1.1) mm (the DEM's 1 mm) lost from the pan.

Usage::

    python studies/concealed_effects/generate.py OUT --replicates 10 --seed 1
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.selection import Selection
from multiscale.comminution.strength import make_strength
from multiscale.curves import effective_modulus, hertz_force
from multiscale.recordings import write_csv
from multiscale.sieves import DEFAULT_APERTURES, sieve_analysis
from pbm.compression import CompressionModel
from pbm.grid import SizeGrid
from pbm.stress import StressPath

MECHANISMS = ("null", "size_effect", "fatigue", "non_breaking_fraction", "bimodal_breakage",
              "fines_truncation", "elastoplastic_contact", "secondary_breakage", "wall_friction")
KINDS = ("crushing", "fragments", "curves", "sieve")

A, B_SHAPE, DMAX_RATIO = 56.44, 3.57, 0.63
#: breakage parameter of the world; 2.71 is Table 5's cane sugar (see the module docstring)
C_BREAK = 2.71
E_P, NU = 0.54e9, 0.252
SIZE_RANGE = (3.4e-3, 5.4e-3)
BED_RANGE = (3.34e-3, 5.15e-3)
DENSITY = 1100.0
LOAD_CELL = 294.3
DIE, HEIGHT, COMPRESSION = 40e-3, 18e-3, 5e-3
N_LAYERS = 3


def draw_truth(rng: np.random.Generator, mechanism: str) -> dict:
    """The hidden mechanism's parameters (SI) for one case."""
    u = rng.uniform
    return {
        "null": {},
        "size_effect": {"size_exponent": u(1.5, 2.5)},
        "fatigue": {"damage_rate": u(0.03, 0.08)},
        "non_breaking_fraction": {"fraction": u(0.1, 0.25)},
        "bimodal_breakage": {"chip_fraction": u(0.15, 0.3), "chip_exponent": u(0.8, 1.5)},
        "fines_truncation": {"cut_diameter": u(0.8e-3, 1.1e-3)},
        "elastoplastic_contact": {"yield_pressure": u(40e6, 80e6)},
        "secondary_breakage": {"rebreak_fraction": u(0.3, 0.8)},
        "wall_friction": {"janssen_coefficient": u(0.2, 0.5)},
    }[mechanism]


def _var(dim, values, units, long_name, file_column=None):
    attrs = {"units": units, "long_name": long_name}
    if file_column:
        attrs["file_column"] = file_column
    return xr.Variable(dim, values, attrs)


# ---------------------------------------------------------------- crushing tests
def crushing(rng, mech: str, truth: dict, n: int = 100, preload: bool = False) -> xr.Dataset:
    d = rng.uniform(*SIZE_RANGE, n)
    k = truth.get("size_exponent", 0.0)
    dist = make_strength("logistic", A, B_SHAPE, size_exponent=k,
                         reference_diameter=float(np.median(d)) if k else None)
    strength = dist.sample(rng, n, d)
    p_load = np.zeros(n)
    cycles = np.zeros(n)
    if preload or mech == "fatigue":
        pre = rng.random(n) < 0.5
        p_load[pre] = rng.uniform(0.3, 0.6, pre.sum()) * A
        cycles[pre] = rng.choice([1, 5, 10, 20, 50], pre.sum())
    if mech == "fatigue":
        strength = strength * np.exp(-truth["damage_rate"] * cycles * p_load / A)
    force, broken = strength.copy(), np.ones(n, dtype=np.int8)
    if mech == "non_breaking_fraction":
        never = rng.random(n) < truth["fraction"]
        force[never], broken[never] = LOAD_CELL, 0
    stop = rng.random(n) < 0.05
    limit = rng.uniform(0.2, 1.0, n) * A
    early = stop & (limit < force)
    force[early], broken[early] = limit[early], 0
    force = np.minimum(force, LOAD_CELL)
    broken[force >= LOAD_CELL] = 0
    data = {
        "diameter": _var("test", np.round(d * 1e3, 2) * 1e-3, "m", "particle diameter"),
        "crushing_force": _var("test", np.round(force, 2), "N", "crushing force"),
        "broken": _var("test", broken, "1", "broke at that force"),
    }
    if preload or mech == "fatigue":
        data["preload"] = _var("test", p_load, "N", "preload", "preload_N")
        data["preload_cycles"] = _var("test", cycles, "1", "preload cycles", "preload_cycles")
    coords = {"particle_id": _var("test", np.arange(1, n + 1), "1", "particle identifier")}
    return xr.Dataset(data, coords=coords, attrs={"material": "peppercorn",
                                                  "recording_kind": "crushing"})


# ---------------------------------------------------------------- fragments
def tile_fragments(rng, cumulative_inverse, d_p: float, r: float, d_min: float):
    """Mass-space tiling for any cumulative B (see breakage.py's sampler), sphere sizes."""
    e, out = 1.0, []
    s_min = None
    while e > 0:
        v = rng.random()
        # solve s + v w(x(s)) = e by fixed-point iteration, w = (r x)^3
        s = e
        for _ in range(20):
            s = e - v * (r * cumulative_inverse(max(s, 0.0))) ** 3
        s = max(s, 0.0)
        x = cumulative_inverse(s)
        if x * r * d_p < d_min:
            break
        w = (r * x) ** 3
        if w > e:
            x = (e ** (1 / 3)) / r
            w = e
        out.append(x * r * d_p)
        e -= w
        if s_min is not None and s < s_min:
            break
    return np.array(out)


def fragments(rng, mech: str, truth: dict, n: int = 10, d_min: float = 0.2e-3) -> xr.Dataset:
    """Broken particles' Feret diameters; fragments below ``d_min`` (microscope) not seen."""
    pid, parent, size = [], [], []
    w = truth.get("chip_fraction", 0.0)
    cf = truth.get("chip_exponent", 1.0)
    xg = np.concatenate([[0.0], np.geomspace(1e-6, 1.0, 4000)])
    bg = (1 - w) * xg**C_BREAK + w * xg**cf

    def inverse(s):
        return float(np.interp(s, bg, xg))

    for i in range(n):
        d_p = rng.uniform(*SIZE_RANGE)
        sizes = tile_fragments(rng, inverse, d_p, DMAX_RATIO, d_min)
        if sizes.size < 2:
            sizes = np.array([DMAX_RATIO * d_p, 0.5 * DMAX_RATIO * d_p])
        feret = sizes * rng.lognormal(0.0, 0.05, sizes.size)
        pid += [i + 1] * sizes.size
        parent += [d_p] * sizes.size
        size += list(feret)
    return xr.Dataset(
        {"parent_diameter": _var("fragment", np.round(np.array(parent) * 1e3, 3) * 1e-3, "m",
                                 "parent diameter"),
         "fragment_size": _var("fragment", np.round(np.array(size) * 1e3, 4) * 1e-3, "m",
                               "Feret diameter")},
        coords={"particle_id": _var("fragment", np.array(pid), "1", "particle identifier")},
        attrs={"material": "peppercorn", "recording_kind": "fragments"})


# ---------------------------------------------------------------- curves
def curve(rng, d: float, e: float, strength: float, p_y: float | None):
    """Regions A, B (Hertz or Thornton), a drop and a short Region C; time, x, force."""
    speed, rate = 1e-3, 500.0
    step = speed / rate
    contact = 0.2e-3 + rng.uniform(0, step)
    x = np.arange(int((contact + 0.8 * d) / step)) * step
    delta = np.clip(x - contact, 0, None)
    if p_y is None:
        f = hertz_force(delta, d, e, NU)
    else:
        e_star = effective_modulus(e, NU)
        r = d / 2
        alpha = delta / 2
        alpha_y = (math.pi * p_y / (2 * e_star)) ** 2 * r
        coef = 4 / 3 * e_star * math.sqrt(r)
        f = np.where(alpha <= alpha_y, coef * alpha**1.5,
                     coef * alpha_y**1.5 + math.pi * p_y * r * (alpha - alpha_y))
    k = int(np.argmax(f >= strength))
    force = f.copy()
    force[k] = strength
    m = min(x.size, k + 1 + int(0.3e-3 / step))
    force[k + 1:m] = strength * rng.uniform(0.05, 0.3, m - k - 1)
    x, force = x[:m], force[:m]
    noisy = force + rng.normal(0, 0.02, m)
    noisy[k] = strength
    return x / speed, x, np.round(noisy, 3)


def curves(rng, mech: str, truth: dict, n: int = 10) -> xr.Dataset:
    t_all, x_all, f_all, id_all, d_all = [], [], [], [], []
    dist = make_strength("logistic", A, B_SHAPE)
    for i in range(n):
        d = rng.uniform(*SIZE_RANGE)
        e = E_P * rng.uniform(0.9, 1.1)
        s = float(np.clip(dist.sample(rng, 1)[0], 15.0, 200.0))
        t, x, f = curve(rng, d, e, s, truth.get("yield_pressure"))
        t_all.append(t)
        x_all.append(x)
        f_all.append(f)
        id_all.append(np.full(t.size, i + 1))
        d_all.append(np.full(t.size, round(d * 1e3, 2) * 1e-3))
    cat = np.concatenate
    return xr.Dataset(
        {"time": _var("sample", cat(t_all), "s", "time"),
         "displacement": _var("sample", cat(x_all), "m", "probe displacement"),
         "force": _var("sample", cat(f_all), "N", "force"),
         "diameter": _var("sample", cat(d_all), "m", "particle diameter")},
        coords={"particle_id": _var("sample", cat(id_all), "1", "particle identifier")},
        attrs={"material": "peppercorn", "recording_kind": "curves"})


# ---------------------------------------------------------------- beds
def _bed_world(feed, grid, selection, stress, mech, truth):
    breakage = BreakageFunction(C_BREAK, DMAX_RATIO)
    cut = truth.get("cut_diameter") if mech == "fines_truncation" else None
    g = SizeGrid(np.concatenate([grid.edges, [cut]])) if cut else grid
    f = np.concatenate([feed, [0.0]]) if cut else feed
    model = CompressionModel(g, selection, breakage)
    path = StressPath(np.array([COMPRESSION]), np.array([stress]))
    res = model.predict(f, path)
    mass = res.mass[-1].copy()
    if mech == "secondary_breakage":
        frag = model.matrix @ res.broken[-1]
        again = truth["rebreak_fraction"] * frag
        again[-1] = 0.0
        mass = mass - again + model.matrix @ again
    if cut:
        mass = np.concatenate([mass[:-2], [mass[-2]]])
    return mass


def beds(rng, mech: str, truth: dict, n_beds: int = 4):
    apertures = np.asarray(DEFAULT_APERTURES)
    grid = SizeGrid.sieves(apertures)
    selection = Selection(make_strength("logistic", A, B_SHAPE))
    # bed stress breaking ~15 % of the mass of a reference bed (fixed, not per case)
    stress0 = 6.5e5
    rows = {"test": [], "stage": [], "aperture": [], "mass": [], "layer": []}
    bed_rows = {"test": [], "x": [], "f": []}
    area = math.pi * DIE**2 / 4
    tid = 0
    for bed in range(n_beds):
        for layer in range(1, N_LAYERS + 1):
            tid += 1
            d = rng.uniform(*BED_RANGE, 100)
            m = DENSITY * math.pi / 6 * d**3
            feed = sieve_analysis(d, m, apertures=apertures)["mass_retained"].values
            z = (layer - 0.5) / N_LAYERS * HEIGHT
            stress = stress0
            if mech == "wall_friction":
                stress *= math.exp(-4 * truth["janssen_coefficient"] * z / DIE)
            after = _bed_world(feed, grid, selection, stress, mech, truth)
            frac = rng.dirichlet(np.maximum(400 * after / after.sum(), 1e-6))
            after_mass = frac * after.sum()
            for stage, mass in (("before", feed), ("after", after_mass)):
                for a, mm in zip(apertures, mass, strict=True):
                    rows["test"].append(tid)
                    rows["stage"].append(stage)
                    rows["aperture"].append(a)
                    rows["mass"].append(round(mm * 1e3, 4) * 1e-3)
                    rows["layer"].append(layer)
        x = np.linspace(0, COMPRESSION, 51)
        f = stress0 * area * (x / COMPRESSION) ** 2 * rng.uniform(0.97, 1.03)
        bed_rows["test"] += [bed + 1] * x.size
        bed_rows["x"] += list(x)
        bed_rows["f"] += list(f + rng.normal(0, 1.0, x.size))
    sieve_ds = _sieve_dataset(rows)
    bed_ds = xr.Dataset(
        {"displacement": _var("sample", np.array(bed_rows["x"]), "m", "platen displacement"),
         "force": _var("sample", np.round(np.array(bed_rows["f"]), 2), "N", "platen force")},
        coords={"test_id": _var("sample", np.array(bed_rows["test"]), "1", "bed test")},
        attrs={"material": "peppercorn", "recording_kind": "bed_curve"})
    return sieve_ds, bed_ds


def _sieve_dataset(rows) -> xr.Dataset:
    tests = np.unique(rows["test"])
    stages = np.array(["before", "after"])
    ap = np.asarray(DEFAULT_APERTURES)
    mass = np.full((tests.size, 2, ap.size), np.nan)
    layer = np.zeros((tests.size, 2))
    for t, s, a, m, lay in zip(rows["test"], rows["stage"], rows["aperture"], rows["mass"],
                               rows["layer"], strict=True):
        i, j, k = int(np.searchsorted(tests, t)), int(s == "after"), int(np.argmin(abs(ap - a)))
        mass[i, j, k] = m
        layer[i, j] = lay
    return xr.Dataset(
        {"mass_retained": (("test", "stage", "aperture"), mass, {"units": "kg"}),
         "layer": (("test", "stage"), layer, {"units": "1", "file_column": "layer"})},
        coords={"test": tests, "stage": stages, "aperture": ("aperture", ap, {"units": "m"})},
        attrs={"material": "peppercorn", "recording_kind": "sieve"})


# ---------------------------------------------------------------- cases
def write_case(folder: Path, rng, mech: str, truth: dict, kinds=KINDS, preload=False) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    if "crushing" in kinds:
        write_csv(crushing(rng, mech, truth, preload=preload), folder / "crushing.csv")
    if "fragments" in kinds:
        write_csv(fragments(rng, mech, truth), folder / "fragments.csv")
    if "curves" in kinds:
        write_csv(curves(rng, mech, truth), folder / "curves.csv")
    if "sieve" in kinds:
        sieve_ds, bed_ds = beds(rng, mech, truth)
        write_csv(sieve_ds, folder / "sieve.csv")
        write_csv(bed_ds, folder / "bed_curve.csv")
    (folder / "recording.toml").write_text(
        'material = "peppercorn"\n'
        f"die_diameter_mm = {DIE * 1e3:g}\nbed_height_mm = {HEIGHT * 1e3:g}\n"
        f"compression_mm = {COMPRESSION * 1e3:g}\n", encoding="utf-8")


def generate(out: Path, replicates: int, seed: int, mechanisms=MECHANISMS,
             kinds=KINDS, null_factor: int = 2) -> dict:
    """Write ``out/recordings/case_*`` and ``out/truth.json``; returns the truth."""
    rng = np.random.default_rng(seed)
    plan = []
    for mech in mechanisms:
        plan += [mech] * (replicates * (null_factor if mech == "null" else 1))
    order = rng.permutation(len(plan))
    truth = {}
    for number, idx in enumerate(order):
        mech = plan[idx]
        name = f"case_{number:03d}"
        params = draw_truth(rng, mech)
        preload = bool(rng.random() < 0.5)
        write_case(out / "recordings" / name, rng, mech, params, kinds, preload)
        truth[name] = {"mechanism": mech, "parameters": params, "preloaded_tests": preload}
    out.mkdir(parents=True, exist_ok=True)
    (out / "truth.json").write_text(json.dumps(truth, indent=1), encoding="utf-8")
    return truth


def main(argv=None) -> None:
    global C_BREAK
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--replicates", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--mechanisms", nargs="*", default=list(MECHANISMS))
    p.add_argument("--kinds", nargs="*", default=list(KINDS))
    p.add_argument("--breakage-c", type=float, default=2.71,
                   help="breakage parameter c of the world (default 2.71)")
    p.add_argument("--null-factor", type=int, default=2,
                   help="null folders per replicate (more nulls: a sharper false-positive rate)")
    a = p.parse_args(argv)
    C_BREAK = a.breakage_c
    generate(a.out, a.replicates, a.seed, a.mechanisms, a.kinds, a.null_factor)


if __name__ == "__main__":
    main()
