"""Force-displacement curves: Hertz modulus, contact point and primary break (Fig 3, Table 6)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from multiscale.curves import (
    analyse_curve,
    analyse_curves,
    effective_modulus,
    hertz_force,
    synthetic_curve,
)
from multiscale.errors import MultiscaleError

# (diameter m, E Pa, crushing force N): Table 6 moduli, Table 3 mean forces, Table 2 sizes
CASES = [
    (4.14e-3, 0.54e9, 61.10),  # peppercorn of Fig 3
    (3.4e-3, 0.54e9, 12.31),
    (1.5e-3, 4.99e9, 15.16),  # cane sugar
    (1.6e-3, 2.66e9, 22.45),  # cake decoration
    (2.0e-3, 2.66e9, 40.82),
]


def test_hertz_law_two_platens():
    d, E = 4e-3, 1e9
    e_star = effective_modulus(E)
    assert 1 / e_star == pytest.approx((1 - 0.252**2) / E + (1 - 0.3**2) / 200e9)
    # each contact takes half the platen displacement: F(delta) = single contact at delta/2
    delta = 1e-4
    single = 4 / 3 * e_star * np.sqrt(d / 2) * (delta / 2) ** 1.5
    assert hertz_force(delta, d, E) == pytest.approx(single)
    assert hertz_force(-1e-5, d, E) == 0.0


@pytest.mark.parametrize(("diameter", "E", "force"), CASES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_modulus_and_break_from_noisy_curves(diameter, E, force, seed):
    rng = np.random.default_rng(seed)
    t, x, f = synthetic_curve(rng, diameter, E, force, noise=0.01)
    # noise also at the break sample, so the peak is not handed over exactly
    f = f + rng.normal(0, 0.01, f.size)
    res = analyse_curve(x, f, diameter)
    assert res.sudden_drop
    assert res.E == pytest.approx(E, rel=0.05)
    assert res.crushing_force == pytest.approx(force, rel=0.01)
    assert res.contact_displacement == pytest.approx(0.2e-3, abs=5e-6)
    assert res.break_displacement > res.contact_displacement
    # the deformation at break is the Hertz deformation of the crushing force
    expect = 2 * (3 * force / (4 * effective_modulus(E) * np.sqrt(diameter / 2))) ** (2 / 3)
    # (the break sample lies at most one sample, 2 um of travel, after the exact crossing)
    step = 1e-3 / 500
    assert 0.98 * expect - 1e-6 < res.deformation_at_break < 1.02 * expect + step + 1e-6
    assert res.E_residual < 0.03  # noise 0.01 + 0.01 N


def test_break_is_the_first_drop_not_the_highest_peak():
    rng = np.random.default_rng(5)
    t, x, f = synthetic_curve(rng, 4.0e-3, 0.54e9, 30.0, max_force=200.0)
    assert f.max() > 100  # Region D is higher than the break
    res = analyse_curve(x, f, 4.0e-3)
    assert res.crushing_force == 30.0
    assert f[res.break_index + 1] < 0.5 * 30.0


def test_gross_deformation_has_no_sudden_drop():
    rng = np.random.default_rng(7)
    t, x, f = synthetic_curve(rng, 2.1e-3, 0.25e9, 21.68, sudden_drop=False)
    res = analyse_curve(x, f, 2.1e-3)
    assert not res.sudden_drop
    assert res.crushing_force == pytest.approx(21.68, rel=0.01)  # the yield peak
    assert res.E == pytest.approx(0.25e9, rel=0.05)


def test_no_diameter_gives_nan_modulus_and_monotone_curve_has_no_break():
    x = np.linspace(0, 1e-3, 200)
    f = hertz_force(x - 0.2e-3, 3e-3, 1e9)
    res = analyse_curve(x, f, None)
    assert np.isnan(res.E) and np.isnan(res.crushing_force) and res.break_index is None
    res = analyse_curve(x, f, 3e-3)
    assert res.E == pytest.approx(1e9, rel=1e-3)
    with pytest.raises(MultiscaleError):
        analyse_curve(x[::-1], f, 3e-3)


def test_fit_range_selects_a_force_window():
    rng = np.random.default_rng(3)
    t, x, f = synthetic_curve(rng, 4.14e-3, 0.54e9, 61.1)
    res = analyse_curve(x, f, 4.14e-3, fit_range=(2.0, 5.0))  # the paper's 2-5 N range
    assert res.E == pytest.approx(0.54e9, rel=0.05)


def test_analyse_curves_per_particle():
    rng = np.random.default_rng(11)
    parts = []
    for pid, (d, E, F) in enumerate(CASES[:3], start=1):
        t, x, f = synthetic_curve(rng, d, E, F)
        parts.append((np.full(t.size, pid), t, x, f, np.full(t.size, d)))
    ids, t, x, f, d = (np.concatenate(c) for c in zip(*parts, strict=True))
    ds = xr.Dataset(
        {
            "time": ("sample", t),
            "displacement": ("sample", x),
            "force": ("sample", f),
            "diameter": ("sample", d),
        },
        coords={"particle_id": ("sample", ids)},
    )
    out = analyse_curves(ds)
    assert out.particle_id.values.tolist() == [1, 2, 3]
    np.testing.assert_allclose(out.crushing_force, [c[2] for c in CASES[:3]])
    np.testing.assert_allclose(out.E, [c[1] for c in CASES[:3]], rtol=0.05)
    assert out.E.attrs["units"] == "Pa" and (out.sudden_drop == 1).all()
