"""Mass is never lost under any impact sequence: the PBM of impacts and the DEM impact."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dem.breakage import BreakageModel
from dem.contact import ContactModel
from dem.impact import impact
from dem.material import ElasticMaterial
from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.equivalence import Equivalence, ImpactSelection
from multiscale.comminution.fatigue import FatigueLaw
from multiscale.comminution.strength import make_strength
from pbm.errors import PBMError
from pbm.grid import SizeGrid
from pbm.impact import ImpactModel, cumulative_passing

EQ = Equivalence(63e9, 0.23, 2500.0)
GRID = SizeGrid.geometric(200e-6, 5e-6, 30)

sequences = st.lists(st.tuples(st.floats(0.0, 300.0), st.floats(0.0, math.pi / 2)),
                     min_size=1, max_size=6)


@settings(max_examples=40)
@given(seq=sequences, feed=st.lists(st.floats(0.0, 1.0), min_size=31, max_size=31),
       c=st.floats(0.3, 6.0), r=st.floats(0.1, 1.0), a=st.floats(0.01, 20.0),
       b=st.floats(0.5, 8.0), fatigue=st.booleans())
def test_pbm_impacts_conserve_mass(seq, feed, c, r, a, b, fatigue):
    feed = np.asarray(feed)
    if feed.sum() == 0:
        feed[0] = 1.0
    sel = ImpactSelection(make_strength("logistic", a, b), EQ,
                          FatigueLaw(3.0, 0.5) if fatigue else None)
    model = ImpactModel(GRID, sel, BreakageFunction(c, r))
    speeds, angles = (np.array(x) for x in zip(*seq, strict=True))
    res = model.predict(feed, speeds, angles)
    total = math.fsum(feed)
    for j in range(len(seq)):
        assert abs(math.fsum(res.mass[j]) - total) <= 1e-13 * total
        assert np.all(res.mass[j] >= -1e-15 * total)
        # breakage only moves mass to finer classes: passing never falls at any size
        before = res.feed if j == 0 else res.mass[j - 1]
        q0 = cumulative_passing(GRID, before, GRID.edges)
        q1 = cumulative_passing(GRID, res.mass[j], GRID.edges)
        assert np.all(q1 >= q0 - 1e-12)


def test_a_survivor_does_not_break_again_at_the_same_speed():
    """Without fatigue the second identical impact breaks only the first impact's fragments."""
    sel = ImpactSelection(make_strength("logistic", 1.0, 3.0), EQ)
    model = ImpactModel(GRID, sel, BreakageFunction(2.0, 0.7))
    feed = np.zeros(31)
    feed[3] = 1.0
    res = model.predict(feed, [150.0, 150.0], math.pi / 2)
    first_survivors = feed[3] - res.broken[0, 3]
    assert res.mass[1, 3] == pytest.approx(first_survivors, rel=1e-12)  # no fragments there
    with_fatigue = ImpactModel(GRID, ImpactSelection(sel.strength, EQ, FatigueLaw(4.0, 0.5)),
                               BreakageFunction(2.0, 0.7)).predict(feed, [150.0, 150.0])
    assert with_fatigue.broken[1, 3] > 0


def test_bad_sequences_are_refused():
    model = ImpactModel(GRID, ImpactSelection(make_strength("logistic", 1.0, 3.0), EQ),
                        BreakageFunction(2.0, 0.7))
    feed = np.ones(31)
    with pytest.raises(PBMError, match="angles"):
        model.predict(feed, [100.0], [2.0])
    with pytest.raises(PBMError, match="speeds"):
        model.predict(feed, [], [])
    with pytest.raises(PBMError, match="feed"):
        model.predict(np.ones(5), [100.0])


GLASS = ElasticMaterial(63e9, 0.23, 2500.0, "glass")
STEEL = ElasticMaterial(193e9, 0.29, 7900.0, "stainless")


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 6), n_impacts=st.integers(1, 3),
       speed=st.floats(60.0, 250.0), angle=st.floats(math.radians(20), math.pi / 2),
       fatigue=st.booleans())
def test_dem_impacts_conserve_mass(seed, n, n_impacts, speed, angle, fatigue):
    """Particles plus fines equal the shot mass to machine precision after every impact."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(40e-6, 80e-6, n)
    model = BreakageModel(make_strength("logistic", 1.0, 2.5), BreakageFunction(2.5, 0.7),
                          d_min=12e-6, seed=seed)
    ds = impact(d, speed, angle, contact=ContactModel(particle=GLASS, wall=STEEL),
                breakage=model, n_impacts=n_impacts,
                fatigue=FatigueLaw(4.0, 0.5) if fatigue else None)
    m0 = math.fsum(2500.0 * math.pi / 6 * d**3)
    err = (ds.particle_mass.values + ds.fines_mass_cumulative.values - m0) / m0
    assert np.all(np.abs(err) < 1e-12)
    assert np.all(ds.impact_complete.values == 1)
    assert np.all(np.diff(ds.n_broken.values) >= 0)
