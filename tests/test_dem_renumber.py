"""Renumbering particles (dem.simulation.Simulation.renumber, sort_particles): the same physics
under another numbering - state, pair shear histories and wall histories follow the
particles, and a run continued after renumbering stays on the run that was not renumbered to
rounding; the order of the cells; bad orders refused."""

from pathlib import Path

import numpy as np
import pytest

from dem import kernel as K
from dem.contact import ContactModel
from dem.errors import DemInputError
from dem.events import BREAK
from dem.grid import cell_order
from dem.particles import Particles
from dem.scenarios import load_packing
from dem.simulation import Simulation
from dem.walls import Plane, floor, platen

PACKING = Path(__file__).parent / "data" / "liggghts" / "settled_bed_seed49979687.csv"


def _pressed_bed() -> Simulation:
    """The settled 300-sphere LIGGGHTS packing in a walled box, a platen pressing in at
    0.5 m/s (sheared contacts with shear histories, wall contacts), rolling friction on."""
    pk = load_packing(PACKING)
    p = Particles(len(pk["radius"]))
    p.add(pk["x"], pk["radius"], mass=pk["mass"])
    top = float(np.max(pk["x"][:, 2] + pk["radius"]))
    walls = [floor(0.0, "base"), platen(top - 2e-4, 0.5),
             Plane((-0.026, 0, 0), (1, 0, 0), name="x0"), Plane((0.026, 0, 0), (-1, 0, 0),
                                                             name="x1")]
    return Simulation(p, walls, ContactModel(rolling_friction=0.05), dt=2e-6,
                      speed_limit=50.0, threads=1)


def _histories_by_id(sim) -> dict:
    """Pair shear histories keyed by (smaller id, larger id), oriented from the smaller id."""
    ids = sim.particles.view("id")
    out = {}
    for k in range(int(sim.iparams[K.I_NPAIRS])):
        a, b = ids[sim.pair_i[k]], ids[sim.pair_j[k]]
        h = sim.pair_h[k].copy()
        out[(a, b) if a < b else (b, a)] = h if a < b else -h
    return out


def _by_id(sim, name):
    p = sim.particles
    return p.view(name)[np.argsort(p.view("id"))]


@pytest.fixture(scope="module")
def pressed():
    """Two copies of the bed run 400 steps alike: one to renumber, one as it is."""
    a, b = _pressed_bed(), _pressed_bed()
    for sim in (a, b):
        sim.run(400 * sim.dt, progress=False)
    assert np.array_equal(a.particles.view("x"), b.particles.view("x"))
    return a, b


def test_renumbering_carries_state_and_histories_and_keeps_the_run(pressed):
    a, b = pressed
    h_before = _histories_by_id(a)
    assert sum(np.any(h != 0) for h in h_before.values()) > 50  # sheared contacts
    wall_h = a.wall_history()[:, : a.n].copy()
    assert np.any(wall_h != 0)
    order = np.random.default_rng(3).permutation(a.n)
    new_index = a.renumber(order)
    assert np.array_equal(new_index[order], np.arange(a.n))
    for name in ("x", "v", "omega", "f", "torque", "radius", "mass", "strength"):
        assert np.array_equal(_by_id(a, name), _by_id(b, name)), name
    assert np.array_equal(a.wall_history()[:, : a.n], wall_h[:, order])
    h_after = _histories_by_id(a)
    assert h_after.keys() == h_before.keys()
    assert all(np.array_equal(h_after[key], h_before[key]) for key in h_before)
    for sim in (a, b):
        sim.run(sim.time + 300 * sim.dt, progress=False)
    # the same run but for the order of the force sums: rounding grown over 300 steps of
    # a pressed bed (measured 2e-18 m and 6e-12 rad/s); histories not negated where a pair
    # flips move spheres by 9e-6 m and spins by 17 rad/s in that time, histories dropped
    # by 2e-5 m and 29 rad/s
    np.testing.assert_allclose(_by_id(a, "x"), _by_id(b, "x"), rtol=0, atol=1e-13)
    np.testing.assert_allclose(_by_id(a, "omega"), _by_id(b, "omega"), rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.wall_force_on("platen"), b.wall_force_on("platen"),
                               rtol=1e-9)


def test_sort_particles_puts_them_in_rows_of_cells(pressed):
    a, _ = pressed
    ids = set(a.particles.view("id").tolist())
    a.sort_particles()
    x = a.particles.view("x")
    order = cell_order(x, a.box, float(a.fparams[K.F_CELL]))
    assert np.array_equal(order, np.arange(a.n))  # already in that order: sorted
    assert set(a.particles.view("id").tolist()) == ids
    # the keys never decrease along the arrays: cell along the longest extent, cell along
    # the shortest, coordinate along the middle one
    cell = float(a.fparams[K.F_CELL])
    n_cells = np.maximum(((a.box[1] - a.box[0]) / cell).astype(int), 1)
    ijk = np.floor((x - a.box[0]) / ((a.box[1] - a.box[0]) / n_cells)).astype(int)
    a0, a1, a2 = np.argsort(-(x.max(axis=0) - x.min(axis=0)), kind="stable")
    keys = np.stack([ijk[:, a0], ijk[:, a2], x[:, a1]], axis=1)
    assert all(tuple(keys[k]) <= tuple(keys[k + 1]) for k in range(a.n - 1))
    a.run(a.time + 20 * a.dt, progress=False)  # the rebuilt list runs


def test_bad_orders_and_a_pending_break_are_refused():
    sim = _pressed_bed()
    with pytest.raises(DemInputError, match="permutation of the 300"):
        sim.renumber(np.zeros(sim.n, dtype=int))
    with pytest.raises(DemInputError, match="permutation"):
        sim.renumber(np.arange(sim.n - 1))
    sim.scheduler.schedule(sim.time, lambda event: None, BREAK, "break")
    with pytest.raises(DemInputError, match="break event is pending"):
        sim.renumber(np.arange(sim.n)[::-1])


def test_a_bed_sorted_at_insertion_and_after_settling_resumes_bit_identically(tmp_path,
                                                                             monkeypatch):
    """bed() renumbers large beds (dem.scenarios.SORT_FROM spheres or more) after insertion
    and after settling; a small one made to do so, with breakage, resumed from its
    'settled' checkpoint and from one in settling, is the uninterrupted run bit for bit."""
    from test_checkpoint import INTERVAL, assert_same_run, run_bed

    import dem.scenarios as scenarios
    from dem.checkpoint import Checkpointer, checkpoint_files, load_checkpoint

    calls = []
    sort = Simulation.sort_particles
    monkeypatch.setattr(Simulation, "sort_particles",
                        lambda sim: calls.append(sim.time) or sort(sim))
    assert scenarios.SORT_FROM > 300  # the study's default bed keeps its numbering and bits
    monkeypatch.setattr(scenarios, "SORT_FROM", 1)
    reference = run_bed(Checkpointer(tmp_path / "ref", interval=INTERVAL, keep=1000))
    assert len(calls) == 2 and calls[0] == 0.0 < calls[1]
    saved = [load_checkpoint(f) for f in checkpoint_files(tmp_path / "ref")]
    for phase in ("settling", "settled"):
        start = [c for c in saved if c.phase == phase][-1]
        resumed = run_bed(Checkpointer(tmp_path / phase, interval=INTERVAL), resume=start)
        assert_same_run(reference, resumed)
