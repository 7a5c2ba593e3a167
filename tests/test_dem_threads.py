"""The threaded kernel (:mod:`dem.parallel`) gives the one-thread kernel's results bit for bit:
positions, spins, forces, contact statistics, shear histories, wall forces, break events."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import dem.simulation as S
from dem import kernel as K
from dem._jit import max_threads, set_threads
from dem.breakage import BreakageHandler, BreakageModel
from dem.contact import ContactModel
from dem.errors import DemInputError
from dem.parallel import _visit
from dem.particles import Particles
from dem.scenarios import load_packing
from dem.simulation import Simulation
from dem.walls import Cylinder, Plane, floor, platen
from multiscale.materials import get_material

PACKING = Path(__file__).parent / "data" / "liggghts" / "settled_bed_seed49979687.csv"

STATE = ("x", "v", "omega", "f", "torque", "max_normal_force", "sum_normal_force", "n_normal",
         "family", "sibling_flag")

needs_two = pytest.mark.skipif(max_threads() < 2, reason="numba may use only one thread here")


@pytest.fixture
def any_size_threads(monkeypatch):
    """Let beds of any size use threads (a call normally uses one per 4000 particles)."""
    monkeypatch.setattr(S, "PARTICLES_PER_THREAD", 1)


def _bed(threads, rolling=0.0, n_tiles=2, break_criterion=None, shuffled=False):
    """n_tiles x n_tiles tiles of the settled LIGGGHTS packing in a walled box under a platen
    pressing in at 0.5 m/s (plus a far cylinder: both wall kinds). ``shuffled``: particles
    numbered at random, so that most pairs cross from one thread's range into another's (in
    tile order almost none do)."""
    pk = load_packing(PACKING)
    k = n_tiles
    shifts = [(0.042 * (a - (k - 1) / 2), 0.042 * (b - (k - 1) / 2))
              for a in range(k) for b in range(k)]
    x = np.concatenate([pk["x"] + [sx, sy, 0.0] for sx, sy in shifts])
    r = np.tile(pk["radius"], k * k)
    m = np.tile(pk["mass"], k * k)
    if shuffled:
        order = np.random.default_rng(7).permutation(len(r))
        x, r, m = x[order], r[order], m[order]
    p = Particles(len(r))
    p.add(x, r, mass=m)
    h = 0.021 * k + 0.005
    top = float(np.max(x[:, 2] + r))
    walls = [floor(0.0, "base"), platen(top - 2e-4, 0.5),
             Plane((-h, 0, 0), (1, 0, 0), name="x0"), Plane((h, 0, 0), (-1, 0, 0), name="x1"),
             Plane((0, -h, 0), (0, 1, 0), name="y0"), Cylinder(0.4, name="far")]
    return Simulation(p, walls, ContactModel(rolling_friction=rolling), dt=2e-6,
                      speed_limit=50.0, threads=threads, break_criterion=break_criterion)


def _state(sim):
    p = sim.particles
    out = {name: p.view(name).copy() for name in STATE}
    npairs = int(sim.iparams[K.I_NPAIRS])
    out["pairs"] = np.stack([sim.pair_i[:npairs], sim.pair_j[:npairs]])
    out["pair_h"] = sim.pair_h[:npairs].copy()
    out["wall_h"] = sim.wall_history()[:, : p.n].copy()
    out["wall_force"] = sim.wall_force.copy()
    out["wall_force_sum"] = sim.wall_force_sum.copy()
    out["id"] = p.view("id").copy()
    return out


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@needs_two
@pytest.mark.parametrize(("rolling", "shuffled"), [(0.0, False), (0.0, True), (0.1, True)])
def test_two_threads_equal_one_bit_for_bit(any_size_threads, rolling, shuffled):
    runs = []
    for threads in (1, 2):
        sim = _bed(threads, rolling=rolling, shuffled=shuffled)
        assert sim.kernel_threads == threads
        sim.run(1e-3)  # the platen presses into the top layer, the tiles' rims spread
        assert sim.iparams[K.I_NREBUILD] >= 2
        assert np.max(np.abs(sim.wall_force_on("platen"))) > 0.0
        runs.append(_state(sim))
    _assert_same(*runs)


@needs_two
def test_ranges_another_thread_takes_over_give_the_same_bits(any_size_threads, monkeypatch):
    """The threaded step on two threads' ranges, with numba held to one thread: the first
    thread takes its own ranges and then every range of the second (dem.parallel._visit),
    the path of a core that has finished before the other. The one-thread bits again."""
    monkeypatch.setattr(S, "set_threads", lambda threads: set_threads(1))
    runs = []
    for threads in (1, 2):
        sim = _bed(threads, shuffled=True)
        assert sim.kernel_threads == threads
        sim.run(5e-4)
        runs.append(_state(sim))
    _assert_same(*runs)


@given(n_threads=st.integers(1, 8), per=st.integers(1, 6), extra=st.integers(0, 7))
def test_every_thread_tries_every_range_once(n_threads, per, extra):
    """_visit: thread t tries each of the C ranges once, its own first and in order."""
    n_ranges = n_threads * per + extra
    for t in range(n_threads):
        order = [_visit(t, n_threads, n_ranges, q) for q in range(n_ranges)]
        assert sorted(order) == list(range(n_ranges))
        own = list(range(n_ranges * t // n_threads, n_ranges * (t + 1) // n_threads))
        assert order[:len(own)] == own


@needs_two
@pytest.mark.parametrize("criterion", ["max", "mean"])
def test_breakage_with_two_threads_equals_one(any_size_threads, criterion):
    """Break events (parents removed, fragments added as siblings between kernel calls, the
    sibling rule, the criterion) follow the same course with one and two threads."""
    mat = get_material("peppercorn")
    runs = []
    for threads in (1, 2):
        sim = _bed(threads, n_tiles=1, break_criterion=criterion, shuffled=True)
        sim.fparams[K.F_VLIM] = 200.0
        model = BreakageModel(mat.strength(), mat.breakage(), d_min=1e-3, seed=3)
        handler = BreakageHandler(model).attach(sim)
        sim.particles.strength[: sim.n] = 20.0  # weak: some break under the platen
        sim.run(2e-3)
        assert handler.n_broken > 0
        runs.append(_state(sim) | {"n_broken": np.array(handler.n_broken)})
    _assert_same(*runs)


def test_small_beds_run_on_one_thread():
    sim = _bed(max_threads(), n_tiles=1)
    assert sim.threads == max_threads()
    assert sim.kernel_threads == 1  # 300 spheres: below PARTICLES_PER_THREAD per thread


def test_threads_setting_is_checked():
    sim = _bed(1, n_tiles=1)
    assert sim.threads == 1
    sim.threads = max_threads()
    for bad in (0, max_threads() + 1, 1.5, True):
        with pytest.raises(DemInputError, match="threads"):
            sim.threads = bad
