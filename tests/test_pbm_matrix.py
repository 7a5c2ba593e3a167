import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbm import PBMError, SizeGrid, breakage_matrix
from pbm.matrix import _class_averaged_cumulative, gauss_legendre_unit

try:
    from multiscale.comminution.breakage import BreakageFunction
except ImportError:  # the comminution helper's module has not landed yet
    from test_pbm_standins import PowerBreakage as BreakageFunction

grids = st.builds(
    lambda top, ratio, n: SizeGrid.geometric(top, top / ratio, n),
    st.floats(1e-3, 1e-2),
    st.floats(1.5, 200.0),
    st.integers(1, 60),
)


@given(grids, st.floats(0.3, 15.0), st.floats(0.05, 1.0), st.integers(1, 10))
def test_columns_sum_to_one_and_lower_triangular(grid, c, r, q):
    b = breakage_matrix(grid, BreakageFunction(c=c, dmax_ratio=r), parent_points=q)
    assert np.all(b >= 0)
    # exact column sums (math.fsum): one to the two roundings of the pan's residual, <= 1 ulp
    exact = np.array([math.fsum(col) for col in b.T])
    np.testing.assert_allclose(exact, 1.0, rtol=0, atol=np.spacing(1.0))
    assert np.all(np.triu(b, 1) == 0)  # no fragment is coarser than its parent


@given(grids, st.floats(0.3, 15.0), st.floats(0.05, 1.0), st.integers(1, 10),
       st.integers(1, 5000))
def test_class_average_is_the_same_in_blocks_of_any_size(grid, c, r, q, block_values):
    t, w = gauss_legendre_unit(q)
    edges = grid.edges
    dmax = r * edges[:-1, None] * (edges[1:, None] / edges[:-1, None]) ** t[None, :]
    breakage = BreakageFunction(c=c, dmax_ratio=r)
    whole = _class_averaged_cumulative(breakage, edges, dmax, w, block_values=10**9)
    blocks = _class_averaged_cumulative(breakage, edges, dmax, w, block_values=block_values)
    np.testing.assert_array_equal(blocks, whole)
    np.testing.assert_array_equal(  # and the single einsum over the whole array it replaced
        whole, np.einsum("jqe,q->je", breakage.cumulative(
            np.minimum(edges[None, None, :] / dmax[:, :, None], 1.0)), w))


def test_hand_computed_single_point_matrix():
    # edges 8, 4, 2, 1 mm; parent at the geometric mean; B = x^2, d_max = d_p
    grid = SizeGrid([8e-3, 4e-3, 2e-3, 1e-3])
    b = breakage_matrix(grid, BreakageFunction(c=2.0, dmax_ratio=1.0), parent_points=1)
    dp = np.sqrt(8 * 4), np.sqrt(4 * 2), np.sqrt(2 * 1)  # mm
    col0 = [1 - (4 / dp[0]) ** 2, (4 / dp[0]) ** 2 - (2 / dp[0]) ** 2,
            (2 / dp[0]) ** 2 - (1 / dp[0]) ** 2, (1 / dp[0]) ** 2]
    col1 = [0, 1 - (2 / dp[1]) ** 2, (2 / dp[1]) ** 2 - (1 / dp[1]) ** 2, (1 / dp[1]) ** 2]
    col2 = [0, 0, 1 - (1 / dp[2]) ** 2, (1 / dp[2]) ** 2]
    np.testing.assert_allclose(b[:, :3], np.array([col0, col1, col2]).T, rtol=1e-13)
    np.testing.assert_array_equal(b[:, 3], [0, 0, 0, 1])


def test_parent_average_matches_quadrature_of_cumulative():
    # integrated over the parent class: compare with a fine trapezoid in log d_p
    grid = SizeGrid([4e-3, 2e-3, 1e-3])
    f = BreakageFunction(c=1.7, dmax_ratio=0.7)
    b = breakage_matrix(grid, f, parent_points=12)
    u = np.linspace(np.log(4e-3), np.log(2e-3), 20001)
    pan_share = f.cumulative(np.clip(1e-3 / (0.7 * np.exp(u)), 0, 1))
    w = np.full(u.size, 1.0)
    w[[0, -1]] = 0.5
    assert b[2, 0] == pytest.approx(np.dot(w, pan_share) / w.sum(), rel=1e-7)


def test_rejects_bad_breakage():
    grid = SizeGrid([4e-3, 2e-3, 1e-3])
    with pytest.raises(PBMError):
        breakage_matrix(grid, BreakageFunction(c=2.0, dmax_ratio=1.0), parent_points=0)

    class Wrong:
        dmax_ratio = 0.5

        def cumulative(self, x):
            return 0.5 * np.clip(x, 0, 1)  # B(1) != 1

    with pytest.raises(PBMError):
        breakage_matrix(grid, Wrong())
