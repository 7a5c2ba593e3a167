"""Break events in a bed: the LIGGGHTS 300-sphere packing compressed with (weakened)
peppercorn strengths - mass balance, containment, no exploding fragments, determinism."""

from pathlib import Path

import numpy as np
import pytest

from dem.breakage import BreakageHandler, BreakageModel
from dem.contact import ContactModel
from dem.particles import Particles
from dem.scenarios import _bed_simulation, _compress, load_packing
from multiscale.comminution.strength import Logistic
from multiscale.materials import get_material
from multiscale.sieves import sieve_analysis

DATA = Path(__file__).parent / "data" / "liggghts"
RADIUS = 0.020


def _run(seed=3, compression=4.0e-3):
    pk = load_packing(DATA / "settled_bed_seed49979687.csv")
    mat = get_material("peppercorn")
    p = Particles(4 * pk["radius"].size)
    p.add(pk["x"], pk["radius"], mass=pk["mass"], v=pk["v"])
    height = float(np.max(pk["x"][:, 2] + pk["radius"])) + 2.2e-3
    sim = _bed_simulation(p, RADIUS, height, ContactModel(particle=mat.elastic()), 2e-6, False,
                          None)
    # a weaker strength (a = 15 N instead of 56 N) so that a short compression breaks many
    model = BreakageModel(Logistic(15.0, mat.logistic_b), mat.breakage(), d_min=1e-3,
                          seed=seed)
    h = BreakageHandler(model).attach(sim)
    m_before = (2 * p.radius[: p.n].copy(), p.mass[: p.n].copy())
    series, _extra, _attrs = _compress(sim, RADIUS, compression, 0.05, 2e-4, 0.0, 1e-4, False,
                                       None)
    return sim, h, m_before, series


@pytest.fixture(scope="module")
def runs():
    return _run(), _run()


def test_bed_breakage_conserves_mass_and_contains_fragments(runs):
    sim, h, (d0, m0), series = runs[0]
    p = sim.particles
    n = p.n
    assert h.n_broken >= 10
    assert np.any(np.asarray(h.events["parent_generation"]) == 0)
    bal = h.mass_balance()
    assert abs(bal["relative_error"]) <= 1e-12
    assert bal["initial_mass"] == pytest.approx(float(m0.sum()), rel=1e-15)
    x, r = p.x[:n], p.radius[:n]
    assert np.all(np.hypot(x[:, 0], x[:, 1]) + r < RADIUS + 0.1 * r)  # inside the cylinder
    assert np.all(x[:, 2] - r > -0.1 * r)  # above the base
    assert np.all(x[:, 2] + r < sim.wall_position("platen")[2] + 0.1 * r)  # below the platen
    # no energy from nowhere: kinetic energy never exceeds the work the platen has done
    # (plus the initial kinetic energy). When a load-bearing particle breaks, its neighbours
    # spring into the gap with the strain energy of their other contacts (~1 mJ), so speeds of
    # order 1 m/s are physical; fragments themselves start with at most 0.5 m/s (release bound)
    disp = series["platen_displacement"][0]
    force = series["platen_force"][0]
    work = np.concatenate([[0.0], np.cumsum(0.5 * (force[1:] + force[:-1]) * np.diff(disp))])
    ke = series["kinetic_energy"][0]
    assert np.all(ke <= ke[0] + work + 1e-9)
    assert float(np.max(np.linalg.norm(p.v[:n], axis=1))) < 5.0
    release = 0.5 * np.asarray(h.events["parent_mass"]) * h.model.release_speed**2
    assert np.all(np.asarray(h.events["elastic_energy_after"]) <= release * (1 + 1e-9))
    # sieve analysis: the same mass before and after, fines in the pan
    before = sieve_analysis(d0, m0)
    after = sieve_analysis(2 * r, p.mass[:n], fines_mass=h.fines_mass)
    assert float(after.mass_retained.sum()) == pytest.approx(
        float(before.mass_retained.sum()), rel=1e-12)
    assert float(after.mass_retained.values[-1]) >= h.fines_mass
    # kinetic energy: an event changes it only through the parent's spin,
    # 1/2 w (I_fragments - I_parent) w, I_fragments <= m_p R^2 = 2.5 I_parent
    ke_b = np.asarray(h.events["kinetic_energy_before"])
    ke_a = np.asarray(h.events["kinetic_energy_after"])
    assert np.all(np.abs(ke_a - ke_b) <= 1.5 * np.asarray(h.events["parent_kinetic_energy"]))
    assert np.any(ke_a != ke_b)


def test_bed_breakage_is_deterministic(runs):
    (sim_a, a, _, sa), (sim_b, b, _, sb) = runs
    la, lb = a.event_log(), b.event_log()
    assert la.sizes["event"] == lb.sizes["event"] > 0
    for name in la.data_vars:
        assert np.array_equal(la[name].values, lb[name].values), name
    np.testing.assert_array_equal(sa["platen_force"][0], sb["platen_force"][0])
    np.testing.assert_array_equal(sim_a.particles.view("x"), sim_b.particles.view("x"))
