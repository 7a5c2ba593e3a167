"""The compiled staged solver against the NumPy reference it replaced."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from test_pbm_standins import ClosedFormSelection, PowerBreakage

from pbm import CompressionModel, SizeGrid, StressPath, breakage_matrix
from pbm._kernels import _fragments
from pbm.compression import _solve, _solve_reference
from pbm.protocols import (
    BedCompressibility,
    CumulativeBreakage,
    SelectionFunction,
    satisfies,
)

# stresses with repeats, drops and zeros: several pools by running maximum at once
paths = st.lists(st.sampled_from([0.0, 1e4, 3e5, 3e5, 1e6, 2.5e6]) | st.floats(0.0, 5e6),
                 min_size=1, max_size=30)


def _case(n, ratio, c, r, k, stresses, seed, zeros):
    grid = SizeGrid.geometric(8e-3, 8e-3 / ratio, n)
    rng = np.random.default_rng(seed)
    feed = rng.random(n + 1) + 1e-3
    feed[rng.random(n + 1) < zeros] = 0.0  # empty classes: zero broken mass, skipped parents
    feed[0] += 1.0
    model = CompressionModel(grid, ClosedFormSelection(k), PowerBreakage(c, r))
    path = StressPath(np.arange(len(stresses)) * 1e-4, stresses)
    return feed, model.matrix, model.table(path), path.stress


@given(st.integers(1, 60), st.floats(2.0, 50.0), st.floats(0.3, 12.0), st.floats(0.1, 1.0),
       st.floats(1e-6, 1e-2), paths, st.booleans(), st.integers(0, 2**31), st.floats(0, 0.5))
def test_kernel_equals_numpy_reference(n, ratio, c, r, k, stresses, memory, seed, zeros):
    feed, b, table, stress = _case(n, ratio, c, r, k, stresses, seed, zeros)
    mass, broken = _solve(feed, b, table, stress, memory)
    ref_mass, ref_broken = _solve_reference(feed, b, table, stress, memory)
    scale = feed.sum()
    np.testing.assert_allclose(mass, ref_mass, rtol=1e-12, atol=1e-14 * scale)
    np.testing.assert_allclose(broken, ref_broken, rtol=1e-12, atol=1e-14 * scale)
    for m in (mass, ref_mass):
        assert np.max(np.abs(m.sum(axis=1) - scale)) <= 1e-13 * scale
    assert np.all(mass >= 0) and np.all(broken >= 0)


@given(st.integers(1, 40), st.floats(1e-6, 1e-2), paths, st.booleans(), st.integers(0, 2**31),
       st.floats(0, 0.5))
def test_kernel_bit_for_bit_when_matvec_is_exact(n, k, stresses, memory, seed, zeros):
    # with B = I every fragment entry is one product, so any summation order gives the same
    # bits: the pools, their order and the stage selection must then match exactly
    feed, _, table, stress = _case(n, 10.0, 2.0, 0.5, k, stresses, seed, zeros)
    b = np.eye(n + 1)
    got = _solve(feed, b, table, stress, memory)
    ref = _solve_reference(feed, b, table, stress, memory)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])


@given(st.integers(1, 70), st.floats(0.3, 12.0), st.floats(0.1, 1.0), st.integers(0, 2**31),
       st.floats(0, 0.6))
def test_fragments_is_the_ascending_sum_over_parents(n, c, r, seed, zeros):
    grid = SizeGrid.geometric(8e-3, 0.25e-3, n)
    b = breakage_matrix(grid, PowerBreakage(c, r))
    rng = np.random.default_rng(seed)
    v = rng.random(n + 1) * 10.0 ** rng.uniform(-8, 2, n + 1)
    v[rng.random(n + 1) < zeros] = 0.0
    expect = np.zeros(n + 1)
    for j in range(n + 1):  # ascending parents, one rounding per product and per sum
        expect = expect + b[:, j] * v[j]
    b_t = np.ascontiguousarray(b.T)
    out = np.empty(n + 1)
    for first in (np.zeros(n + 1, dtype=np.int64),  # no rows skipped
                  np.minimum.accumulate(np.argmax(b_t != 0.0, axis=1)[::-1])[::-1]):
        _fragments(b_t, first.astype(np.int64), v, out)
        np.testing.assert_array_equal(out, expect)


def test_satisfies_agrees_with_isinstance():
    class Law:
        def stress(self, displacement):
            return displacement

    class Nothing:
        pass

    objects = [PowerBreakage(2.0, 0.5), ClosedFormSelection(1e-4), Law(), Nothing(), 3.0]
    for protocol in (CumulativeBreakage, SelectionFunction, BedCompressibility):
        for obj in objects:
            assert satisfies(obj, protocol) == isinstance(obj, protocol), (obj, protocol)
