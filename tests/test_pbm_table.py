"""The selection table's checks and layout, and the model's prepared breakage matrix."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_pbm_standins import ClosedFormSelection, PowerBreakage

from pbm import CompressionModel, PBMError, SizeGrid, StressPath
from pbm.compression import TABLE_TOL, _solve_reference, selection_table

D = np.geomspace(6e-3, 1e-3, 7)


class Given:
    """A selection returning a fixed array (whatever the inputs)."""

    def __init__(self, p) -> None:
        self.p = np.asarray(p, dtype=float)

    def probability(self, diameter, stress):
        return self.p


def _rising(k):
    return np.linspace(0.0, 1.0, k)[:, None] * np.linspace(0.2, 0.9, D.size)[None, :]


@given(st.integers(1, 12), st.floats(0.0, 0.9 * TABLE_TOL))
def test_table_is_the_clipped_selection_with_a_zero_pan(k, dip):
    p = _rising(k)
    sig = np.linspace(0.0, 1e6, k)
    p[0, 1] = -dip  # below 0 within the tolerance: rounding, clipped to 0
    if k > 1:
        p[-1, 0] = p[-2, 0] - dip  # a decrease within the tolerance: rounding, accepted
    table = selection_table(Given(p), D, sig)
    assert table.shape == (k, D.size + 1)
    assert np.all(table[:, -1] == 0.0)
    np.testing.assert_array_equal(table[:, :-1], np.clip(p, 0.0, 1.0))


@pytest.mark.parametrize("rising", [True, False])
def test_a_decrease_beyond_the_tolerance_is_an_error(rising):
    p = _rising(6)
    sig = np.linspace(0.0, 1e6, 6)
    p[4, 3] = p[3, 3] - 10 * TABLE_TOL
    if not rising:  # the same table on a shuffled path: checked in the order of stress
        order = np.array([0, 5, 2, 4, 1, 3])
        p, sig = p[order], sig[order]
    with pytest.raises(PBMError, match="non-decreasing"):
        selection_table(Given(p), D, sig)
    p2 = p.copy()
    p2[np.argsort(sig)[4], 3] += 10 * TABLE_TOL  # the decrease undone: accepted
    selection_table(Given(p2), D, sig)


def test_a_lower_value_at_a_higher_stress_of_an_unsorted_path_is_an_error():
    sig = np.array([0.0, 2e6, 1e6])  # monotone rows in the order given, not in stress
    with pytest.raises(PBMError, match="non-decreasing"):
        selection_table(Given(_rising(3)), D, sig)


@pytest.mark.parametrize("bad, message", [(-1e-9, "lie in"), (1 + 1e-9, "lie in"),
                                          (np.nan, "non-finite")])
def test_values_out_of_range_are_errors(bad, message):
    p = _rising(4)
    p[2, 2] = bad
    with pytest.raises(PBMError, match=message):
        selection_table(Given(p), D, np.linspace(0.0, 1e6, 4))


def test_breakage_at_zero_stress_is_an_error():
    p = _rising(4) + 1e-6
    with pytest.raises(PBMError, match="zero bed stress"):
        selection_table(Given(p), D, np.linspace(0.0, 1e6, 4))


def test_model_matrix_is_read_only_and_a_replaced_one_is_used():
    grid = SizeGrid.geometric(8e-3, 1e-3, 12)
    model = CompressionModel(grid, ClosedFormSelection(1e-2), PowerBreakage(2.0, 0.8))
    with pytest.raises(ValueError):
        model.matrix[0, 0] = 1.0
    feed = np.linspace(1.0, 2.0, 13)
    path = StressPath(np.arange(5) * 1e-4, [0.0, 1e5, 5e5, 3e5, 1e6])
    other = CompressionModel(grid, ClosedFormSelection(1e-2), PowerBreakage(5.0, 0.5)).matrix
    model.matrix = other
    res = model.predict(feed, path)
    ref, _ = _solve_reference(feed, other, res.selection, path.stress, True)
    np.testing.assert_allclose(res.mass, ref, rtol=0, atol=1e-15 * feed.sum())
