"""Break events in the DEM against the paper (issue 4): Figs 8-9 (single particles) and Fig 12
(the 300-peppercorn bed).

Single particles (peppercorn, cane sugar, cake decorations; mustard seeds do not fragment):
``n`` breaks per material, each a different seed and a parent diameter uniform over Table 2's
size range, crushed between the base and a platen at 0.05 m/s and stopped 0.1 ms after the
primary break (:func:`dem.breakage.crush_until_break`). Reported per material:

* the break force minus the strength, against one step's Hertz force increment;
* fragment counts (median, range) beside Fig 8's 2, 12 and 5 daughters;
* Fig 9: the mass-weighted cumulative distribution of ``x = d / d_max`` (``d_max =
  dmax_ratio d_p``, fines below ``d_min`` at x = 0) pooled over all breaks, its sup distance to
  ``x^c`` (against the sampler's documented accuracy ``0.2 dmax_ratio^3`` + a Kolmogorov
  allowance ``1.36/sqrt(n)``) and to the sampler's own pooled distribution for the same parents
  (independent draws; allowance ``1.36 sqrt(2/n)``): the DEM must not distort what the sampler
  produces;
* the largest kinetic-energy rise in the 0.1 ms after an event and the elastic energy the
  event removed.

Bed: 300 peppercorns (paper: 3.34-5.15 mm, density 1200 kg/m^3 and friction 0.5 ASSUMED,
restitution 0.3/0.5, dt 2 us, d_min 1 mm), the LIGGGHTS settled packing and/or beds settled
here, compressed at 0.05 m/s (paper: 1 mm/min, impractical) until 5 mm past first contact AND
5 mm below the bulk surface; number broken reported against both references, sieve analysis
before/after, platen force-displacement.

Known limitation (bed): with the paper's size-independent strengths a 1-3 mm fragment is as
strong as a whole peppercorn and can carry 50-80 N with overlaps of 15-30 % of its radius;
when its support breaks, the platen contact's strain energy shoots it out above the engine's
20 m/s speed limit (InstabilityError; settled seed 4 of 0-4 at dt = 2 us, not at 0.25 us).
``--size-exponent 2`` draws strengths with ``a(d) = a (d/d_ref)^2`` (force strength growing with
the loaded area, Hiramatsu-Oka; an ASSUMPTION, d_ref = 4.4 mm, the middle of Table 2's tested
sizes), so that small fragments break before they carry such loads.

Run: ``python studies/dem_breakage_validation.py [--breaks 200] [--bed-seeds 0 1]
[--liggghts] [--size-exponent 2] [--speed 0.05] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from dem.breakage import BreakageHandler, BreakageModel, crush_until_break
from dem.contact import ContactModel
from dem.events import CONTROL
from dem.particles import Particles
from dem.scenarios import (
    _bed_simulation,
    _bed_state,
    _compress_finish,
    _compress_start,
    bed_diameters,
    insert_without_overlap,
    load_packing,
)
from multiscale.materials import BULK_TEST, get_material
from multiscale.sieves import sieve_analysis

#: Smallest simulated fragment per material in the single-particle runs. Peppercorn: the
#: paper's 1 mm. Cane sugar and cake decorations are 0.8-2.2 and 1.2-2.0 mm particles, which a
#: 1 mm cut would leave with one or two fragments; 0.2 mm is a CHOICE (the paper does not say
#: what BGU-DEM used for its single-particle runs).
D_MIN = {"peppercorn": 1.0e-3, "cane_sugar": 0.2e-3, "cake_decoration": 0.2e-3}
FIG8_DAUGHTERS = {"peppercorn": 2, "cane_sugar": 12, "cake_decoration": 5}
LIGGGHTS_PACKING = Path("/work/shared/reference/liggghts/settled_bed_seed49979687.csv")


def _pooled_cdf(parents, dmax_ratio, points):
    """Mass-weighted pooled CDF of x = d/(dmax_ratio d_p) at ``points``; each parent is a
    (d_p, fragment diameters, fines volume / (pi/6)) triple; fines sit at x = 0."""
    masses, xs = [], []
    for d_p, frags, fines in parents:
        masses.append((np.asarray(frags) / d_p) ** 3)
        masses.append([fines / d_p**3])
        xs.append(np.asarray(frags) / (dmax_ratio * d_p))
        xs.append([0.0])
    m = np.concatenate(masses)
    x = np.concatenate(xs)
    order = np.argsort(x)
    cum = np.cumsum(m[order]) / m.sum()
    pos = np.searchsorted(x[order], points, side="right")
    return np.where(pos > 0, cum[np.maximum(pos - 1, 0)], 0.0)


def _sup(a_parents, b, dmax_ratio, c=None):
    """Sup distance between the pooled CDF of ``a_parents`` and either ``x^c`` or the pooled
    CDF of ``b`` (evaluated on a fine grid plus both sides of every jump)."""
    jumps = np.concatenate([np.asarray(f) / (dmax_ratio * d) for d, f, _ in a_parents]
                           + ([np.asarray(f) / (dmax_ratio * d) for d, f, _ in b] if b else []))
    pts = np.unique(np.clip(np.concatenate([np.linspace(0, 1, 2001), jumps, jumps - 1e-12]),
                            0, 1))
    fa = _pooled_cdf(a_parents, dmax_ratio, pts)
    fb = pts**c if c is not None else _pooled_cdf(b, dmax_ratio, pts)
    return float(np.max(np.abs(fa - fb)))


def single_particle_validation(material: str, n_breaks: int = 200, seed0: int = 0,
                               speed: float = 0.05, after: float = 1.0e-4) -> dict:
    """``n_breaks`` single-particle breaks of ``material`` (module docstring)."""
    mat = get_material(material)
    bf = mat.breakage()
    contact = ContactModel(particle=mat.elastic())
    d_min = D_MIN[material]
    base = BreakageModel(mat.strength(), bf, d_min=d_min, seed=0)
    rng_d = np.random.default_rng(seed0)
    rng_ref = np.random.default_rng(seed0 + 10_000)
    dem_parents, ref_parents = [], []
    counts, primary_counts, excess, excess_steps, ke_rise, e_removed = [], [], [], [], [], []
    ke_bound = []
    n_secondary = 0
    t0 = time.perf_counter()
    for k in range(n_breaks):
        d_p = float(rng_d.uniform(*mat.size_range))
        info = crush_until_break(dataclasses.replace(base, seed=seed0 + k), d_p, contact,
                                 speed=speed, after=after)
        if not info["broken"]:
            raise RuntimeError(f"{material} seed {seed0 + k} did not break")
        h = info["handler"]
        ev = h.events
        m_p = h.initial_mass
        frags = info["diameters"]
        dem_parents.append((d_p, frags, info["fines_mass"] / m_p * d_p**3))
        f_ref, v_ref = bf.fragments(rng_ref, d_p, d_min)
        ref_parents.append((d_p, f_ref, v_ref / (math.pi / 6.0)))
        counts.append(frags.size)
        primary_counts.append(ev["n_fragments"][0])
        n_secondary += h.n_broken - 1
        s = info["strength"]
        excess.append((info["break_force"] - s) / s)
        step = 1.5 * s / info["break_displacement"] * speed * info["dt_at_break"]
        excess_steps.append((info["break_force"] - s) / step)
        ke_rise.append(info["max_kinetic_energy_after"] - info["kinetic_energy_at_break"])
        ke_bound.append(0.5 * m_p * base.release_speed**2)
        e_removed.append(ev["elastic_energy_before"][0] - ev["elastic_energy_after"][0])
    n = n_breaks
    out = {
        "material": material, "n_breaks": n, "d_min_m": d_min, "c": bf.c,
        "dmax_ratio": bf.dmax_ratio, "platen_speed_m_s": speed,
        "seconds": time.perf_counter() - t0,
        "break_force_excess_rel_max": float(np.max(excess)),
        "break_force_excess_rel_min": float(np.min(excess)),
        "break_force_excess_in_steps_max": float(np.max(excess_steps)),
        "fragments_primary_median": float(np.median(primary_counts)),
        "fragments_primary_range": [int(np.min(primary_counts)), int(np.max(primary_counts))],
        "fragments_final_median": float(np.median(counts)),
        "fig8_daughters": FIG8_DAUGHTERS[material],
        "secondary_breaks": int(n_secondary),
        "sup_dem_vs_xc": _sup(dem_parents, None, bf.dmax_ratio, bf.c),
        "sup_sampler_vs_xc": _sup(ref_parents, None, bf.dmax_ratio, bf.c),
        "sup_dem_vs_sampler": _sup(dem_parents, ref_parents, bf.dmax_ratio),
        "allowance_vs_xc": 0.2 * bf.dmax_ratio**3 + 1.36 / math.sqrt(n),
        "allowance_two_sample": 1.36 * math.sqrt(2.0 / n),
        "ke_rise_max_J": float(np.max(ke_rise)),
        "ke_rise_max_over_bound": float(np.max(np.asarray(ke_rise) / np.asarray(ke_bound))),
        "elastic_energy_removed_median_J": float(np.median(e_removed)),
    }
    out["fig9_pass"] = bool(out["sup_dem_vs_sampler"] <= out["allowance_two_sample"]
                            and out["sup_dem_vs_xc"] <= out["allowance_vs_xc"])
    return out


# ------------------------------------------------------------------------------ bed
def _sieve(diameters, masses, fines):
    ds = sieve_analysis(diameters, masses, fines_mass=fines)
    return {f"{a * 1e3:.2f}": float(m) for a, m in zip(ds.aperture.values,
                                                       ds.mass_retained.values, strict=True)}


def bed_with_breakage(seed: int = 0, packing: dict | None = None, compression: float = 5.0e-3,
                      speed: float = 0.05, dt: float = 2.0e-6, d_min: float = 1.0e-3,
                      output_interval: float = 1.0e-4, settle_max: float = 1.0,
                      compress_dt: float | None = None, size_exponent: float = 0.0) -> dict:
    """The paper's bulk test with breakage (module docstring). ``packing`` = a dict from
    :func:`dem.scenarios.load_packing` (else 300 spheres inserted and settled with ``seed``)."""
    mat = get_material("peppercorn")
    contact = ContactModel(particle=mat.elastic())
    radius_c = BULK_TEST.cylinder_diameter / 2
    strength = mat.strength()
    if size_exponent:  # a(d) = a (d / d_ref)^k, d_ref = mid of Table 2's tested sizes
        strength = strength.with_size_effect(size_exponent, float(np.mean(mat.size_range)))
    model = BreakageModel(strength, mat.breakage(), d_min=d_min, seed=seed,
                          size_scaling=bool(size_exponent))
    t_start = time.perf_counter()
    if packing is None:
        rng = np.random.default_rng(seed)
        diam = bed_diameters(rng, BULK_TEST.n_particles, *BULK_TEST.size_range)
        pos = insert_without_overlap(rng, diam, radius_c, 0.022)
        p = Particles(4 * BULK_TEST.n_particles)
        vel = np.zeros((diam.size, 3))
        vel[:, 2] = -0.5
        p.add(pos, diam / 2, density=contact.particle.density, v=vel)
        height = float(np.max(pos[:, 2]) + 2 * BULK_TEST.size_range[1])
    else:
        p = Particles(4 * packing["radius"].size)
        p.add(packing["x"], packing["radius"], mass=packing["mass"], v=packing["v"])
        height = float(np.max(packing["x"][:, 2] + packing["radius"])) + 2.2e-3
    sim = _bed_simulation(p, radius_c, height, contact, dt, False, None)
    handler = BreakageHandler(model).attach(sim)  # strengths at creation
    if packing is None:
        m_mean = float(np.mean(p.view("mass")))
        ke_limit = 1e-6 * p.n * m_mean * 9.81 * float(np.mean(2 * p.view("radius")))

        def check(s):
            if s.time >= 0.1 and s.kinetic_energy() < ke_limit:
                s.stop()

        sim.add_output(1e-3, callback=check)
        sim.run(settle_max, progress=False)
        sim.scheduler = type(sim.scheduler)()
        sim.scheduler.now = sim.time
    settle_seconds = time.perf_counter() - t_start
    if compress_dt is not None:
        sim.set_dt(compress_dt)
    broken_settling = handler.n_broken
    state = _bed_state(p, radius_c)
    n0 = p.n
    before = _sieve(2 * p.radius[:n0], p.mass[:n0], handler.fines_mass)
    gap, margin = 2.0e-4, 3.0e-4
    z0 = state["bed_top_m"] + gap
    bulk_top = state["bed_height_m"]
    total = compression + (state["bed_top_m"] - bulk_top)  # 5 mm below the bulk surface
    snaps = []
    t0 = sim.time

    def snapshot(ev):  # a plain event: an extra output would disturb the force record
        snaps.append((sim.time, 2 * p.radius[: p.n].copy(), p.mass[: p.n].copy(),
                      handler.fines_mass))
        sim.schedule(ev.time + 10 * output_interval, snapshot, CONTROL, "snapshot")

    sim.schedule(t0, snapshot, CONTROL, "snapshot")
    k0 = sim.kernel_seconds
    ps0 = sim.particle_steps
    t_c = time.perf_counter()
    c = _compress_start(sim, radius_c, max(total, compression), speed, gap, margin,
                        output_interval)
    sim.run(c["until"], progress=False)
    series, extra, cattrs = _compress_finish(sim, c)
    compress_seconds = time.perf_counter() - t_c
    fc = cattrs["first_contact_travel_m"]
    ev_t = np.asarray(handler.events["time"])
    ev_gen = np.asarray(handler.events["parent_generation"], dtype=int)
    travel = speed * (ev_t - t0)
    from_fc = travel - fc
    from_bulk = bulk_top - (z0 - travel)

    def broken_by(disp, limit):
        original = int(np.sum((disp <= limit) & (ev_gen == 0)))
        return original, int(np.sum(disp <= limit))

    def snap_at(target_travel):
        k = int(np.argmin([abs(speed * (t - t0) - target_travel) for t, *_ in snaps]))
        _, d, m, f = snaps[k]
        return _sieve(d, m, f), float(speed * (snaps[k][0] - t0))

    after_fc, at_fc = snap_at(fc + compression)
    after_bulk, at_bulk = snap_at(z0 - bulk_top + compression)
    disp = extra["displacement"][1]
    force = series["platen_force"][0]
    bal = handler.mass_balance()
    ev_ke = np.asarray(handler.events["kinetic_energy_after"]) - np.asarray(
        handler.events["kinetic_energy_before"])
    return {
        "seed": seed, "size_exponent": size_exponent,
        "packing": "liggghts" if packing is not None else f"settled seed {seed}",
        "n_particles": n0, "bed_top_m": state["bed_top_m"], "bulk_surface_m": bulk_top,
        "top_minus_bulk_m": state["bed_top_m"] - bulk_top,
        "first_contact_travel_m": fc, "broken_during_settling": broken_settling,
        "broken_5mm_from_first_contact": broken_by(from_fc, compression)[0],
        "events_5mm_from_first_contact": broken_by(from_fc, compression)[1],
        "broken_5mm_from_bulk_surface": broken_by(from_bulk, compression)[0],
        "events_5mm_from_bulk_surface": broken_by(from_bulk, compression)[1],
        "broken_vs_compression_from_first_contact_mm": {
            f"{c:.1f}": broken_by(from_fc, c * 1e-3)[0] for c in np.arange(1.0, 5.01, 1.0)},
        "broken_vs_compression_from_bulk_mm": {
            f"{c:.1f}": broken_by(from_bulk, c * 1e-3)[0] for c in np.arange(1.0, 5.01, 1.0)},
        "paper_broken": BULK_TEST.dem_broken_particles,
        "platen_force_at_5mm_from_first_contact_N": float(
            np.interp(compression, disp, force)),
        "platen_force_max_N": float(np.max(force)),
        "force_displacement": {"displacement_mm": (disp[::10] * 1e3).round(4).tolist(),
                               "force_N": force[::10].round(3).tolist()},
        "sieve_before_kg": before, "sieve_after_5mm_first_contact_kg": after_fc,
        "sieve_after_5mm_first_contact_travel_m": at_fc,
        "sieve_after_5mm_bulk_kg": after_bulk, "sieve_after_5mm_bulk_travel_m": at_bulk,
        "fines_mass_kg": handler.fines_mass, "mass_balance_rel_error": bal["relative_error"],
        "n_events_total": handler.n_broken, "dt_final_s": sim.dt,
        "max_event_ke_change_J": float(np.max(np.abs(ev_ke))) if ev_ke.size else 0.0,
        "settle_seconds": settle_seconds, "compress_seconds": compress_seconds,
        "compress_kernel_seconds": sim.kernel_seconds - k0,
        "compress_particle_steps": sim.particle_steps - ps0,
        "final_particles": p.n,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--breaks", type=int, default=200)
    ap.add_argument("--materials", nargs="*", default=list(D_MIN))
    ap.add_argument("--bed-seeds", type=int, nargs="*", default=[])
    ap.add_argument("--liggghts", action="store_true", help="compress the LIGGGHTS packing")
    ap.add_argument("--speed", type=float, default=0.05, help="bed platen speed (m/s)")
    ap.add_argument("--size-exponent", type=float, default=0.0,
                    help="bed strength size effect a(d) = a (d/d_ref)^k (0 = the paper's)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    result = {"single": [], "bed": []}
    for m in args.materials if args.breaks > 0 else []:
        r = single_particle_validation(m, args.breaks)
        result["single"].append(r)
        print(f"{m:16s} n={r['n_breaks']} fragments median {r['fragments_primary_median']:.0f} "
              f"{r['fragments_primary_range']} (Fig 8: {r['fig8_daughters']}); "
              f"sup|DEM-x^c| {r['sup_dem_vs_xc']:.3f} (sampler {r['sup_sampler_vs_xc']:.3f}, "
              f"allowed {r['allowance_vs_xc']:.3f}); sup|DEM-sampler| "
              f"{r['sup_dem_vs_sampler']:.3f} (allowed {r['allowance_two_sample']:.3f}); "
              f"force excess <= {r['break_force_excess_in_steps_max']:.2f} steps "
              f"({r['break_force_excess_rel_max']:.2e} rel); KE rise <= "
              f"{r['ke_rise_max_J']:.2e} J; {r['seconds']:.1f} s", flush=True)
    packings = [(s, None) for s in args.bed_seeds]
    if args.liggghts:
        packings.insert(0, (0, load_packing(LIGGGHTS_PACKING)))
    for seed, pk in packings:
        try:
            r = bed_with_breakage(seed, pk, speed=args.speed, size_exponent=args.size_exponent)
        except Exception as exc:  # noqa: BLE001 - reported, the other beds still run
            print(f"bed seed {seed}: FAILED {exc}", flush=True)
            result["bed"].append({"seed": seed, "failed": str(exc)})
            continue
        result["bed"].append(r)
        print(f"bed {r['packing']} at {args.speed} m/s, k={args.size_exponent}: broken "
              f"{r['broken_5mm_from_first_contact']} at 5 mm from first contact, "
              f"{r['broken_5mm_from_bulk_surface']} at 5 mm below the bulk "
              f"surface (top - bulk {r['top_minus_bulk_m'] * 1e3:.2f} mm); paper 43; events "
              f"{r['n_events_total']}; F(5 mm) {r['platen_force_at_5mm_from_first_contact_N']:.0f}"
              f" N; mass error {r['mass_balance_rel_error']:.1e}; compress "
              f"{r['compress_seconds']:.1f} s", flush=True)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
