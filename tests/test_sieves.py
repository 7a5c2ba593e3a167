"""Sieve analysis: the retention rule, exact mass bookkeeping, regrouping to the Fig 13 classes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from multiscale.errors import MultiscaleError
from multiscale.recordings import read_sieve
from multiscale.sieves import (
    DEFAULT_APERTURES,
    FIG13_APERTURES,
    class_labels,
    regroup,
    sieve_analysis,
    sieve_fractions,
)


def test_default_series_and_labels():
    np.testing.assert_allclose(
        DEFAULT_APERTURES * 1e3, [5.6, 4.75, 4.0, 3.35, 2.8, 2.36, 1.7, 1.18, 0.0]
    )
    labels = class_labels(FIG13_APERTURES)
    assert labels[-3:] == ["2.36-3.35", "1.7-2.36", "< 1.7"]
    assert class_labels(DEFAULT_APERTURES)[0] == ">= 5.6"


def test_retained_on_largest_aperture_not_above_diameter():
    d = np.array([6.0, 5.6, 5.59, 4.75, 1.18, 1.1799, 0.2]) * 1e-3
    ds = sieve_analysis(d, np.arange(1.0, 8.0), fines_mass=0.25)
    expect = {5.6: 1 + 2, 4.75: 3 + 4, 1.18: 5, 0.0: 6 + 7 + 0.25}
    for aperture_mm, mass in expect.items():
        assert ds.mass_retained.sel(aperture=aperture_mm * 1e-3).item() == pytest.approx(mass)
    assert ds.cumulative_passing.values[-1] == 0.0
    # passing at an aperture = mass on all smaller sieves and the pan
    np.testing.assert_allclose(
        ds.cumulative_passing.sel(aperture=1.7e-3), (5 + 6 + 7 + 0.25) / (28 + 0.25)
    )
    assert ds.mass_retained.attrs["units"] == "kg"


masses = arrays(float, st.integers(0, 60), elements=st.floats(0, 1e3))


@given(
    data=st.data(),
    m=masses,
    fines=st.floats(0, 1e3),
)
def test_mass_conserved(data, m, fines):
    d = data.draw(arrays(float, m.shape, elements=st.floats(0, 1e-2)))
    ds = sieve_analysis(d, m, fines)
    total = m.sum() + fines
    assert ds.mass_retained.sum().item() == pytest.approx(total, rel=1e-12, abs=1e-300)
    coarse = regroup(ds, FIG13_APERTURES)
    assert coarse.mass_retained.sum().item() == pytest.approx(total, rel=1e-12, abs=1e-300)
    if total > 0:
        assert ds.mass_fraction.sum().item() == pytest.approx(1.0, rel=1e-12)
        assert (np.diff(ds.cumulative_passing.values) <= 1e-15).all()  # descending apertures


def test_regroup_equals_direct_binning():
    rng = np.random.default_rng(3)
    d = rng.uniform(0, 7e-3, 500)
    m = rng.uniform(0, 1, 500)
    fine = sieve_analysis(d, m, 0.1)
    direct = sieve_analysis(d, m, 0.1, apertures=FIG13_APERTURES)
    np.testing.assert_allclose(regroup(fine, FIG13_APERTURES).mass_retained, direct.mass_retained)
    with pytest.raises(MultiscaleError, match="not in the series"):
        regroup(fine, [3e-3, 0])


def test_invalid_input():
    with pytest.raises(MultiscaleError):
        sieve_analysis([1e-3], [1.0, 2.0])
    with pytest.raises(MultiscaleError):
        sieve_analysis([np.nan], [1.0])
    with pytest.raises(MultiscaleError):
        sieve_analysis([1e-3], [1.0], apertures=[1e-3, 2e-3, 0])


def test_fractions_of_a_recorded_sieve(tmp_path):
    path = tmp_path / "sieve.csv"
    path.write_text(
        "test_id,stage,aperture_mm,mass_g\n"
        "1,before,4.75,10\n1,before,3.35,5\n1,before,1.7,1\n1,before,0,0\n"
        "1,after,4.75,8\n1,after,3.35,6\n1,after,0,2\n"
    )
    ds = sieve_fractions(read_sieve(path))
    np.testing.assert_allclose(
        ds.mass_fraction.sel(test="1", stage="before"), [10 / 16, 5 / 16, 1 / 16, 0]
    )
    after = ds.sel(test="1", stage="after")
    assert np.isnan(after.mass_fraction.sel(aperture=1.7e-3))  # sieve missing from the stack
    np.testing.assert_allclose(after.cumulative_passing.sel(aperture=3.35e-3), 2 / 16)
    coarse = sieve_fractions(read_sieve(path), apertures=[3.35e-3, 0])
    np.testing.assert_allclose(coarse.mass_retained.sel(test="1", stage="after"), [14e-3, 2e-3])
    np.testing.assert_allclose(coarse.mass_retained.sel(test="1", stage="before"), [15e-3, 1e-3])


def test_empty_population_keeps_the_fines():
    ds = sieve_analysis([], [], fines_mass=1.5)
    assert ds.mass_retained.dtype == float
    assert ds.mass_retained.values[-1] == 1.5 and ds.mass_retained.sum().item() == 1.5


def test_a_percent_table_summing_to_half_as_printed_reads_as_percent(tmp_path):
    """Rows that sum to 50 % as printed are percent retained (the lower end of the guess), also
    when their floating-point sum falls below 50 (found by tests/test_fuzz_shapes.py)."""
    path = tmp_path / "product_sieving.csv"
    path.write_text("test,16 < s < 22.4 (mm),11.2 < s < 16 (mm),8 < s < 11.2 (mm)\n"
                    "A0,0.00,0.00,50.00\nB0,0.01,49.98,0.01\n")
    ds = read_sieve(path)
    assert ds["mass_retained"].attrs.get("units") == "1"
    np.testing.assert_allclose(ds["mass_unreported"].values.ravel(), [0.5, 0.5])


def test_semicolon_table_with_decimal_commas_everywhere(tmp_path):
    """';' and ',' both split every line of this file into three fields, with as many numbers
    each way; split by ',' a cell that is no number still holds a ';', so ';' it is (found by
    tests/test_fuzz_shapes.py; it raised 'the separator is ambiguous')."""
    path = tmp_path / "product_sieving.csv"
    path.write_text("s >31,5 (mm);test;16 < s < 31,5 (mm)\n0,00;A0;50,00\n0,00;A00;50,00\n")
    ds = read_sieve(path)
    assert sorted(np.asarray(ds["test"].values).tolist()) == ["A0", "A00"]
    np.testing.assert_allclose(ds["mass_unreported"].values.ravel(), [0.5, 0.5])
