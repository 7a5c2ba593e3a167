"""Reconstruct the built-in recordings of the four materials of Singh et al.

The paper publishes summary tables, not raw data. This script writes, per material, a
recording folder ``multiscale/data/recordings/<material>/`` whose files reproduce what was
measured and printed:

* ``crushing.csv`` - 100 crushing forces whose maximum, minimum, mean, median and standard
  deviation (sample, ddof=1) equal Table 3 at its printed precision (2 decimals; forces are
  written in 0.01 N, so the checks are exact), drawn as a smooth S-shaped empirical
  distribution: a five-parameter smooth monotone quantile function solved for the five
  statistics and taken at jittered plotting positions (:func:`reconstruct_forces`), so the
  shape comes from Table 3 alone, never from Table 4's fitted logistic; and diameters
  uniform in the Table 2 range with both range ends present (Vernier calliper, 0.01 mm).
  Forces and diameters are paired at random: the paper gives no size-strength data. All
  tests broke (``broken = 1``).
* ``fragments.csv`` (peppercorn, cane sugar, cake decoration) - the Feret diameters of the
  fragments of 10 broken particles whose per-particle c (least squares of B = x^c to the
  cumulative normalised mass, Eqs 4, 6, 7; :func:`multiscale.comminution.breakage.fit_c`)
  reproduce Table 5's range and mean, with the fragment counts of the text (peppercorn 3-5,
  cane sugar 21-65 of which 3-10 carry 90 % of the mass, cake decorations 8-111) and the
  three particles of Fig 5 (4.3 mm peppercorn, 5 fragments, 4 of nearly one size; 1.6 mm cane
  sugar, 28 fragments, 3 carry 90 %; 2.02 mm cake decoration, 111 fragments, 6 carry 90 % -
  note 2.02 mm lies just above Table 2's 1.2-2.0 mm range; the caption is followed).
* ``curves.csv`` - 5 texture-analyser curves (particles 1-5 of ``crushing.csv``; 1 mm/s
  probe, 500 Hz) with Hertz loading from Table 6's modulus, the break at that particle's
  crushing force, then Regions C and D (:func:`multiscale.curves.synthetic_curve`). Mustard
  seeds deform grossly without a sudden drop; their modulus is not in Table 6 and is an
  assumed 0.25 GPa.
* ``recording.toml`` - material, apparatus, set-up and the provenance.

Every file says it is reconstructed, never a measurement. The script is seeded and
deterministic: re-running it rewrites byte-identical files.

Usage: ``python studies/reconstruct_recordings.py [output_dir]``
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import optimize, stats

from multiscale.comminution.breakage import fit_c
from multiscale.curves import synthetic_curve
from multiscale.recordings import write_csv

PROVENANCE = (
    "reconstructed from the summary statistics of Singh et al., Tables 2, 3, 5, 6 "
    "\u2014 not measurements"
)
N_TESTS = 100
N_FRAGMENTED = 10
N_CURVES = 5

# The paper's tables (Singh, McGlinchey & Crapper), hard-coded here so the output does not
# depend on other package files (multiscale/data/paper_tables.toml, when present, holds the
# same numbers)
# Table 2 size range (mm); Table 3 max, min, mean, median, sd (N); Table 5 c range, mean;
# Table 6 E (GPa), Poisson ratio. Fragment counts from the text of "Breakage function".
MATERIALS = {
    "mustard_seed": {
        "name": "mustard seeds",
        "size_mm": (1.6, 2.6),
        "table3": (36.11, 5.91, 21.68, 20.83, 4.47),
        "E_GPa": 0.25,  # ASSUMED: mustard seeds are not in Table 6 (not simulated)
        "E_source": "assumed (mustard seeds are not in Table 6)",
        "poisson": 0.252,
        "fragments": None,
        "sudden_drop": False,
        "seed": 20160311,
    },
    "peppercorn": {
        "name": "black peppercorns",
        "size_mm": (3.4, 5.4),
        "table3": (123.56, 12.31, 61.10, 56.45, 26.36),
        "E_GPa": 0.54,
        "E_source": "Table 6",
        "poisson": 0.252,
        "fragments": {
            "c": (4.05, 13.99, 6.38),
            "count": (3, 5),
            "n90": None,
            "fig5": (4.3, 5, None),
        },
        "sudden_drop": True,
        "seed": 20160312,
    },
    "cane_sugar": {
        "name": "unrefined cane sugar",
        "size_mm": (0.8, 2.2),
        "table3": (57.25, 1.13, 15.16, 14.09, 9.11),
        "E_GPa": 4.99,
        "E_source": "Table 6",
        "poisson": 0.252,
        "fragments": {
            "c": (1.82, 4.03, 2.71),
            "count": (21, 65),
            "n90": (3, 10),
            "fig5": (1.6, 28, 3),
        },
        "sudden_drop": True,
        "seed": 20160313,
    },
    "cake_decoration": {
        "name": "cake decorations",
        "size_mm": (1.2, 2.0),
        "table3": (40.82, 5.23, 22.45, 22.29, 6.73),
        "E_GPa": 2.66,
        "E_source": "Table 6",
        "poisson": 0.252,
        "fragments": {
            "c": (2.81, 9.06, 4.54),
            "count": (8, 111),
            "n90": None,
            "fig5": (2.02, 111, 6),
        },
        "sudden_drop": True,
        "seed": 20160314,
    },
}


def force_statistics(forces: np.ndarray) -> tuple[float, float, float, float, float]:
    """Table 3's five statistics: max, min, mean, median, sample standard deviation (ddof=1)."""
    f = np.asarray(forces, dtype=float)
    return (
        float(f.max()),
        float(f.min()),
        float(f.mean()),
        float(np.median(f)),
        float(f.std(ddof=1)),
    )


# ----------------------------------------------------------------------------- strength


def _quantile_function(z: np.ndarray, params) -> np.ndarray:
    """Smooth monotone quantile function in the standard-normal score z.

    ``Q(z) = xi + int_0^z exp(c0 + c1 u + c2 u^2 + c3 u^3) du`` (five parameters
    ``xi, c0..c3``): the normal for ``c1 = c2 = c3 = 0`` (sd ``exp(c0)``), lognormal-like skew
    through ``c1``, tail weight through ``c2`` and tail asymmetry through ``c3``. Increasing
    and infinitely differentiable for any parameters. The integral is a 40-point
    Gauss-Legendre rule on [0, z] (exact to rounding for these smooth integrands).

    Parameters
    ----------
    z : ndarray, shape (n,)
        Normal scores of the plotting positions.
    params : sequence of 5 floats
        ``xi, c0, c1, c2, c3``.

    Returns
    -------
    ndarray, shape (n,)
    """
    xi, c0, c1, c2, c3 = params
    nodes, weights = np.polynomial.legendre.leggauss(40)
    u = z[:, None] * (nodes + 1.0) / 2.0
    return xi + z / 2.0 * (np.exp(c0 + c1 * u + c2 * u**2 + c3 * u**3) @ weights)


def reconstruct_forces(rng: np.random.Generator, table3, n: int = N_TESTS) -> np.ndarray:
    """n forces (N, 0.01 N steps, random order) with Table 3's five statistics, smooth shape.

    The sorted forces are a smooth quantile function (:func:`_quantile_function`, five
    parameters) at Blom's plotting positions ``(i - 3/8) / (n + 1/4)``, i = 1..n (close to the
    expected order statistics; the extremes are the expected minimum and maximum of n draws),
    the n - 2 interior positions jittered by a seeded uniform ±0.3 of a step so the sample is
    not perfectly regular. The five parameters are solved so that the maximum, minimum, mean,
    median and sample sd (ddof=1) of these n values equal Table 3 (five equations, five
    unknowns: no model fitted to Table 4 enters). The values are then rounded to 0.01 N; the
    upper middle value is set so the median is exact, and the fewest interior values whose
    rounding was closest to a half cent move by one cent so the mean is exact.
    """
    table3 = np.asarray(table3, dtype=float)
    mx, mn, mean, med = (round(v * 100) for v in table3[:4])  # in cents
    sd = float(table3[4])
    jitter = np.concatenate([[0.0], rng.uniform(-0.3, 0.3, n - 2), [0.0]])
    z = stats.norm.ppf((np.arange(1, n + 1) - 0.375 + jitter) / (n + 0.25))

    def residual(params):
        return (np.array(force_statistics(_quantile_function(z, params))) - table3) / sd

    sol = optimize.least_squares(
        residual, x0=[table3[3], np.log(sd), 0.0, 0.0, 0.0], xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    smooth = _quantile_function(z, sol.x)
    if np.max(np.abs(residual(sol.x))) * sd > 1e-6 or np.any(np.diff(smooth) <= 0.01):
        raise RuntimeError(f"no smooth quantile function for Table 3 {tuple(table3)}")
    cents = np.round(smooth * 100).astype(np.int64)
    half = n // 2
    cents[0], cents[-1] = mn, mx
    cents[half] = 2 * med - cents[half - 1]  # median (cents[half-1] + cents[half]) / 2 exact
    excess = int(cents.sum()) - mean * n
    movable = np.setdiff1d(np.arange(1, n - 1), [half - 1, half])
    residue = (smooth * 100 - cents)[movable]  # > 0: rounded down
    order = np.argsort(residue if excess > 0 else -residue, kind="stable")
    cents[movable[order[: abs(excess)]]] -= int(np.sign(excess))
    got = force_statistics(cents / 100.0)
    if (
        np.any(np.diff(cents) < 0)
        or [round(v, 2) for v in got] != [round(v, 2) for v in table3]
        or abs(got[4] - sd) > 1e-3
    ):
        raise RuntimeError(f"reconstruction missed Table 3: {got} vs {tuple(table3)}")
    return rng.permutation(cents) / 100.0


def reconstruct_diameters(rng: np.random.Generator, size_mm, n: int = N_TESTS) -> np.ndarray:
    """n diameters (mm, 0.01 mm steps) uniform in the Table 2 range, both ends present."""
    lo, hi = (round(v * 100) for v in size_mm)
    cents = rng.integers(lo, hi + 1, size=n)
    ends = rng.choice(np.arange(N_CURVES, n), 2, replace=False)  # not among the curve tests
    cents[ends[0]], cents[ends[1]] = lo, hi
    return cents / 100.0


# ----------------------------------------------------------------------------- fragments


def n90(sizes: np.ndarray) -> int:
    """Fewest largest fragments that carry 90 % of the normalised mass (Eq 7)."""
    m = np.sort(np.asarray(sizes, dtype=float) ** 3)[::-1]
    return int(np.searchsorted(np.cumsum(m) / m.sum(), 0.9 - 1e-12) + 1)


def _target_c(rng: np.random.Generator, c_min: float, c_max: float, c_mean: float, n: int):
    """n values of c: the range ends, the rest skewed towards c_min, mean exactly c_mean."""
    rest_sum = n * c_mean - c_min - c_max
    for _ in range(1000):
        v = rng.beta(1.5, 4.0, size=n - 2)
        scale = (rest_sum - (n - 2) * c_min) / ((c_max - c_min) * v.sum())
        rest = c_min + (c_max - c_min) * v * scale
        if rest.min() > c_min + 0.05 and rest.max() < c_max - 0.05:
            return np.concatenate([[c_min, c_max], rest])
    raise RuntimeError("could not spread the c values")


def _family(rng, material: str, count: int, fig5: bool, n90_exact: int | None, bimodal: bool):
    """A one-parameter family p -> relative fragment sizes (largest 1), p setting the spread.

    Peppercorns (3-5 fragments): base ratios raised to the power p (the Fig 5 particle: four
    of nearly one size and a smaller one). Cane sugar and cake decorations: the largest
    fragment plus ``count - 1`` sizes at jittered quantiles of the number density
    n(x) ~ x^(p - 4) on [x_min, 1] (mass-weighted: B = x^p, Eq 4); or, ``bimodal``, a few
    large fragments at such quantiles on [x_big, 1] and many small ones, log-uniform below
    x_big, carrying 2-12 % of the mass (the Fig 5 particles: 3 of 28 and 6 of 111 fragments
    carry 90 % of the mass).
    """
    if material == "peppercorn":
        if fig5:
            base = np.concatenate([[1.0], rng.uniform(0.93, 1.0, count - 2), [0.55]])
        else:
            base = np.concatenate([[1.0], rng.uniform(0.35, 1.0, count - 1)])
        return lambda p: base**p, (0.02, 8.0)
    if not bimodal:
        x_min = np.exp(rng.uniform(np.log(0.02), np.log(0.2)))
        u = (np.arange(count - 1) + rng.uniform(0.1, 0.9, count - 1)) / (count - 1)

        def spread(p):
            k1 = p - 3.0  # exponent of the number density x^(p-4), + 1
            if abs(k1) < 1e-9:
                x = x_min ** (1.0 - u)
            else:
                x = (x_min**k1 + u * (1.0 - x_min**k1)) ** (1.0 / k1)
            return np.concatenate([[1.0], x])

        return spread, (0.5, 20.0)
    # a few large fragments carrying most of the mass, and many small ones (the text: 3-10 of
    # 21-65 cane sugar fragments carry 90 % of the mass; 6 of 111 for the Fig 5 cake particle)
    n_big = n90_exact if n90_exact else int(rng.integers(3, min(10, count - 1) + 1))
    x_big = rng.uniform(0.15, 0.5)
    u = (np.arange(n_big - 1) + rng.uniform(0.1, 0.9, n_big - 1)) / max(n_big - 1, 1)
    x_min = rng.uniform(0.02, 0.06)
    v = np.sort(rng.uniform(size=count - n_big))
    f_small = rng.uniform(0.02, 0.12)  # mass share of the small fragments

    def sizes(p):
        k1 = p - 3.0  # exponent of the number density x^(p-4), + 1
        if abs(k1) < 1e-9:
            big = x_big ** (1.0 - u)
        else:
            big = (x_big**k1 + u * (1.0 - x_big**k1)) ** (1.0 / k1)
        big = np.concatenate([[1.0], big])
        m_big = np.sum(big**3)

        def share(x_top):
            small = x_min * (x_top / x_min) ** v
            m = np.sum(small**3)
            return m / (m + m_big) - f_small

        top = 0.95 * x_big
        if share(top) > 0:
            top = optimize.brentq(share, x_min * 1.0001, top, xtol=1e-12)
        return np.concatenate([big, x_min * (top / x_min) ** v])

    return sizes, (0.05, 40.0)


def reconstruct_fragments(rng: np.random.Generator, material: str, spec: dict, size_mm):
    """Fragment Feret diameters (mm) of 10 particles hitting the per-particle c targets."""
    c_min, c_max, c_mean = spec["c"]
    targets = _target_c(rng, c_min, c_max, c_mean, N_FRAGMENTED)
    # the Fig 5 particle (index 3): the largest free target for the peppercorn (four fragments
    # of nearly one size), the smallest for the many-fragment materials
    pick = np.argmax if material == "peppercorn" else np.argmin
    free = 2 + int(pick(targets[2:]))
    targets[[3, free]] = targets[[free, 3]]
    count_lo, count_hi = spec["count"]
    fig5_d, fig5_count, fig5_n90 = spec["fig5"]
    counts = rng.integers(count_lo, count_hi + 1, N_FRAGMENTED)
    counts[1] = count_lo
    counts[2] = count_hi if fig5_count != count_hi else counts[2]  # Fig 5's may be the maximum
    counts[3] = fig5_count
    parents = np.round(rng.uniform(*size_mm, N_FRAGMENTED), 2)
    parents[3] = fig5_d
    rows = []
    for k in range(N_FRAGMENTED):
        sizes = _fragments_hitting(
            rng,
            material,
            counts[k],
            k == 3,
            targets[k],
            parents[k],
            spec["n90"],
            fig5_n90 if k == 3 else None,
        )
        rows.append((k + 1, parents[k], sizes))
    return rows


def _fragments_hitting(rng, material, count, fig5, target, parent_mm, n90_range, n90_exact):
    for attempt in range(500):
        bimodal = n90_exact is not None or attempt % 2 == 0  # bimodal first
        family, (p_lo, p_hi) = _family(rng, material, int(count), fig5, n90_exact, bimodal)
        s_total = rng.uniform(1.15, 1.6)  # sum of m_rel > 1: the fragments are not spheres

        def sizes_for(p, family=family, s_total=s_total):
            x = family(p)
            d_max = min(parent_mm * (s_total / np.sum(x**3)) ** (1 / 3), 0.97 * parent_mm)
            return np.round(x * d_max, 3)  # Feret diameters to 1 um

        def miss(p, sizes_for=sizes_for):
            s = sizes_for(p)
            if s.min() <= 0 or np.unique(s).size < 2:
                return np.nan
            return fit_c(s)[0] - target

        grid = np.geomspace(p_lo, p_hi, 25)
        values = np.array([miss(p) for p in grid])
        ok = np.isfinite(values[:-1]) & np.isfinite(values[1:])
        sign = np.flatnonzero(ok & (np.sign(values[:-1]) != np.sign(values[1:])))
        if sign.size == 0:
            continue
        p = optimize.brentq(miss, grid[sign[0]], grid[sign[0] + 1], xtol=1e-10)
        # rounding to 1 um makes c step-wise in p: search nearby for a close hit
        near = np.linspace(p * 0.998, p * 1.002, 21)
        p = min(near, key=lambda q: abs(miss(q)) if np.isfinite(miss(q)) else np.inf)
        sizes = sizes_for(p)
        if abs(fit_c(sizes)[0] - target) > 1e-3 or sizes.min() < 0.005:
            continue
        k90 = n90(sizes)
        if n90_exact is not None and k90 != n90_exact:
            continue
        if n90_range is not None and not n90_range[0] <= k90 <= n90_range[1]:
            continue
        return rng.permutation(sizes)
    raise RuntimeError(f"no fragment set for {material} c={target} count={count}")


# ----------------------------------------------------------------------------- writing


def _attrs(material: str, spec: dict, what: str) -> dict:
    return {
        "material": material,
        "provenance": PROVENANCE,
        "reconstructed": "true",
        "content": what,
        "seed": str(spec["seed"]),
        "generator": "studies/reconstruct_recordings.py",
    }


def _crushing_dataset(material, spec, diameters_mm, forces):
    n = forces.size
    attrs = _attrs(material, spec, "single-particle crushing forces (paper Tables 2, 3)")
    attrs["statistics"] = (
        "max, min, mean, median and sample standard deviation (ddof=1) equal "
        "Table 3 to 0.01 N (smooth quantile function solved for the five statistics, at "
        "jittered Blom plotting positions); diameters uniform in Table 2's range"
    )
    attrs["pairing"] = "diameters and forces paired at random (no size-strength data published)"
    if not spec["sudden_drop"]:
        attrs["note"] = "mustard seeds deform grossly without fragmenting; force at the yield peak"
    return xr.Dataset(
        {
            "diameter": ("test", diameters_mm * 1e-3, {"units": "m"}),
            "crushing_force": ("test", forces, {"units": "N"}),
            "broken": ("test", np.ones(n, dtype=np.int8), {"units": "1"}),
        },
        coords={"particle_id": ("test", np.arange(1, n + 1))},
        attrs=attrs,
    )


def _fragments_dataset(material, spec, rows):
    ids, parent, size = [], [], []
    for pid, parent_mm, sizes in rows:
        ids += [pid] * sizes.size
        parent += [parent_mm] * sizes.size
        size += sizes.tolist()
    attrs = _attrs(
        material,
        spec,
        "Feret diameters of the fragments of 10 broken particles (paper Table 5 and text)",
    )
    attrs["c_definition"] = (
        "least squares of B = (d_f/d_max)^c to the cumulative normalised "
        "mass, m_rel = (d_f/d_p)^3 (Eqs 4, 6, 7)"
    )
    return xr.Dataset(
        {
            "parent_diameter": ("fragment", np.array(parent) * 1e-3, {"units": "m"}),
            "fragment_size": ("fragment", np.array(size) * 1e-3, {"units": "m"}),
        },
        coords={"particle_id": ("fragment", np.array(ids))},
        attrs=attrs,
    )


def _curves_dataset(material, spec, rng, diameters_mm, forces):
    parts = []
    for k in range(N_CURVES):
        d = diameters_mm[k] * 1e-3
        t, x, f = synthetic_curve(
            rng,
            d,
            spec["E_GPa"] * 1e9,
            float(forces[k]),
            poisson=spec["poisson"],
            sudden_drop=spec["sudden_drop"],
        )
        parts.append((np.full(t.size, k + 1), t, x, f, np.full(t.size, d)))
    ids, t, x, f, d = (np.concatenate(c) for c in zip(*parts, strict=True))
    attrs = _attrs(
        material,
        spec,
        "texture-analyser force-displacement curves of particles 1-5 of crushing.csv (paper Fig 3)",
    )
    attrs["sampling"] = "probe 1 mm/s, 500 Hz, force resolution 0.001 N, noise 0.01 N"
    attrs["youngs_modulus"] = f"{spec['E_GPa']} GPa, {spec['E_source']}; Hertz, two platens"
    attrs["regions"] = "A approach, B Hertz loading to the crushing force, " + (
        "C sudden drop and fragment peaks, D compaction rise"
        if spec["sudden_drop"]
        else "no sudden drop: gross deformation (mustard seeds do not fragment), D compaction rise"
    )
    return xr.Dataset(
        {
            "time": ("sample", np.round(t, 9), {"units": "s"}),
            "displacement": ("sample", np.round(x, 12), {"units": "m"}),
            "force": ("sample", np.round(f, 6), {"units": "N"}),
            "diameter": ("sample", d, {"units": "m"}),
        },
        coords={"particle_id": ("sample", ids)},
        attrs=attrs,
    )


#: The set-up of the peppercorn bed recording beside the reconstructed files (sieve.csv and
#: bed_curve.csv are SYNTHETIC, written by studies/make_bed_recording.py, not by this script).
BED_SETUP = """
[bed]
synthetic = true
generator = "studies/make_bed_recording.py"
files = ["sieve.csv", "bed_curve.csv"]
n_particles = 300
die_diameter_mm = 40.0
compression_mm = 5.0
compression_reference = "bulk_surface"
"""


def _toml(material: str, spec: dict, files: list[str]) -> str:
    lines = [
        f'material = "{material}"',
        f'name = "{spec["name"]}"',
        f'provenance = "{PROVENANCE}"',
        "reconstructed = true",
        'source = "Singh, McGlinchey & Crapper, Breakage functions of particles of four '
        'different materials subjected to uniaxial compression"',
        'generator = "studies/reconstruct_recordings.py"',
        f"seed = {spec['seed']}",
        f"files = [{', '.join(repr(f).replace(chr(39), chr(34)) for f in files)}]",
        "",
        "[apparatus]",
        'instrument = "TA XTPlus Texture Analyser (Stable Micro Systems)"',
        'probe = "cylindrical, 6 mm diameter"',
        "probe_speed_mm_s = 1.0",
        "load_cell_N = 294.3",
        "sampling_rate_Hz = 500",
        "",
        "[material_properties]",
        f"youngs_modulus_GPa = {spec['E_GPa']}",
        f'youngs_modulus_source = "{spec["E_source"]}"',
        f"poisson_ratio = {spec['poisson']}",
        "wall_youngs_modulus_GPa = 200.0",
        "wall_poisson_ratio = 0.3",
        f"fragments = {'true' if spec['fragments'] else 'false'}",
        "",
    ]
    return "\n".join(lines)


def reconstruct(material: str, out_dir: Path) -> dict:
    """Write one material's folder; return the achieved summary numbers."""
    spec = MATERIALS[material]
    # one independent stream per part: changing how one part is drawn leaves the others as
    # they were (the curves use the forces and diameters, so they follow those)
    rng_forces, rng_sizes, rng_fragments, rng_curves = np.random.default_rng(spec["seed"]).spawn(4)
    folder = out_dir / material
    folder.mkdir(parents=True, exist_ok=True)
    forces = reconstruct_forces(rng_forces, spec["table3"])
    diameters = reconstruct_diameters(rng_sizes, spec["size_mm"])
    if material == "peppercorn":
        diameters[0] = 4.14  # the particle of Fig 3 (curve 1)
    write_csv(
        _crushing_dataset(material, spec, diameters, forces), folder / "crushing.csv", "crushing"
    )
    files = ["crushing.csv", "curves.csv"]
    summary = {"table3": force_statistics(forces), "size_mm": (diameters.min(), diameters.max())}
    if spec["fragments"]:
        rows = reconstruct_fragments(rng_fragments, material, spec["fragments"], spec["size_mm"])
        write_csv(_fragments_dataset(material, spec, rows), folder / "fragments.csv", "fragments")
        files.append("fragments.csv")
        c = np.array([fit_c(s)[0] for _, _, s in rows])
        summary |= {
            "c": (c.min(), c.max(), c.mean()),
            "counts": [s.size for _, _, s in rows],
            "n90": [n90(s) for _, _, s in rows],
        }
    write_csv(
        _curves_dataset(material, spec, rng_curves, diameters, forces),
        folder / "curves.csv",
        "curves",
    )
    text = _toml(material, spec, files)
    if material == "peppercorn":
        text += BED_SETUP
    (folder / "recording.toml").write_text(text, encoding="utf-8")
    return summary


def main(out_dir: str | Path | None = None) -> dict:
    root = Path(__file__).resolve().parents[1] / "multiscale" / "data" / "recordings"
    out = Path(out_dir) if out_dir is not None else root
    results = {}
    for material, spec in MATERIALS.items():
        s = reconstruct(material, out)
        results[material] = s
        got = ", ".join(f"{v:.2f}" for v in s["table3"])
        want = ", ".join(f"{v:.2f}" for v in spec["table3"])
        print(f"{material:16s} Table 3 (max, min, mean, median, sd) {got}  [paper {want}]")
        print(
            f"{'':16s} diameters {s['size_mm'][0]:.2f}-{s['size_mm'][1]:.2f} mm "
            f"[paper {spec['size_mm'][0]}-{spec['size_mm'][1]}]"
        )
        if "c" in s:
            lo, hi, mean = spec["fragments"]["c"]
            print(
                f"{'':16s} c {s['c'][0]:.3f}-{s['c'][1]:.3f} mean {s['c'][2]:.3f} "
                f"[paper {lo}-{hi} mean {mean}]; fragments {min(s['counts'])}-"
                f"{max(s['counts'])}; 90 % mass in {min(s['n90'])}-{max(s['n90'])}"
            )
    return results


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
