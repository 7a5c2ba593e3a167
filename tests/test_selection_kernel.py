"""The compiled interpolation of the selection's convolution against the NumPy it replaced."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from multiscale.comminution.selection import _interpolate_in_place


def _numpy_interpolation(lt, u0, h, big_h):
    """The NumPy lines of 1c8b731's ``Selection._convolution`` (-inf there is NaN here)."""
    pos = ~np.isnan(lt)
    j = np.maximum((np.where(pos, lt, -np.inf) - u0) * (1.0 / h), 0.0)
    i = np.minimum(j.astype(np.int64), big_h.size - 2)
    out = np.take(big_h, i) + (j - i) * np.take(np.diff(big_h), i)
    out[~pos] = 0.0
    return out


@given(st.integers(2, 400), st.integers(1, 300), st.floats(1e-4, 0.1), st.floats(-30.0, 5.0),
       st.floats(0.0, 0.5), st.integers(0, 2**31))
def test_same_bits_as_numpy(n_u, m, h, u0, nan_fraction, seed):
    rng = np.random.default_rng(seed)
    big_h = np.sort(rng.random(n_u))
    big_h[: rng.integers(0, n_u)] = 0.0  # flat tails, as after the clip to [0, 1]
    # values from the grid's first point to its last (and a little beyond: the top clamp)
    lt = u0 + h * rng.uniform(-0.5, n_u - 0.5, m)
    lt[rng.random(m) < nan_fraction] = np.nan
    on_grid = rng.random(m) < 0.1
    lt[on_grid] = u0 + h * rng.integers(0, n_u, on_grid.sum())  # on grid points
    expected = _numpy_interpolation(lt, u0, h, big_h)
    got = lt.copy()
    _interpolate_in_place(got, u0, 1.0 / h, big_h)
    np.testing.assert_array_equal(got, expected)
    assert np.all(got[np.isnan(lt)] == 0.0)
