"""Mechanism catalogue and components: nesting, the PBM stage, densities, recovery."""

import numpy as np
import pytest
from scipy import integrate

from multiscale.comminution.breakage import BreakageFunction
from multiscale.comminution.strength import make_strength
from multiscale.curves import effective_modulus, hertz_force
from multiscale.diagnose import CATALOGUE, fitting
from multiscale.diagnose._sieve_kernels import _stage
from multiscale.diagnose.covariates import resolve
from multiscale.diagnose.crushing import CrushingComponent
from multiscale.diagnose.curves import CurvesComponent, contact_force
from multiscale.diagnose.fragments import FragmentsComponent, _power_integral
from multiscale.diagnose.sieve import _LOST_FLOOR, SieveComponent
from multiscale.sieves import DEFAULT_APERTURES, sieve_analysis
from pbm.compression import CompressionModel
from pbm.grid import SizeGrid
from pbm.stress import StressPath

REQUIRED = {"size_effect", "fatigue", "fines_truncation", "secondary_breakage",
            "non_breaking_fraction", "wall_friction", "bimodal_breakage", "elastoplastic_contact"}


def test_catalogue_has_the_required_identifiers_and_valid_parameters():
    assert REQUIRED <= set(CATALOGUE)
    for m in CATALOGUE.values():
        assert m.signature and m.data
        for p in m.parameters:
            assert p.lower <= p.null <= p.upper and p.lower < p.upper


def _crushing(rng, n=100, k=0.0):
    d = rng.uniform(3.4e-3, 5.4e-3, n)
    dist = make_strength("logistic", 56.44, 3.57, size_exponent=k,
                         reference_diameter=float(np.median(d)) if k else None)
    f = dist.sample(rng, n, d)
    broken = np.ones(n, dtype=int)
    broken[:5] = 0
    f[:5] = np.minimum(f[:5], 40.0)
    pre = np.where(np.arange(n) % 2 == 0, 20.0, 0.0)
    return CrushingComponent(f, d, broken, {"preload": pre, "preload_cycles": pre / 2})


def _fragments(rng, n=10, c=2.71):
    bf = BreakageFunction(c, 0.63)
    pid, dp, size = [], [], []
    for i in range(n):
        d = rng.uniform(3.4e-3, 5.4e-3)
        frag, _ = bf.fragments(rng, d, 0.2e-3)
        pid += [i] * frag.size
        dp += [d] * frag.size
        size += list(frag)
    return FragmentsComponent(np.array(pid), np.array(dp), np.array(size))


def _sieve(rng, breakage=None):
    ap = np.asarray(DEFAULT_APERTURES)
    before = []
    for _ in range(6):
        d = rng.uniform(3.34e-3, 5.15e-3, 100)
        before.append(sieve_analysis(d, 1100 * np.pi / 6 * d**3, apertures=ap)
                      ["mass_retained"].values)
    before = np.array(before)
    after = before * 0.9
    after[:, -3:] += before.sum(axis=1, keepdims=True) * 0.1 / 3
    layer = np.tile([1.0, 2.0, 3.0], 2)
    return SieveComponent(ap, before, after, {"layer": layer}, {}, None, 6.5e5,
                          breakage_fixed=breakage is not None,
                          **({"c0": breakage[0], "dmax_ratio": breakage[1]} if breakage else {}))


@pytest.mark.parametrize("maker", ["crushing", "fragments", "sieve"])
def test_every_mechanism_at_its_null_is_the_base_model(maker):
    rng = np.random.default_rng(2)
    comp = {"crushing": _crushing, "fragments": _fragments, "sieve": _sieve}[maker](rng)
    base = comp.base_start()
    l0 = comp.loglik(base, np.zeros(0), None)
    for mech, reason in comp.candidates().items():
        if reason is not None:
            continue
        null = np.array([p.null for p in resolve(mech).parameters])
        if mech == "bimodal_breakage":
            null = np.array([0.0, 1.3])  # w = 0: any chip exponent is the base
        np.testing.assert_allclose(comp.loglik(base, null, mech), l0, rtol=1e-10, atol=1e-9)


def test_one_stage_update_equals_the_pbm():
    rng = np.random.default_rng(3)
    grid = SizeGrid.sieves(DEFAULT_APERTURES)
    from multiscale.comminution.selection import Selection

    model = CompressionModel(grid, Selection(make_strength("logistic", 56.44, 3.57)),
                             BreakageFunction(2.71, 0.63))
    feed = rng.uniform(0, 1, (3, grid.n_classes + 1))
    feed[:, -1] = 0
    path = StressPath(np.array([5e-3]), np.array([7e5]))
    table = model.table(path)
    ours = np.empty_like(feed)  # the stage the sieve component computes, no secondary
    _stage(feed, np.ascontiguousarray(model.matrix)[None], np.repeat(table, 3, axis=0), -1.0,
           False, _LOST_FLOOR, ours, np.empty((3, feed.shape[1] + 1)), np.empty_like(feed))
    for i in range(3):
        np.testing.assert_allclose(ours[i], model.predict(feed[i], path).mass[-1], rtol=1e-12,
                                   atol=1e-15)
    # mass is kept by the stage (columns of the breakage matrix sum to one)
    np.testing.assert_allclose(ours.sum(axis=1), feed.sum(axis=1), rtol=1e-12)


def test_fragment_number_density_integrates_to_one():
    comp = _fragments(np.random.default_rng(4))
    x_det = np.array([0.07])
    for base, ext, mech in ((np.array([2.71]), np.zeros(0), None),
                            (np.array([3.5]), np.array([0.3, 0.9]), "bimodal_breakage")):
        val, _ = integrate.quad(lambda x, b=base, e=ext, m=mech: np.exp(
            comp._log_density(b, e, m, np.array([x]), x_det))[0], 0.07, 1.0, limit=200)
        assert np.isclose(val, 1.0, rtol=1e-6)
    assert np.isclose(_power_integral(-1.0, np.array([0.5]))[0], np.log(2))


def test_fragment_base_recovers_c_from_the_package_sampler():
    comp = _fragments(np.random.default_rng(5), n=20)
    f0 = fitting.fit(comp)
    assert abs(f0.base[0] - 2.71) < 0.25


def test_contact_force_is_hertz_below_yield_and_continuous():
    d, e = 4.4e-3, 0.54e9
    e_star = effective_modulus(e)
    delta = np.linspace(0, 0.3e-3, 400)
    np.testing.assert_allclose(contact_force(delta, d, e_star), hertz_force(delta, d, e),
                               rtol=1e-12)
    p_y = 60e6
    f = contact_force(delta, d, e_star, p_y)
    assert np.all(f <= hertz_force(delta, d, e) * (1 + 1e-12))
    assert np.max(np.abs(np.diff(f))) < 2 * np.max(np.diff(hertz_force(delta, d, e)))


def test_size_effect_recovered_with_a_covering_interval():
    rng = np.random.default_rng(6)
    comp = _crushing(rng, n=200, k=2.0)
    f0 = fitting.fit(comp)
    f1 = fitting.fit(comp, "size_effect", start=f0.base)
    g, t = fitting.score(f0, f1)
    assert g > 15
    lo, hi = fitting.profile_interval(comp, f1, 0)
    assert lo < f1.ext[0] < hi and lo < 2.0 < hi


def test_curves_component_detects_plastic_yield():
    rng = np.random.default_rng(7)
    curves = []
    for p_y in (None,) * 0 + (60e6,) * 4:
        d = rng.uniform(3.4e-3, 5.4e-3)
        x = np.arange(0, 0.2e-3 + 0.5e-3, 2e-6)
        delta = np.clip(x - 0.2e-3, 0, None)
        f = contact_force(delta, d, effective_modulus(0.54e9), p_y)
        k = int(np.argmax(f >= 50.0))
        f = f[: k + 40]
        f[k + 1:] = 10.0
        f = f + rng.normal(0, 0.02, f.size)
        curves.append({"displacement": x[: f.size], "force": f, "diameter": d})
    comp = CurvesComponent(curves)
    assert comp.n_units == 4
    f0 = fitting.fit(comp)
    f1 = fitting.fit(comp, "elastoplastic_contact")
    assert fitting.score(f0, f1)[0] > 50
    assert 40e6 < f1.ext[0] < 90e6


def _bimodal_world(rng, w, c, c_f, n=30):
    """Fragments drawn from the component's own bimodal law (counts Poisson, sizes by CDF)."""
    comp = _fragments(rng, n=n, c=c)
    base, ext = np.array([c]), np.array([w, c_f])
    counts = rng.poisson(comp.expected_count(base, ext, "bimodal_breakage"))
    xs, units = [], []
    for u in range(comp.n_units):
        grid = np.geomspace(comp.x_det[u], 1.0, 400)
        cdf = comp._cdf(base, ext, "bimodal_breakage", grid, np.full(grid.size, comp.x_det[u]))
        xs.append(np.interp(rng.random(counts[u]), cdf, grid))
        units.append(np.full(counts[u], u))
    comp.x, comp.unit, comp.n_small = np.concatenate(xs), np.concatenate(units), counts
    return comp


def test_bimodal_intervals_cover_the_truth_without_label_switching():
    w, c, c_f = 0.25, 2.71, 1.0
    covered = 0
    for seed in range(4):
        comp = _bimodal_world(np.random.default_rng(100 + seed), w, c, c_f)
        f1 = fitting.fit(comp, "bimodal_breakage")
        # the chip mode is the finer, minor one (label switching gives w ~ 0.75, c ~ 1)
        assert f1.ext[0] < 0.5 and f1.base[0] > f1.ext[1]
        iv_w = fitting.profile_interval(comp, f1, 0)
        iv_cf = fitting.profile_interval(comp, f1, 1)
        covered += iv_w[0] <= w <= iv_w[1] and iv_cf[0] <= c_f <= iv_cf[1]
    assert covered >= 3


@pytest.mark.slow
def test_yield_pressure_is_unbiased_and_its_curve_bootstrap_interval_covers():
    """Off-grid contact points and diameters rounded to 0.01 mm, as recorded."""
    p_y, covered = 60e6, 0
    for seed in range(3):
        rng = np.random.default_rng(200 + seed)
        curves = []
        for _ in range(6):
            d = rng.uniform(3.4e-3, 5.4e-3)
            contact = 0.2e-3 + rng.uniform(0, 2e-6)
            x = np.arange(0, contact + 0.6e-3, 2e-6)
            f = contact_force(x - contact, d, effective_modulus(0.54e9 * rng.uniform(0.9, 1.1)),
                              p_y)
            k = int(np.argmax(f >= rng.uniform(40.0, 70.0)))
            f = f[: k + 40]
            f[k + 1:] = 10.0
            f = np.round(f + rng.normal(0, 0.02, f.size), 3)
            curves.append({"displacement": x[: f.size], "force": f,
                           "diameter": round(d * 1e3, 2) * 1e-3})
        comp = CurvesComponent(curves)
        f1 = fitting.fit(comp, "elastoplastic_contact")
        assert abs(f1.ext[0] / p_y - 1) < 3e-3  # the fixed Hertz contact point gave ~1 %
        lo, hi = fitting.unit_bootstrap_interval(comp, f1, rng, n_boot=20)[0]
        covered += lo <= p_y <= hi
    assert covered >= 2
