"""Near-wall lists (:func:`dem.forces._near_walls`) never miss a wall contact: a platen driven
at the speed limit of the lists, particles that drift along walls, and a wall moved between
kernel calls all touch on the very step the geometry says they do."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dem.particles import Particles
from dem.simulation import Simulation
from dem.walls import Cylinder, Plane, floor, platen

R = 1e-3
BOX = [[-0.02, -0.02, -0.02], [0.02, 0.02, 0.02]]


def _sim(x, v, walls, skin, dt=1e-6):
    p = Particles(8)
    p.add(np.asarray(x, dtype=float), R, density=1200.0, v=np.asarray(v, dtype=float))
    return Simulation(p, walls, dt=dt, gravity=(0, 0, 0), skin=skin, box=BOX, speed_limit=50.0)


def _overlaps(sim):
    """Geometric overlap of every particle with every wall, (n, W)."""
    x = sim.particles.view("x")
    out = np.empty((sim.n, len(sim.walls)))
    for k, w in enumerate(sim.walls):
        if isinstance(w, Plane):
            g = sim.wall_geom[k]
            out[:, k] = R - (x - g[0:3]) @ g[3:6]
        else:
            out[:, k] = np.hypot(x[:, 0] - w.center[0], x[:, 1] - w.center[1]) + R - w.radius
    return out


@settings(max_examples=20, deadline=None)
@given(mover=st.sampled_from(["platen", "spheres"]), speed=st.floats(2.0, 20.0),
       skin_frac=st.floats(0.02, 0.5), gap=st.floats(0.0, 2.0), drift=st.floats(-3.0, 3.0))
def test_every_wall_contact_is_felt_on_the_step_it_starts(mover, speed, skin_frac, gap, drift):
    """Either a platen approaching a sphere at rest (only the walls' motion rebuilds the lists)
    or spheres on the floor moving towards a side plane and a cylinder (only theirs).

    Stopped after every step (each kernel call builds the lists afresh), each wall's force is
    non-zero exactly when a sphere overlaps it; run in one kernel call (the lists kept and
    rebuilt inside it) the run ends with the same bits.
    """
    skin = skin_frac * 2 * R
    platen_speed, sphere_speed = (speed, 0.0) if mover == "platen" else (0.0, speed)
    until = (gap * skin + 0.2 * R) / (0.7 * speed) + 2e-6
    runs = []
    for stepwise in (True, False):
        walls = [floor(0.0, "base"), platen(6 * R + gap * skin, platen_speed),
                 Plane((0.006, 0, 0), (-1, 0, 0), name="side"), Cylinder(0.0095, name="drum")]
        sim = _sim([[0.0, 0.0, 5 * R], [0.006 - R - gap * skin, 0.0, R],
                    [0.0, 0.0095 - R - gap * skin, R]],
                   [[0.0, 0.0, 0.0], [sphere_speed * (1 + drift * 0.1), 0.0, 0.0],
                    [0.0, sphere_speed * (1 - drift * 0.1), 0.0]], walls, skin)
        touched = np.zeros(len(walls), dtype=bool)

        def check(s, touched=touched):
            force = np.linalg.norm(s.wall_force, axis=1) > 0
            np.testing.assert_array_equal(force, (_overlaps(s) > 0).any(axis=0))
            touched[:] |= force

        if stepwise:
            sim.add_output(sim.dt, callback=check)
        sim.run(until, progress=False)
        if stepwise:
            assert touched[1] == (mover == "platen")
            assert touched[2:].all() == (mover == "spheres")
        runs.append([sim.particles.view(name).copy() for name in ("x", "v", "omega")])
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_wall_moved_between_calls_is_felt():
    sim = _sim([[0.0, 0.0, R]], [[0.0, 0.0, 0.0]], [floor(-0.01, "base"),
                                                   platen(0.01, 0.0)], skin=1e-4)
    sim.run(1e-6, progress=False)
    assert not np.any(sim.wall_force)
    sim.set_wall("platen", point=(0.0, 0.0, 2 * R - 1e-6))
    sim.run(sim.time + sim.dt, progress=False)
    assert sim.wall_force_on("platen")[2] > 0.0
