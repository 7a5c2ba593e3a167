import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbm import PBMError, SizeGrid

SIEVES = np.array([5.6, 4.75, 4.0, 3.35, 2.8, 2.36, 1.7, 1.18]) * 1e-3


def test_sieve_grid_apertures_descend_to_pan():
    g = SizeGrid.sieves(np.concatenate([SIEVES, [0.0]]))
    assert g.n_classes == SIEVES.size
    np.testing.assert_array_equal(g.apertures, np.concatenate([SIEVES, [0.0]]))
    assert g.edges[0] == pytest.approx(SIEVES[0] ** 2 / SIEVES[1])


def test_bin_retains_on_largest_aperture_not_above_d():
    g = SizeGrid.sieves(SIEVES)
    m = g.bin([4.75e-3, 4.74e-3, 1.0e-3, 6.0e-3], [1.0, 2.0, 3.0, 4.0])
    assert m[1] == 1.0 and m[2] == 2.0 and m[-1] == 3.0 and m[0] == 4.0


def test_bin_rejects_sizes_above_top():
    with pytest.raises(PBMError):
        SizeGrid.sieves(SIEVES, top=6e-3).bin([7e-3])


def test_bad_edges_rejected():
    for edges in ([1e-3], [1e-3, 2e-3], [2e-3, -1.0], [np.nan, 1e-3]):
        with pytest.raises(PBMError):
            SizeGrid(edges)


@given(st.integers(1, 6), st.lists(st.floats(0.0, 7.9e-3), min_size=1, max_size=40))
def test_refined_grid_maps_exactly_onto_sieves(factor, diameters):
    coarse = SizeGrid.sieves(SIEVES, top=8e-3)
    fine = coarse.refine(factor)
    assert fine.n_classes == factor * coarse.n_classes
    m = fine.sieve_map(SIEVES)
    # every fine class goes to exactly one sieve class
    np.testing.assert_array_equal(m.sum(axis=0), 1.0)
    d = np.asarray(diameters)
    # binning on the fine grid then regrouping equals binning on the sieves directly
    np.testing.assert_allclose(m @ fine.bin(d), coarse.bin(d), rtol=1e-12, atol=0)


def test_non_nested_grid_refuses_to_map():
    g = SizeGrid.geometric(8e-3, 1e-3, 7)
    with pytest.raises(PBMError):
        g.sieve_map(SIEVES)


def test_mean_inverse_volume_between_class_edges():
    g = SizeGrid.sieves(SIEVES)
    v = g.mean_inverse_volume()[:-1]
    lo, hi = g.edges[1:], g.edges[:-1]
    assert np.all(v < 6 / np.pi / lo**3) and np.all(v > 6 / np.pi / hi**3)
