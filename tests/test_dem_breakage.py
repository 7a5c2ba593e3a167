"""Break events in the DEM (issue 4): conservation, determinism, break force, fragments.

Mass and momentum are tested on the handler directly (no kernel run), for random strengths,
breakage parameters, d_min and sizes and any number of events, fragments breaking again.
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dem.breakage import BreakageHandler, BreakageModel, contact_energy, crush_until_break
from dem.contact import ContactModel
from dem.errors import EventError
from dem.particles import Particles
from dem.simulation import Simulation
from dem.walls import Cylinder, floor, platen
from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.fatigue import FatigueLaw
from multiscale.comminution.strength import Logistic
from multiscale.materials import get_material

PEPPER = get_material("peppercorn")


def _loose_sim(rng, n, d_lo, d_hi, spin=True):
    """n spheres spread in a cylinder (no overlaps needed: the kernel never runs)."""
    p = Particles(n)
    d = rng.uniform(d_lo, d_hi, n)
    x = np.column_stack([rng.uniform(-0.01, 0.01, n), rng.uniform(-0.01, 0.01, n),
                         rng.uniform(0.005, 0.03, n)])
    v = rng.normal(0.0, 0.3, (n, 3))
    w = rng.normal(0.0, 50.0, (n, 3)) if spin else None
    p.add(x, d / 2, density=1200.0, v=v, omega=w)
    walls = [floor(0.0, "base"), Cylinder(0.02, name="cylinder"), platen(0.04, 0.0, "platen")]
    return Simulation(p, walls, ContactModel(), dt=1e-8)


@settings(max_examples=25, deadline=None)
@given(a=st.floats(5.0, 100.0), b=st.floats(2.0, 8.0), c=st.floats(1.0, 12.0),
       dmax=st.floats(0.3, 0.95), d_min=st.floats(0.1e-3, 1.5e-3),
       d_lo=st.floats(1.0e-3, 4.0e-3), n=st.integers(1, 6), rounds=st.integers(1, 4),
       seed=st.integers(0, 2**31 - 1))
def test_mass_and_momentum_conserved_over_events(a, b, c, dmax, d_min, d_lo, n, rounds, seed):
    rng = np.random.default_rng(seed)
    sim = _loose_sim(rng, n, d_lo, 1.5 * d_lo)
    model = BreakageModel(Logistic(a, b), BreakageFunction(c, dmax), d_min=d_min, seed=seed,
                          release_speed=math.inf)
    h = BreakageHandler(model).attach(sim)
    m0 = h.initial_mass
    initial = dict(zip(sim.particles.id[: n].tolist(), sim.particles.radius[: n].tolist(),
                       strict=True))
    for _ in range(rounds):
        p = sim.particles
        if p.n == 0:
            break
        # every event of a multi-particle call conserves momentum: check call by call
        chosen = rng.choice(p.n, size=min(p.n, 3), replace=False)
        before = h.total_momentum()
        scale = float(np.sum(p.mass[: p.n] * np.linalg.norm(p.v[: p.n], axis=1)))
        h(sim, chosen)
        after = h.total_momentum()
        assert np.all(np.abs(after - before) <= 1e-12 * scale)
        bal = h.mass_balance()
        assert abs(bal["total_mass"] - m0) <= 1e-12 * m0
    # the log's own balance: fines + particles, and each event's fines >= 0
    assert np.all(np.asarray(h.events["fines_mass"]) >= 0)
    assert math.isclose(sum(h.events["fines_mass"]), h.fines_mass, rel_tol=1e-12, abs_tol=0)
    p = sim.particles
    ids = p.id[: p.n].tolist()
    # fragments are never below d_min; an initial particle smaller than d_min (d_lo may be
    # below it) stays as it was until it breaks, when all of it goes to the fines
    fragment = np.array([i not in initial for i in ids], dtype=bool)
    assert np.all(2 * p.radius[: p.n][fragment] >= d_min * (1 - 1e-12))
    assert all(p.radius[q] == initial[i] for q, i in enumerate(ids) if i in initial)
    assert len(set(ids)) == p.n  # ids unique


def test_fragments_inherit_family_generation_and_get_strengths():
    rng = np.random.default_rng(3)
    sim = _loose_sim(rng, 2, 4e-3, 5e-3, spin=False)
    model = BreakageModel(PEPPER.strength(), PEPPER.breakage(), d_min=0.5e-3, seed=1)
    h = BreakageHandler(model).attach(sim)
    p = sim.particles
    pid = int(p.id[0])
    h(sim, [0])
    frag = p.generation[: p.n] == 1
    assert frag.sum() == h.events["n_fragments"][0] >= 2
    assert np.all(p.family[: p.n][frag] == pid)  # new family = parent id
    assert np.all(np.isfinite(p.strength[: p.n][frag]))  # secondary breakage on
    # a fragment still overlapping its siblings breaks: its children join the same family
    j = int(np.flatnonzero(frag)[0])
    h(sim, [j])
    assert np.all(p.family[: p.n][p.generation[: p.n] == 2] == pid)
    off = BreakageHandler(dataclasses.replace(model, secondary=False)).attach(sim)
    off(sim, [int(np.flatnonzero(p.generation[: p.n] == 0)[0])])
    assert np.all(np.isinf(p.strength[: p.n][p.generation[: p.n] == 1][-2:]))


def test_fragments_inside_parent_and_release_energy_bounded():
    rng = np.random.default_rng(5)
    sim = _loose_sim(rng, 1, 4.3e-3, 4.3e-3, spin=False)
    p = sim.particles
    r = float(p.radius[0])
    p.x[0] = (0.0, 0.0, r - 20e-6)  # pressed 20 um into the base
    model = BreakageModel(PEPPER.strength(), BreakageFunction(3.0, 0.6), d_min=0.3e-3, seed=2,
                          release_speed=0.2)
    h = BreakageHandler(model).attach(sim)
    centre = p.x[0].copy()
    before = contact_energy(sim, [0])
    h(sim, [0])
    n = p.n
    assert np.all(np.linalg.norm(p.x[:n] - centre, axis=1) + p.radius[:n] <= r * (1 + 1e-12))
    # each fragment's contact energy is at most 1/2 m release_speed^2 (module docstring)
    for i in range(n):
        assert contact_energy(sim, [i]) <= 0.5 * p.mass[i] * 0.2**2 * (1 + 1e-9)
    assert h.events["elastic_energy_after"][0] <= 0.5 * h.initial_mass * 0.2**2 * (1 + 1e-9)
    assert before > 0
    assert h.events["kinetic_energy_after"][0] == pytest.approx(
        h.events["kinetic_energy_before"][0], rel=1e-9)


def test_dt_reduced_for_small_fragments():
    rng = np.random.default_rng(1)
    sim = _loose_sim(rng, 1, 4e-3, 4e-3, spin=False)
    sim.set_dt(3.0e-6)
    model = BreakageModel(PEPPER.strength(), BreakageFunction(2.0, 0.6), d_min=0.2e-3, seed=0)
    h = BreakageHandler(model).attach(sim)
    h(sim, [0])
    assert h.dt_changes and sim.dt < 3.0e-6
    from dem.material import rayleigh_time

    t_r = rayleigh_time(float(sim.particles.view("radius").min()), sim.contact.particle)
    assert sim.dt <= model.max_rayleigh_fraction * t_r


def _crush(material, seed, d_min, criterion="max", **kw):
    mat = get_material(material)
    model = BreakageModel(mat.strength(), mat.breakage(), d_min=d_min, seed=seed,
                          criterion=criterion)
    return crush_until_break(model, float(np.mean(mat.size_range)),
                             ContactModel(particle=mat.elastic()), **kw)


@pytest.mark.parametrize("criterion", ["max", "mean"])
def test_single_particle_breaks_at_its_strength(criterion):
    """Break force >= strength and exceeds it by at most one step's Hertz force increment
    (dF = 3/2 F/s * v dt at the break displacement s), plus the particle's weight."""
    for seed in range(4):
        info = _crush("peppercorn", seed, 1e-3, criterion)
        assert info["broken"]
        s, f = info["strength"], info["break_force"]
        sim = info["sim"]
        step = 1.5 * s / info["break_displacement"] * 0.05 * info["dt_at_break"]
        weight = info["handler"].initial_mass * 9.81
        assert s <= f <= s + step + weight
        # the platen feels it: one contact of two, the other the base
        assert info["platen_force_at_break"] == pytest.approx(f, abs=step + 2 * weight)
        assert sim.time <= info["break_time"] + 5.1e-5


def test_break_log_is_bit_identical_for_a_seed():
    a = _crush("cane_sugar", 11, 2e-4, after=2e-4)["handler"].event_log()
    b = _crush("cane_sugar", 11, 2e-4, after=2e-4)["handler"].event_log()
    c = _crush("cane_sugar", 12, 2e-4, after=2e-4)["handler"].event_log()
    assert a.sizes["event"] >= 1
    for name in a.data_vars:
        assert np.array_equal(a[name].values, b[name].values), name
    assert not np.array_equal(a.fragment_diameters.values, c.fragment_diameters.values)


def _pooled_cdf(parents, dmax_ratio, points):
    """Mass-weighted pooled CDF of x = d / (dmax_ratio d_p) at ``points``; fines at x = 0."""
    masses, xs = [], []
    for d_p, frags, fines in parents:
        masses += list((np.asarray(frags) / d_p) ** 3) + [fines / d_p**3]
        xs += list(np.asarray(frags) / (dmax_ratio * d_p)) + [0.0]
    masses, xs = np.asarray(masses), np.asarray(xs)
    return np.array([masses[xs <= g].sum() for g in points]) / masses.sum()


def _fig9(material, n_runs):
    """DEM and sampler pooled CDFs for the same ``n_runs`` parents (sizes over Table 2)."""
    mat = get_material(material)
    bf = mat.breakage()
    d_min = 1e-3 if material == "peppercorn" else 2e-4
    rng_d, rng_ref = np.random.default_rng(7), np.random.default_rng(99)
    dem_parents, ref_parents = [], []
    for seed in range(n_runs):
        d_p = float(rng_d.uniform(*mat.size_range))
        model = BreakageModel(mat.strength(), bf, d_min=d_min, seed=seed)
        info = crush_until_break(model, d_p, ContactModel(particle=mat.elastic()), after=1e-4)
        assert info["broken"]
        fines_v = info["fines_mass"] / info["handler"].initial_mass * d_p**3
        dem_parents.append((d_p, info["diameters"], fines_v))
        f, v = bf.fragments(rng_ref, d_p, d_min)
        ref_parents.append((d_p, f, v / (math.pi / 6)))
    jumps = np.concatenate([f / (bf.dmax_ratio * d) for d, f, _ in dem_parents + ref_parents])
    pts = np.unique(np.clip(np.concatenate([np.linspace(0, 1, 501), jumps, jumps - 1e-12]),
                            0, 1))
    return (bf, pts, _pooled_cdf(dem_parents, bf.dmax_ratio, pts),
            _pooled_cdf(ref_parents, bf.dmax_ratio, pts))


def _check_fig9(material, n_runs):
    """The DEM's pooled fragment mass distribution equals the sampler's for the same parents
    within a two-sample Kolmogorov allowance 1.36 sqrt(2/n) (the DEM does not distort the
    sampler), and lies within the sampler's documented accuracy 0.2 dmax_ratio^3 (+ 1.36 /
    sqrt(n)) of x^c (Fig 9)."""
    bf, pts, dem_cdf, ref_cdf = _fig9(material, n_runs)
    assert np.max(np.abs(dem_cdf - ref_cdf)) <= 1.36 * math.sqrt(2.0 / n_runs)
    assert np.max(np.abs(dem_cdf - pts**bf.c)) <= 0.2 * bf.dmax_ratio**3 + 1.36 / math.sqrt(
        n_runs)


@pytest.mark.parametrize("material", ["peppercorn", "cane_sugar", "cake_decoration"])
def test_single_particle_fragments_follow_the_sampler_small(material):
    """Fig 9, 25 breaks per material (the 200-break version is marked slow)."""
    _check_fig9(material, 25)


@pytest.mark.slow
@pytest.mark.parametrize("material", ["peppercorn", "cane_sugar", "cake_decoration"])
def test_single_particle_fragments_follow_the_sampler_200(material):
    """Fig 9 with 200 breaks per material (studies/dem_breakage_validation.py reports it)."""
    _check_fig9(material, 200)


def test_fatigue_breaks_a_particle_loaded_below_its_strength():
    """A sphere held at a fixed platen below its strength breaks only with fatigue on."""
    mat = PEPPER
    contact = ContactModel(particle=mat.elastic())
    results = []
    for fatigue in (None, FatigueLaw(gamma=2.0, alpha=0.2)):
        d = 4.3e-3
        p = Particles(16)
        p.add([[0.0, 0.0, d / 2 - 5e-6]], d / 2, density=mat.density)
        sim = Simulation(p, [floor(0.0, "base"), platen(d - 10e-6, 0.0, "platen")], contact,
                         dt=2e-6, box=np.array([[-d, -d, -d], [d, d, 2 * d]]))
        model = BreakageModel(Logistic(1.0e6, 3.57), mat.breakage(), fatigue=fatigue,
                              fatigue_interval=2e-5, seed=0)
        h = BreakageHandler(model).attach(sim)
        sim.run(2e-5)
        f = float(p.max_normal_force[0])
        p.strength[0] = 1.5 * f  # force at 2/3 of the strength
        sim.run(2e-3)
        results.append(h.n_broken)
    assert results[0] == 0 and results[1] >= 1


def test_failing_handler_stops_the_run():
    class Broken:
        def fragments(self, rng, parent_diameter, d_min):
            raise RuntimeError("sampler failed")

    model = BreakageModel(Logistic(5.0, 3.0), Broken(), seed=0)
    with pytest.raises(EventError, match="sampler failed"):
        crush_until_break(model, 4.3e-3)
