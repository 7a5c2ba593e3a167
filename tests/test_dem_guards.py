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


@pytest.mark.parametrize("threads", [1, 2])
def test_a_guard_inside_a_kernel_call_stops_at_the_end_of_the_failing_step(threads):
    """Without a break test the second half kick of a step and the first of the next run as
    one pass (``dem.kernel._kick_kick_drift``), undone when the checks stop the run. A break
    test turns that pass off (its separate kicks stop exactly at the end of the step): both
    runs stop at the same step, on the same particle, in the same state to rounding."""
    from dem.kernel import I_STEP

    runs = {}
    for criterion in (None, "max"):  # strengths are infinite: nothing breaks
        p = Particles(4)
        p.add(np.array([[0.0, 0, 0], [0.005, 0, 0]]), 1e-3, density=1200.0,
              v=np.array([[0.0, 0, 0], [0, 0, 49.5]]))
        sim = Simulation(p, [], dt=1e-7, gravity=(0, 0, 1e5), box=BOX, speed_limit=50.0,
                         break_criterion=criterion, threads=threads)
        with pytest.raises(InstabilityError) as info:
            sim.run(1e-4)  # 1000 steps; + 0.01 m/s a step passes the limit at ~50
        runs[criterion] = sim, str(info.value)
    (fused, msg_fused), (plain, msg_plain) = runs[None], runs["max"]
    assert 40 < int(fused.iparams[I_STEP]) == int(plain.iparams[I_STEP]) < 60
    assert msg_fused.split(" position")[0] == msg_plain.split(" position")[0]
    assert "particle index 1 " in msg_fused and "runaway kinetic energy" in msg_fused
    for name in ("x", "v", "omega"):
        a, b = fused.particles.view(name), plain.particles.view(name)
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-18)
