"""The sieve component's compiled mass balance (:mod:`multiscale.diagnose._sieve_kernels`)
against the numpy formulas it replaced, mass conservation and the PBM's breakage matrix."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from multiscale.comminution.breakage import BreakageFunction
from multiscale.diagnose._sieve_kernels import _stage
from multiscale.diagnose.sieve import _LOST_FLOOR, _test_matrices
from pbm.grid import SizeGrid
from pbm.matrix import breakage_matrix


def _numpy_stage(feed, matrices, table, s, cut):
    """The prediction as :meth:`SieveComponent.predict` computed it with numpy (2026-12-21)."""
    broken = feed * table
    mass = feed - broken + np.einsum("tij,tj->ti", matrices, broken)
    if s >= 0:
        fresh = np.einsum("tij,tj->ti", matrices, broken)
        again = s * fresh
        again[:, -1] = 0.0
        mass = mass - again + np.einsum("tij,tj->ti", matrices, again)
    kept = mass[:, :-1] if cut else mass
    out = np.maximum(kept, 0.0) / feed.sum(axis=1, keepdims=True)
    lost = np.maximum(1.0 - out.sum(axis=1, keepdims=True), _LOST_FLOOR)
    out = np.concatenate([out, lost], axis=1)
    return mass, out / out.sum(axis=1, keepdims=True)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.integers(2, 10), st.booleans(),
       st.booleans(), st.floats(0.0, 1.0))
def test_stage_equals_the_numpy_balance_and_keeps_mass(seed, n_tests, n_sieves, cut,
                                                        secondary, s):
    rng = np.random.default_rng(seed)
    edges = np.sort(rng.uniform(1e-4, 2e-2, n_sieves + 1))[::-1]
    edges = np.unique(edges)[::-1]
    if cut:
        edges = np.append(edges, edges[-1] * rng.uniform(0.05, 0.95))
    grid = SizeGrid(edges)
    k = grid.n_classes + 1
    per_test = rng.random() < 0.5
    c = rng.uniform(0.3, 60.0, n_tests if per_test else 1)
    r = rng.uniform(0.2, 1.0, c.size)
    matrices = _test_matrices(grid.edges, c, r, 8)
    feed = rng.uniform(0.0, 1.0, (n_tests, k))
    feed[:, -1] = 0.0
    if cut:
        feed[:, -2] = 0.0
    table = rng.uniform(0.0, 1.0, (n_tests, k))
    table[:, -1] = 0.0
    s = s if secondary else -1.0
    mass = np.empty_like(feed)
    out = np.empty((n_tests, k + (0 if cut else 1)))
    again = np.zeros_like(feed)
    _stage(feed, matrices, table, s, cut, _LOST_FLOOR, mass, out, again)
    ref_mass, ref_out = _numpy_stage(feed, np.broadcast_to(matrices, (n_tests, k, k)), table,
                                     s, cut)
    np.testing.assert_allclose(mass, ref_mass, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out, ref_out, rtol=1e-12, atol=1e-14)
    # the stage moves mass between classes, it neither makes nor loses any
    np.testing.assert_allclose(mass.sum(axis=1), feed.sum(axis=1), rtol=1e-13)
    np.testing.assert_allclose(out.sum(axis=1), 1.0, rtol=1e-14)
    assert (out >= 0).all()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 12))
def test_power_matrices_equal_the_pbm_matrix_of_the_breakage_function(seed, n_sieves, q):
    rng = np.random.default_rng(seed)
    edges = np.unique(rng.uniform(5e-5, 3e-2, n_sieves + 1))[::-1]
    if edges.size < 2:
        edges = np.array([2e-2, 1e-2])
    grid = SizeGrid(edges)
    c, r = rng.uniform(0.3, 60.0, 3), rng.uniform(0.05, 1.0, 3)
    ours = _test_matrices(grid.edges, c, r, q)
    for i in range(3):
        pbm = breakage_matrix(grid, BreakageFunction(float(c[i]), float(r[i])), q)
        np.testing.assert_allclose(ours[i], pbm, rtol=0, atol=2e-15)
        np.testing.assert_allclose(ours[i].sum(axis=0), 1.0, rtol=0, atol=4e-16 * (edges.size + 1))


selection_cases = st.builds(
    lambda seed, n_classes, n_tests, log_b: _selection_case(seed, n_classes, n_tests, log_b),
    st.integers(0, 2**32 - 1), st.integers(1, 12), st.integers(1, 15), st.floats(-0.2, 1.7))


def _selection_case(seed, n_classes, n_tests, log_b):
    """A selection table, class diameters, stresses, a shape and the table's arguments."""
    from multiscale.diagnose.sieve import _GridSelection

    rng = np.random.default_rng(seed)
    sel = _GridSelection(5e-3)
    d = np.sort(rng.uniform(1e-4, 2e-2, n_classes))[::-1]
    stress = 10.0 ** rng.uniform(-6, 9, n_tests)
    raw = stress[:, None] * (d[None, :] / sel.d_ref) ** 2
    return sel, d, stress, 10.0 ** log_b, raw, np.log(np.maximum(raw, 1e-30))


@settings(max_examples=40, deadline=None)
@given(selection_cases)
def test_selection_derivatives_equal_the_numpy_ones(case):
    sel, d, stress, b, raw, arg = case
    d_log, d_b = sel.derivatives(d, stress, b)
    # as numpy computed them (2026-12-21)
    slope, dp = sel._slopes(b)
    m = np.searchsorted(sel.log_s, arg, side="right") - 1
    inside = (m >= 0) & (m < sel.log_s.size - 1) & (raw > 1e-30)
    m = np.minimum(np.maximum(m, 0), sel.log_s.size - 2)
    ref_log = np.zeros((stress.size, d.size + 1))
    ref_log[:, :-1] = np.where(inside, slope[m], 0.0)
    ref_b = np.zeros_like(ref_log)
    if dp is not None:
        ref_b[:, :-1] = np.interp(arg, sel.log_s, dp, left=0.0, right=dp[-1])
    np.testing.assert_array_equal(d_log, ref_log)
    np.testing.assert_allclose(d_b, ref_b, rtol=1e-12, atol=1e-15 * np.abs(ref_b).max(initial=1))


@settings(max_examples=40, deadline=None)
@given(selection_cases)
def test_selection_table_equals_numpy_interp(case):
    sel, d, stress, b, _, arg = case
    table = sel.table(d, stress, b)
    p = sel._at(b)
    ref = np.zeros((stress.size, d.size + 1))
    ref[:, :-1] = np.interp(arg, sel.log_s, p, left=0.0, right=p[-1])
    np.testing.assert_allclose(table, ref, rtol=1e-13, atol=1e-16)
