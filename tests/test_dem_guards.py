"""Numerical guards: NaN/Inf, runaway kinetic energy, an overlap beyond the bound and a
particle leaving the domain each stop the run with an error naming the time, the particle,
what happened and the last valid checkpoint - never a silent continuation."""

import math

import numpy as np
import pytest

from dem.checkpoint import Checkpointer, load_checkpoint
from dem.errors import EscapeError, InstabilityError
from dem.particles import Particles
from dem.simulation import Simulation
from dem.walls import floor

BOX = [[-0.01, -0.01, -0.01], [0.01, 0.01, 0.01]]


def _sim(x, v, radius=1e-3, walls=None, **kw):
    p = Particles(4)
    p.add(np.asarray(x, dtype=float), radius, density=1200.0, v=np.asarray(v, dtype=float))
    return Simulation(p, walls if walls is not None else [], dt=1e-7, gravity=(0, 0, 0),
                      box=BOX, **kw)


def _with_checkpoint(sim, tmp_path):
    ck = Checkpointer(tmp_path).bind(sim, None, {"phase": "test"})
    sim.run(1e-6)  # some valid steps first
    return ck.save("test")


CASES = {
    # name: (positions, velocities, extra Simulation arguments, error, words, particle index)
    "nan": ([[0, 0, 0], [0.005, 0, 0]], [[0, 0, 0], [math.nan, 0, 0]], {},
            InstabilityError, "non-finite state", 1),
    "inf": ([[0, 0, 0], [0.005, 0, 0]], [[0, 0, 0], [0, math.inf, 0]], {},
            InstabilityError, "non-finite state", 1),
    "speed": ([[0, 0, 0], [0.005, 0, 0]], [[0, 0, 0], [0, 0, 90.0]], {"speed_limit": 50.0},
              InstabilityError, "runaway kinetic energy", 1),
    "energy": ([[0, 0, 0], [0.005, 0, 0]], [[0, 0, 0], [0, 0, 5.0]],
               {"kinetic_energy_limit": 1e-6}, InstabilityError, "runaway kinetic energy", 1),
    "overlap": ([[0, 0, 0], [0.4e-3, 0, 0]], [[0, 0, 0], [0, 0, 0]], {},
                InstabilityError, "overlap beyond the bound", 0),
    "escape": ([[0, 0, 0], [0.0085, 0, 0]], [[0, 0, 0], [20.0, 0, 0]], {},
               EscapeError, "left the domain", 1),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_guard_names_time_particle_fault_and_no_checkpoint(case):
    x, v, kw, error, words, index = CASES[case]
    sim = _sim(x, v, **kw)
    with pytest.raises(error) as info:
        sim.run(1e-3)
    msg = str(info.value)
    assert words in msg
    assert f"particle index {index} " in msg
    assert "t = " in msg
    assert "no checkpoint has been written" in msg


@pytest.mark.parametrize("case", ["nan", "speed", "escape"])
def test_guard_names_the_last_valid_checkpoint(case, tmp_path):
    x, v, kw, error, words, _ = CASES[case]
    v = np.asarray(v, dtype=float)
    bad_velocity = v[1].copy()
    v[1] = 0.0
    sim = _sim(x, v, **kw)
    path = _with_checkpoint(sim, tmp_path)
    sim.particles.v[1] = bad_velocity  # the fault appears after the checkpoint
    with pytest.raises(error) as info:
        sim.run(1e-3)
    assert words in str(info.value)
    assert f"last valid checkpoint: {path}" in str(info.value)
    saved = load_checkpoint(path)  # and that checkpoint is indeed valid (finite state)
    assert np.all(np.isfinite(saved.ds["p_float"].values[:2, :6]))  # x, v of the particles


def test_nan_position_is_not_mistaken_for_a_finite_state():
    """Input is checked (Particles.add refuses NaN); a NaN that appears during a run (here
    written into the state between kernel calls) is caught by the kernel."""
    sim = _sim([[0, 0, 0], [0.005, 0, 0]], [[0, 0, 0], [0, 0, 0]], walls=[floor(-0.005)])
    sim.run(1e-6)
    sim.particles.x[1, 0] = math.nan
    with pytest.raises((InstabilityError, EscapeError), match="non-finite state"):
        sim.run(1e-4)
