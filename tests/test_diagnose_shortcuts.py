"""The diagnosis's caches and shortcuts give what the slow path gives, bit for bit.

Each shortcut of the speed-up (issue 15) is compared here with the computation it replaces:
the curves' stacked Levenberg-Marquardt and its Hertz shortcut against one curve fitted
alone at a time, the log-likelihood memo against a fresh evaluation, the sieve's kept
selection tables against a component without them, and scipy's inner methods against the
public ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from multiscale.diagnose import fitting
from multiscale.diagnose.curves import CurvesComponent
from multiscale.diagnose.locate import dirichlet_counts_term, dirichlet_multinomial_loglik
from multiscale.diagnose.run import build_components
from multiscale.recordings import read_recording_folder

PEPPERCORN = Path(__file__).resolve().parents[1] / "multiscale" / "data" / "recordings" / \
    "peppercorn"


@pytest.fixture(scope="module")
def components():
    return {c.kind: c for c in build_components(read_recording_folder(PEPPERCORN))}


def _one_curve_alone(comp: CurvesComponent, i: int, p_y: float):
    """The curve ``i`` fitted alone at ``p_y``: the slow path (no batch of several curves,
    no kept Hertz fit)."""
    alone = comp.subset([i])
    x0, e, r, _ = alone._fit_batch(alone._batches()[0], p_y)
    return x0[0], e[0], r[0]


def _thornton_curves(comp: CurvesComponent, p_y: float, seed: int) -> CurvesComponent:
    """The same particles with yielding curves (so that the Thornton fits differ)."""
    return comp.simulate(None, np.random.default_rng(seed), np.array([p_y]),
                         "elastoplastic_contact")


@pytest.mark.parametrize("p_y", [np.inf, 3e6, 3e7, 8e7, 1.2e8, 3e8, 1e9, 1e10])
def test_curves_batch_and_hertz_shortcut_equal_one_curve_alone(components, p_y):
    base = components["curves"]
    for comp in (base, _thornton_curves(base, 1e8, 1), base.simulate(None,
                                                                     np.random.default_rng(2))):
        comp._fit_curves(np.inf)  # the Hertz fit kept: the shortcut is taken where it may
        fast = comp._fit_curves(p_y)
        for i in range(comp.n_units):
            x0, e, r = _one_curve_alone(comp, i, p_y)
            assert fast[i][0] == x0 and fast[i][1] == e
            assert np.array_equal(fast[i][2], r)


def test_curves_shortcut_is_taken_above_every_bound(components, monkeypatch):
    """Above every curve's bound no Thornton fit runs (the Hertz result is returned); below
    the smallest bound every curve is fitted again."""
    import multiscale.diagnose.curves as curves

    comp = components["curves"].simulate(None, np.random.default_rng(5))
    hertz = comp._fit_curves(np.inf)
    bound = np.concatenate([h[3] for h in comp._hertz])
    calls = []
    real = curves._fit_contact
    monkeypatch.setattr(curves, "_fit_contact",
                        lambda delta, *a, **k: calls.append(len(delta)) or real(delta, *a, **k))
    high = comp._fit_curves(float(bound.max()) * 1.01)
    assert calls == []
    assert all(np.array_equal(h[2], t[2]) for h, t in zip(hertz, high, strict=True))
    comp._fit_curves(float(bound.min()) * 0.5)
    assert sum(calls) == comp.n_units


def test_loglik_memo_returns_a_fresh_evaluation(components):
    comp = components["crushing"]
    base = comp.base_start()
    for mech, ext in ((None, np.zeros(0)), ("size_effect", np.array([0.7]))):
        first = fitting.loglik(comp, base, ext, mech)
        again = fitting.loglik(comp, base, ext, mech)
        assert again is first  # from memory
        assert np.array_equal(first, comp.loglik(base, ext, mech))
    other = fitting.loglik(comp, base * 1.01, np.zeros(0), None)
    assert np.array_equal(other, comp.loglik(base * 1.01, np.zeros(0), None))
    # a simulated component (same attributes, new data) is a different key
    sim = comp.simulate(base, np.random.default_rng(0))
    assert np.array_equal(fitting.loglik(sim, base, np.zeros(0), None),
                          sim.loglik(base, np.zeros(0), None))


def test_sieve_loglik_is_pure_its_kept_models_and_tables_equal_fresh_ones(components):
    """A cut model is built at the cut asked for (not at the first cut of its nanometre, as
    before 2026-12-22), so the likelihood is a function of its arguments alone: after any
    other evaluations it equals a fresh component's, and the fit's memory may answer it."""
    comp = components["sieve"]
    assert getattr(comp, "pure_loglik", True)
    base = comp.base_start()
    fresh = type(comp).__new__(type(comp))
    fresh.__dict__.update(comp.__dict__)
    from multiscale.diagnose.sieve import _GridSelection

    fresh._selection = _GridSelection(comp._selection.d_ref)  # no kept table
    fresh._models = {}
    rng = np.random.default_rng(0)
    finest = float(comp.apertures[-2])
    for mech in ("secondary_breakage", "fines_truncation",
                 "secondary_breakage + fines_truncation"):
        for _ in range(5):
            b = base * np.exp(rng.normal(0, 0.1, base.size))
            d_cut = rng.uniform(0.1, 0.9) * finest
            ext = {"secondary_breakage": [rng.uniform(0, 1)], "fines_truncation": [d_cut],
                   "secondary_breakage + fines_truncation": [rng.uniform(0, 1), d_cut]}[mech]
            ext = np.array(ext)
            # cuts a fraction of a nanometre away, asked for first, leave this one alone
            if "fines" in mech:
                for dd in (-3e-10, 2e-10):
                    comp.loglik(b, np.concatenate([ext[:-1], [d_cut + dd]]), mech)
            comp.loglik(b, ext, mech)  # fills the kept tables and models
            assert np.array_equal(comp.loglik(b, ext, mech), fresh.loglik(b, ext, mech))
            fresh._models = {}
            first = fitting.loglik(comp, b, ext, mech)
            assert fitting.loglik(comp, b, ext, mech) is first


def test_dirichlet_counts_term_equals_inline():
    rng = np.random.default_rng(3)
    counts = rng.dirichlet(np.ones(6), size=4) * 1000.0
    probs = rng.dirichlet(np.ones(6), size=4)
    term = dirichlet_counts_term(counts)
    assert np.array_equal(dirichlet_multinomial_loglik(counts, probs, 50.0, term),
                          dirichlet_multinomial_loglik(counts, probs, 50.0))


@pytest.mark.parametrize("mech", [None, "bimodal_breakage"])
def test_compiled_fragments_likelihood_equals_the_scipy_formula(components, mech):
    """The kernel (multiscale/diagnose/_fragments_kernel.py) against the density, the
    normaliser and scipy's Poisson, as the likelihood was computed with numpy (2026-12-21),
    on the recorded fragments and on a simulated set."""
    comp = components["fragments"]
    rng = np.random.default_rng(5)
    sims = [comp, comp.simulate(comp.base_start(), rng)]
    for sim in sims:
        for _ in range(20):
            base = np.array([rng.uniform(0.3, 12.0)])
            ext = np.array([rng.uniform(0, 0.5), rng.uniform(0.3, 12.0)]) if mech else \
                np.zeros(0)
            ld = sim._log_density(base, ext, mech, sim.x, sim.x_det[sim.unit])
            ld = np.where(np.isfinite(ld), ld, -1e300)
            sizes = np.bincount(sim.unit, weights=ld, minlength=sim.n_units)
            mu = np.maximum(sim.expected_count(base, ext, mech), 1e-12)
            ref = sizes + stats.poisson.logpmf(sim.n_small, mu)
            np.testing.assert_allclose(sim.loglik(base, ext, mech), ref, rtol=1e-13,
                                       atol=1e-12)
