"""Breakage function B = (d_f/d_max)^c (Eqs 4-7), its fits and the fragment sampler."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from multiscale.comminution.breakage import (
    BreakageFunction,
    fit_breakage,
    fit_c,
    normalised_mass,
    relative_mass,
)
from multiscale.errors import MultiscaleError


def _pooled_sup_distance(bf, rng, d_p, d_min, n_parents):
    """Sup distance between the pooled mass-weighted CDF of d/d_max (fines below x_min
    included) and B(x) = x^c, and Kish's effective sample size of the fragment masses."""
    xs, vs, fines, total = [], [], 0.0, 0.0
    d_max = bf.dmax_ratio * d_p
    for _ in range(n_parents):
        d, f = bf.fragments(rng, d_p, d_min)
        v = math.pi / 6 * d**3
        xs.append(d / d_max)
        vs.append(v)
        fines += f
        total += v.sum() + f
    x, v = np.concatenate(xs), np.concatenate(vs)
    order = np.argsort(x)
    x, v = x[order], v[order]
    upper = (fines + np.cumsum(v)) / total
    lower = upper - v / total
    target = x**bf.c
    sup = max(np.max(np.abs(upper - target)), np.max(np.abs(lower - target)))
    return sup, v.sum() ** 2 / np.sum(v**2), fines / total


def test_cumulative_is_eq4():
    bf = BreakageFunction(2.71, 0.7)
    x = np.array([-0.5, 0.0, 0.3, 1.0, 2.0])
    np.testing.assert_allclose(bf.cumulative(x), [0.0, 0.0, 0.3**2.71, 1.0, 1.0])


def test_eqs_5_to_7():
    feret = np.array([2.0, 1.0, 1.0])
    np.testing.assert_allclose(relative_mass(feret, 2.0), [1.0, 0.125, 0.125])
    np.testing.assert_allclose(normalised_mass(feret, 2.0), np.array([8, 1, 1]) / 10)
    assert normalised_mass(feret).sum() == pytest.approx(1.0)


@given(sizes=st.lists(st.floats(0.01, 5.0), min_size=2, max_size=60),)
@example(sizes=[5.0, 2.84375, 3.828125, 4.875])  # two minima; the search had the worse
def test_fit_c_is_least_squares_on_cumulative_normalised_mass(sizes):
    """fit_c minimises sum (x_i^c - M_i)^2 over distinct sizes (Fig 6), M_i the cumulative
    normalised mass (Eq 7) at x_i = d_i/d_max: compare with a dense grid search."""
    sizes = np.asarray(sizes)
    assume(np.unique(sizes).size >= 2)
    c, r2 = fit_c(sizes)
    distinct = np.unique(sizes)
    m = normalised_mass(sizes)
    cum = np.array([m[sizes <= d].sum() for d in distinct])
    x = distinct / distinct.max()

    def sse(g):
        return np.sum((x**g - cum) ** 2)

    grid = np.geomspace(1e-3, 1e3, 4001)
    best = min(sse(g) for g in grid)
    assert sse(c) <= best + 1e-12
    ss_tot = np.sum((cum - cum.mean()) ** 2)
    assert r2 == pytest.approx(1 - sse(c) / ss_tot, rel=1e-9, abs=1e-12)


def test_fit_c_examples():
    # the paper's Fig 5 peppercorn: 4 nearly equal fragments and a small one -> large c
    c_pep, r2_pep = fit_c([2.0, 2.05, 1.95, 2.02, 1.0])
    assert c_pep > 4 and r2_pep > 0.9
    # many small fragments beside a few large ones (cane sugar-like) -> small c
    sizes = np.concatenate([[1.0, 0.8, 0.6], np.linspace(0.05, 0.3, 25)])
    c_sugar, _ = fit_c(sizes)
    assert c_sugar < c_pep
    with pytest.raises(MultiscaleError):
        fit_c([1.0, 1.0, 1.0])


def test_fit_breakage_summary_and_dmax_ratio():
    pid = np.array([1, 1, 1, 2, 2, 2, 2, 3, 3])
    d_p = np.array([4.3, 4.3, 4.3, 4.0, 4.0, 4.0, 4.0, 3.9, 3.9]) * 1e-3
    size = np.array([2.0, 1.5, 0.5, 2.0, 2.0, 1.9, 1.0, 1.0, 1.0]) * 1e-3
    fit = fit_breakage(pid, d_p, size)
    assert list(fit.particle_id) == [1, 2]
    assert fit.skipped == (3,)
    for p, c in zip(fit.particle_id, fit.c, strict=True):
        assert c == pytest.approx(fit_c(size[pid == p])[0])
    assert fit.c_range == (fit.c.min(), fit.c.max())
    assert fit.c_mean == pytest.approx(fit.c.mean())
    # sphere-equivalent ratio: the largest normalised mass^(1/3)
    m1 = normalised_mass(size[pid == 1]).max()
    assert fit.dmax_ratio[0] == pytest.approx(m1 ** (1 / 3))
    bf = fit.function
    assert bf.c == pytest.approx(fit.c_mean)
    assert 0 < bf.dmax_ratio <= 1


@given(
    c=st.floats(0.3, 15.0),
    ratio=st.floats(0.2, 1.0),
    d_p=st.floats(1e-4, 2e-2),
    d_min_rel=st.floats(0.005, 1.2),
    seed=st.integers(0, 2**32 - 1),
)
def test_sampler_conserves_volume_and_bounds(c, ratio, d_p, d_min_rel, seed):
    bf = BreakageFunction(c, ratio)
    d_min = d_min_rel * d_p
    d_max = ratio * d_p
    assume(bf.expected_fragment_count(d_min / d_max) < 5000)
    d, fines = bf.fragments(np.random.default_rng(seed), d_p, d_min)
    v_parent = math.pi / 6 * d_p**3
    assert fines >= 0
    assert abs(np.sum(math.pi / 6 * d**3) + fines - v_parent) <= 1e-12 * v_parent
    assert np.all(d >= d_min)
    assert np.all(d <= d_max)
    if d_min > d_max:
        assert d.size == 0 and fines == v_parent


@pytest.mark.parametrize("c", [1.5, 2.71, 4.54])
def test_pooled_mass_follows_B_many_fragments(c):
    """Small largest-fragment volume (dmax_ratio 0.3, r^3 = 0.027): the pooled mass CDF of
    d/d_max equals x^c within the 1 % Kolmogorov bound 1.63/sqrt(n_eff), n_eff = Kish's
    effective number of mass-weighted fragments (conservative: fragments of one parent
    tile its mass, which is less variable than independent draws). Fines = B(x_min).
    """
    bf = BreakageFunction(c, 0.3)
    d_p, d_min = 1e-3, 0.05e-3
    sup, n_eff, fines = _pooled_sup_distance(bf, np.random.default_rng(4), d_p, d_min, 400)
    assert sup <= 1.63 / math.sqrt(n_eff), (sup, n_eff)
    x_min = d_min / (0.3 * d_p)
    assert fines == pytest.approx(x_min**c, rel=0.05, abs=1e-6)


@pytest.mark.parametrize("c, ratio", [(6.38, 0.75), (2.71, 0.77), (4.54, 0.67)])
def test_pooled_mass_follows_B_paper_materials(c, ratio):
    """With the paper's few large fragments the mass-space tiling cannot follow the smooth
    x^c exactly (a set of a few spheres that conserves volume has a step-function CDF; the
    largest fragment alone is up to r^3 = dmax_ratio^3 of the mass). Measured sup distances
    (1000-4000 parents): 0.011 (c 6.38, r^3 0.23), 0.037 (c 6.38, r^3 0.42), 0.025 (c 4.54,
    r^3 0.30), 0.065 (c 2.71, r^3 0.46), 0.0015-0.002 (r^3 0.027). Asserted: sup <= 0.2 r^3
    + 1.63/sqrt(n_eff), the documented accuracy of the sampler (the breakage module
    docstring) plus the 1 % Kolmogorov allowance.
    """
    bf = BreakageFunction(c, ratio)
    sup, n_eff, _ = _pooled_sup_distance(bf, np.random.default_rng(8), 2e-3, 0.02e-3, 1000)
    assert sup <= 0.2 * ratio**3 + 1.63 / math.sqrt(n_eff), (sup, n_eff)


def test_sampler_counts_match_expectation_and_paper():
    """Fragment counts: mean close to expected_fragment_count; Table 5 mean c with the
    data's dmax_ratio estimates gives counts inside the paper's observed ranges."""
    rng = np.random.default_rng(12)
    for c, ratio, d_p, d_min, (lo, hi) in [(6.38, 0.75, 4.3e-3, 0.05e-3, (3, 5)),
                                           (2.71, 0.77, 1.6e-3, 0.03e-3, (21, 65)),
                                           (4.54, 0.67, 2.02e-3, 0.03e-3, (8, 111))]:
        bf = BreakageFunction(c, ratio)
        counts = np.array([bf.fragments(rng, d_p, d_min)[0].size for _ in range(300)])
        expected = bf.expected_fragment_count(d_min / (ratio * d_p))
        assert abs(counts.mean() - expected) <= 0.1 * expected + 1
        assert lo <= np.median(counts) <= hi


def test_sampler_rejects_bad_input():
    bf = BreakageFunction(2.0, 0.5)
    rng = np.random.default_rng(0)
    with pytest.raises(MultiscaleError):
        bf.fragments(rng, 1e-3, 0.0)
    with pytest.raises(MultiscaleError):
        bf.fragments(rng, -1e-3, 1e-4)
    with pytest.raises(MultiscaleError):
        bf.fragments(rng, 1e-3, 1e-9)  # ~1e9 fragments
    with pytest.raises(MultiscaleError):
        BreakageFunction(0.0, 0.5)
    with pytest.raises(MultiscaleError):
        BreakageFunction(2.0, 1.5)


def test_dmax_ratio_samples_drawn_per_parent():
    bf = BreakageFunction(4.0, 0.6, dmax_ratio_samples=(0.5, 0.9))
    rng = np.random.default_rng(3)
    largest = [bf.fragments(rng, 1e-3, 0.1e-3)[0].max() for _ in range(200)]
    assert max(largest) > 0.6e-3  # some parents use 0.9
    assert min(largest) <= 0.5e-3  # some use 0.5
