"""Kernels of :mod:`multiscale` compiled at their first call; small selections in NumPy.

The two together keep numba (its import and first dispatch, ~0.3 s each on one core) out of
a run that only tabulates small selections, as the diagnosis of a small folder does.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from multiscale._jit import njit
from multiscale.comminution import selection
from multiscale.comminution.selection import (
    Selection,
    _interpolate_in_place,
    _interpolate_numpy,
)
from multiscale.comminution.strength import Logistic

REPO = Path(__file__).resolve().parents[1]


@given(st.integers(2, 400), st.integers(1, 300), st.floats(1e-4, 0.1), st.floats(-30.0, 5.0),
       st.floats(0.0, 0.5), st.integers(0, 2**31))
def test_numpy_interpolation_has_the_kernels_bits(n_u, m, h, u0, nan_fraction, seed):
    rng = np.random.default_rng(seed)
    big_h = np.sort(rng.random(n_u))
    big_h[: rng.integers(0, n_u)] = 0.0
    lt = u0 + h * rng.uniform(-0.5, n_u - 0.5, m)  # below the grid, on it, beyond its top
    lt[rng.random(m) < nan_fraction] = np.nan
    on_grid = rng.random(m) < 0.1
    lt[on_grid] = u0 + h * rng.integers(0, n_u, on_grid.sum())
    compiled, numpy = lt.copy(), lt.copy()
    _interpolate_in_place(compiled, u0, 1.0 / h, big_h)
    _interpolate_numpy(numpy, u0, 1.0 / h, big_h)
    assert numpy.tobytes() == compiled.tobytes()


def test_selection_is_the_same_on_either_side_of_the_numpy_limit(monkeypatch):
    sel = Selection(Logistic(20.0, 3.5))
    d = np.geomspace(1e-3, 8e-3, 9)
    stress = np.geomspace(1e4, 1e8, 40)[:, None]
    monkeypatch.setattr(selection, "_NUMPY_INTERPOLATION_MAX", 0)
    compiled = sel.probability(d, stress)
    monkeypatch.setattr(selection, "_NUMPY_INTERPOLATION_MAX", 10**9)
    numpy = Selection(Logistic(20.0, 3.5)).probability(d, stress)
    assert numpy.tobytes() == compiled.tobytes()


def test_kernel_compiles_at_first_call_with_the_layer_options():
    @njit
    def twice(x):
        return 2.0 * x

    assert twice._dispatcher is None
    assert twice(1.5) == 3.0
    assert twice.dispatcher.targetoptions["nogil"] is True
    assert twice.__name__ == "twice" and twice.py_func(2.0) == 4.0


def test_small_selections_import_no_numba():
    code = ("import sys, numpy as np\n"
            "from multiscale.comminution.breakage import BreakageFunction\n"
            "from multiscale.comminution.selection import Selection\n"
            "from multiscale.comminution.strength import Logistic\n"
            "Selection(Logistic(20.0, 3.5)).probability(np.geomspace(1e-3, 8e-3, 9), 1e6)\n"
            "BreakageFunction(2.5, 0.7).cumulative(np.linspace(0, 1, 5))\n"
            "print('numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=REPO)
    assert out.stdout.strip() == "False"
