"""Fatigue damage law (Tavares-type, force ratio)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from multiscale.comminution.fatigue import FatigueLaw
from multiscale.errors import MultiscaleError

laws = st.builds(FatigueLaw, gamma=st.floats(0.5, 12.0), alpha=st.floats(0.01, 1.0),
                 threshold=st.floats(0.0, 0.9))


@given(law=laws, strength=st.floats(0.1, 500.0))
def test_zero_load_zero_damage(law, strength):
    assert law.damage_increment(0.0, strength, 0.0) == 0.0
    d, broken = law.apply(np.zeros(3), strength, [0.0, 0.3, 0.9])
    np.testing.assert_array_equal(d, [0.0, 0.3, 0.9])
    assert not broken.any()


@given(law=laws, strength=st.floats(0.1, 500.0), damage=st.floats(0.0, 0.99))
def test_load_at_effective_strength_breaks_first_cycle(law, strength, damage):
    s_eff = law.effective_strength(strength, damage)
    d, broken = law.apply([s_eff, 1.5 * s_eff], strength, damage)
    assert broken.all() and np.all(d == 1.0)
    assert np.all(law.cycles_to_failure([strength, 2 * strength], strength) == 1)


@given(law=laws, strength=st.floats(1.0, 100.0), n=st.integers(1, 30))
def test_damage_monotone_in_load_and_cycles(law, strength, n):
    forces = np.linspace(0.0, 0.99, 12) * strength
    damage = np.zeros_like(forces)
    history = []
    for _ in range(n):
        damage, _ = law.apply(forces, strength, damage)
        history.append(damage.copy())
    history = np.array(history)
    assert np.all(np.diff(damage) >= 0)  # more load, more damage
    assert np.all(np.diff(history, axis=0) >= 0)  # more cycles, more damage
    assert np.all((history >= 0) & (history <= 1))


def test_increment_formula_and_cycles():
    law = FatigueLaw(gamma=2.0, alpha=0.5)
    assert law.damage_increment(50.0, 100.0, 0.0) == pytest.approx(0.5 * 0.5**2)
    # second event at the weakened strength 100*(1-0.125)
    assert law.damage_increment(50.0, 100.0, 0.125) == pytest.approx(0.5 * (50 / 87.5) ** 2)
    # cycles to failure from iterating the law by hand
    d, n = 0.0, 0
    while d < 1:
        n += 1
        if 50.0 >= 100.0 * (1 - d):
            break
        d = min(d + 0.5 * (50.0 / (100.0 * (1 - d))) ** 2, 1.0)
    assert law.cycles_to_failure(50.0, 100.0) == n
    # below the endurance threshold a particle never fails
    assert FatigueLaw(threshold=0.6).cycles_to_failure(50.0, 100.0, max_cycles=50) == 51


def test_bad_parameters():
    with pytest.raises(MultiscaleError):
        FatigueLaw(gamma=0.0)
    with pytest.raises(MultiscaleError):
        FatigueLaw(alpha=1.5)
    with pytest.raises(MultiscaleError):
        FatigueLaw().damage_increment(-1.0, 10.0)
