"""Simulation behaviour: energy conservation, refused/aborted runs, break status, sibling rule,
particle insertion/removal with histories, events."""

import math

import numpy as np
import pytest

from dem import kernel as K
from dem.contact import ContactModel
from dem.errors import EscapeError, EventError, InstabilityError, TimeStepError
from dem.events import CONTROL, OUTPUT, STOP, Scheduler
from dem.particles import Particles
from dem.simulation import Simulation
from dem.walls import Cylinder, Plane, floor, platen

ELASTIC = ContactModel(restitution_pp=1.0, restitution_pw=1.0, friction_pp=0.0, friction_pw=0.0)


def _box_walls(h):
    return [Plane((-h, 0, 0), (1, 0, 0), name="x0"), Plane((h, 0, 0), (-1, 0, 0), name="x1"),
            Plane((0, -h, 0), (0, 1, 0), name="y0"), Plane((0, h, 0), (0, -1, 0), name="y1"),
            Plane((0, 0, -h), (0, 0, 1), name="z0"), Plane((0, 0, h), (0, 0, -1), name="z1")]


def _total_energy(sim):
    p = sim.particles
    n = p.n
    x, r = p.x[:n], p.radius[:n]
    energy = p.kinetic_energy()
    c = sim.consts
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    iu = np.triu_indices(n, 1)
    delta = (r[:, None] + r[None] - d)[iu]
    rs = (r[:, None] * r[None] / (r[:, None] + r[None]))[iu]
    on = delta > 0
    energy += np.sum(0.4 * 4 / 3 * c[0, 0] * np.sqrt(rs[on]) * delta[on] ** 2.5)
    for k in range(sim.wall_kind.size):
        g = sim.wall_geom[k]
        dl = r - (x - g[0:3]) @ g[3:6]
        on = dl > 0
        energy += np.sum(0.4 * 4 / 3 * c[1, 0] * np.sqrt(r[on]) * dl[on] ** 2.5)
    return energy


def test_energy_conserved_in_closed_box():
    rng = np.random.default_rng(1)
    n, h, r = 30, 0.012, 2e-3
    p = Particles(n)
    # non-overlapping start on a jittered lattice
    g = np.stack(np.meshgrid(*[np.linspace(-h + 2 * r, h - 2 * r, 4)] * 3, indexing="ij"),
                 -1).reshape(-1, 3)[:n]
    p.add(g, r, density=1200.0, v=rng.normal(0, 1.0, (n, 3)), omega=rng.normal(0, 50, (n, 3)))
    sim = Simulation(p, _box_walls(h), ELASTIC, dt=1e-6, gravity=(0, 0, 0))
    e0 = _total_energy(sim)
    energies = []
    sim.add_output(1e-2, callback=lambda s: energies.append(_total_energy(s)))
    sim.run(0.1)  # 1e5 steps
    assert sim.iparams[K.I_STEP] == 100000
    assert np.max(np.abs(np.array(energies) / e0 - 1)) < 0.01


def test_too_large_time_step_is_refused():
    p = Particles(1)
    p.add([[0, 0, 1e-3]], 1e-3, density=1200.0)
    with pytest.raises(TimeStepError, match="Rayleigh"):
        Simulation(p, [floor()], dt=1e-5)


def test_energy_blow_up_aborts():
    p = Particles(1)
    p.add([[0, 0, 0.01]], 1e-3, density=1200.0, v=[[0, 0, 50.0]])
    sim = Simulation(p, [floor()], dt=1e-7, speed_limit=20.0)
    with pytest.raises(InstabilityError, match="blow-up"):
        sim.run(1e-5)


def test_excessive_overlap_aborts():
    p = Particles(2)
    p.add([[0, 0, 0], [1.0e-3, 0, 0]], 1e-3, density=1200.0)
    sim = Simulation(p, [], dt=1e-7, gravity=(0, 0, 0))
    with pytest.raises(InstabilityError, match="overlap"):
        sim.run(1e-5)


def test_escaped_particle_aborts():
    p = Particles(1)
    p.add([[0, 0, 0]], 1e-3, density=1200.0, v=[[5.0, 0, 0]])
    sim = Simulation(p, [], dt=1e-7, box=[[-0.01, -0.01, -0.01], [0.01, 0.01, 0.01]])
    with pytest.raises(EscapeError):
        sim.run(0.01)


@pytest.mark.parametrize("criterion", ["max", "mean"])
def test_break_status_reports_the_particle(criterion):
    d = 4e-3
    p = Particles(2)
    p.add([[0, 0, d / 2], [0.01, 0, d / 2]], d / 2, density=1200.0, strength=[10.0, math.inf])
    sim = Simulation(p, [floor(0.0, "base"), platen(d + 1e-5, 0.05)], dt=2e-6,
                     break_criterion=criterion)
    seen = []

    def handler(s, idx):
        seen.append((s.time, idx.copy(), s.particles.max_normal_force[0]))
        s.stop()

    sim.break_handler = handler
    sim.run(0.05)
    assert len(seen) == 1
    t, idx, fmax = seen[0]
    assert list(idx) == [0]
    assert fmax >= 10.0  # max (and, with two equal contacts, mean) force reached strength
    assert fmax < 11.0  # ... in the step it was first reached


def test_missing_break_handler_is_an_error():
    d = 4e-3
    p = Particles(1)
    p.add([[0, 0, d / 2]], d / 2, density=1200.0, strength=1.0)
    sim = Simulation(p, [floor(0.0, "base"), platen(d + 1e-5, 0.05)], dt=2e-6,
                     break_criterion="max")
    with pytest.raises(EventError, match="break_handler"):
        sim.run(0.01)


def test_siblings_ignore_each_other_until_separated():
    r = 1e-3
    p = Particles(3)
    # two overlapping siblings drifting apart, and a non-sibling overlapping the first one
    p.add([[0, 0, 0], [1.5 * r, 0, 0]], r, density=1200.0, v=[[-0.1, 0, 0], [0.1, 0, 0]],
          family=[7, 7])
    p.add([[0, 1.99 * r, 0]], r, density=1200.0)
    sim = Simulation(p, [], dt=1e-7, gravity=(0, 0, 0))
    sim.run(1e-6)
    assert p.family[0] == 7 and p.family[1] == 7
    assert p.v[1, 0] == 0.1  # no force from the sibling
    assert p.v[2, 1] > 0  # the non-sibling is pushed
    sim.run(0.005)  # the siblings separate
    assert p.family[0] == -1 and p.family[1] == -1
    assert sim.iparams[K.I_NFAMILY] == 0


def _resting_layer():
    rng = np.random.default_rng(3)
    p = Particles(8)
    r = 1e-3
    x = np.array([[i * 1.999 * r, 0, r - 1.6e-8] for i in range(7)])
    p.add(x, r, density=1200.0, v=rng.normal(0, 1e-2, x.shape) * [1, 1, 0])
    sim = Simulation(p, [floor(0.0, "base"), Cylinder(0.02)], dt=1e-6)
    sim.run(1e-3)
    return sim


def _history_by_id(sim):
    npairs = int(sim.iparams[K.I_NPAIRS])
    ids = sim.particles.id
    return {(int(ids[i]), int(ids[j])): sim.pair_h[k].copy()
            for k, (i, j) in enumerate(zip(sim.pair_i[:npairs], sim.pair_j[:npairs],
                                           strict=True))}


def test_remove_and_add_keep_histories_and_ids():
    sim = _resting_layer()
    npairs = int(sim.iparams[K.I_NPAIRS])
    assert npairs >= 6
    sim.pair_h[:npairs] = np.random.default_rng(0).normal(size=(npairs, 3))  # tag each pair
    before = _history_by_id(sim)
    ids_before = set(sim.particles.view("id").tolist())
    removed_id = int(sim.particles.id[1])
    new_index = sim.remove_particles([1])
    assert new_index[1] == -1 and sim.n == 6
    after = _history_by_id(sim)
    for key, h in after.items():
        assert removed_id not in key
        np.testing.assert_array_equal(h, before[key])
    idx = sim.add_particles([[0.0, 0.0, 0.01]], 1e-3, density=1200.0, family=[0])
    new_id = int(sim.particles.id[idx[0]])
    assert new_id not in ids_before and new_id == max(ids_before) + 1
    sim.run(sim.time + 1e-3)  # carries on: rebuild keeps the surviving histories
    assert sim.n == 7


def test_scheduler_order_and_failures():
    s = Scheduler()
    log = []
    s.schedule(1.0, lambda ev: log.append("stop"), STOP)
    s.schedule(1.0, lambda ev: log.append("out"), OUTPUT)
    s.schedule(1.0, lambda ev: log.append("ctl-a"), CONTROL)
    s.schedule(1.0, lambda ev: log.append("ctl-b"), CONTROL)
    s.schedule(0.5, lambda ev: log.append("early"), STOP)
    assert s.peek() == 0.5
    s.run(until=2.0)
    assert log == ["early", "ctl-a", "ctl-b", "out", "stop"]
    s.schedule(3.0, lambda ev: 1 / 0, name="bad")
    with pytest.raises(EventError, match="bad") as info:
        s.step()
    assert isinstance(info.value.__cause__, ZeroDivisionError)
    with pytest.raises(EventError):
        s.schedule(1.0, lambda ev: None)  # in the past
