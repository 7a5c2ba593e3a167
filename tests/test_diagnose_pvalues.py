"""The diagnosis's scipy.stats-free functions (multiscale/diagnose/pvalues.py, the standard
strength forms of multiscale/diagnose/crushing.py) against scipy.stats, bit for bit but the
log-logistic survival (exact where scipy's fisk formula loses digits), and a whole diagnosis
that does not import scipy.stats (issue 15: its import is 0.4 s of 5)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from multiscale.comminution.strength import make_strength
from multiscale.diagnose import pvalues
from multiscale.diagnose.crushing import _standard_cdf, _standard_logpdf_logsf, _standard_ppf

PEPPERCORN = Path(__file__).resolve().parents[1] / "multiscale" / "data" / "recordings" / \
    "peppercorn"
_FROZEN = {"logistic": stats.fisk(c=1.0, scale=1.0), "weibull": stats.weibull_min(c=1.0)}
_EDGES = [0.0, -1.0, np.inf, np.nan, 5e-324, 1.7e308]


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.floats(-40.0, 40.0), min_size=1, max_size=30))
def test_normal_functions_equal_scipy(xs):
    x = np.array(xs)
    q = np.clip(np.abs(x) / 40.0, 0.0, 1.0)
    assert _same(pvalues.norm_cdf(x), stats.norm.cdf(x))
    assert _same(pvalues.norm_sf(x), stats.norm.sf(x))
    assert _same(pvalues.norm_ppf(q), stats.norm.ppf(q))
    assert _same(pvalues.norm_isf(q), stats.norm.isf(q))
    assert pvalues.norm_sf(abs(xs[0])) == stats.norm.sf(abs(xs[0]))


@settings(max_examples=80, deadline=None)
@given(st.floats(0.0, 2000.0), st.integers(1, 12), st.floats(1e-6, 1 - 1e-6),
       st.floats(-50.0, 50.0), st.integers(1, 400))
def test_chi2_and_t_equal_scipy(g, df, level, x, dof):
    assert pvalues.chi2_logsf(g, df) == float(stats.chi2.logsf(g, df))
    assert pvalues.chi2_ppf(level, df) == float(stats.chi2.ppf(level, df))
    assert pvalues.t_sf(x, dof) == stats.t.sf(x, dof)


def test_chi2_quantile_outside_zero_one_is_an_error():
    with pytest.raises(ValueError, match="quantile level"):
        pvalues.chi2_ppf(1.0, 1)


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(4, 80), st.booleans())
def test_spearman_equals_scipy(seed, n, ties):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n)
    y = 0.4 * x + rng.normal(size=n)
    if ties:  # tie groups in both, as a covariate of a few levels has
        x = np.round(x * 2) / 2
        y = np.round(y * 3) / 3
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return
    rho, p = stats.spearmanr(x, y)
    assert pvalues.spearman(x, y) == (float(rho), float(p))


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["logistic", "weibull"]),
       st.integers(1, 60), st.lists(st.sampled_from(_EDGES), max_size=4))
def test_standard_strength_forms_equal_scipy(seed, form, n, edges):
    """cdf, ppf, logpdf and logsf of fisk(c=1) / weibull_min(c=1), inside the support and
    at and beyond its ends; the log-logistic logsf inside the support against scipy's
    logistic logsf at ``ln t`` (``log_expit``), since fisk's own formula loses digits there
    (test_log_logistic_survival_is_exact_far_in_the_tail)."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([np.exp(rng.normal(0.0, 4.0, n)), edges])
    rng.shuffle(t)
    frozen = _FROZEN[form]
    with np.errstate(all="ignore"):
        lp, ls = _standard_logpdf_logsf(form, t)
        assert _same(lp, frozen.logpdf(t))
        if form == "weibull":
            assert _same(ls, frozen.logsf(t))
        else:
            inside = (t > 0.0) & (t < np.inf)
            assert _same(ls[~inside], frozen.logsf(t[~inside]))
            np.testing.assert_allclose(ls[inside], stats.logistic.logsf(np.log(t[inside])),
                                       rtol=1e-13, atol=0.0)
        assert _same(_standard_cdf(form, t), frozen.cdf(t))
        q = np.concatenate([rng.random(n), [0.0, 1.0, 1.5, -0.5, np.nan][:len(edges) + 1]])
        assert _same(_standard_ppf(form, q), frozen.ppf(q))


def test_log_logistic_survival_is_exact_far_in_the_tail():
    """``ln(1 - P(t)) = -ln(1 + t)`` of the standard log-logistic form where scipy's
    ``fisk.logsf`` (``log1p(-(1 + 1/t)^-1)``) is off from ``t ~ 1e7`` and ``-inf`` from
    ``t = 1e16``: against the logistic logsf at ``ln t``, which has no cancellation."""
    t = np.array([1e7, 1e12, 1e15, 1e16, 1e20, 1e100, 1e300])
    _, ls = _standard_logpdf_logsf("logistic", t)
    with np.errstate(divide="ignore"):
        assert np.isneginf(_FROZEN["logistic"].logsf(1e16))  # what the test guards against
    np.testing.assert_allclose(ls, stats.logistic.logsf(np.log(t)), rtol=4e-16, atol=0.0)


@pytest.mark.parametrize("form", ["logistic", "weibull", "lognormal"])
def test_strength_quantile_equals_the_closed_form_and_scipy(form):
    """The quantile against the closed form of each form (``1 - q`` is exact near 1) and
    against scipy.stats where scipy's own formula (``1/q - 1`` for the log-logistic) loses
    no digits."""
    a, b = (40.0, 3.0) if form != "lognormal" else (3.5, 0.4)
    dist = make_strength(form, a, b)
    q = np.linspace(1e-6, 1 - 1e-6, 301)
    closed = {"logistic": a * (q / (1 - q)) ** (1 / b),
              "weibull": a * (-np.log1p(-q)) ** (1 / b),
              "lognormal": np.exp(a + b * stats.norm.ppf(q))}[form]
    np.testing.assert_allclose(dist.ppf(q), closed, rtol=2e-15 * 8, atol=0.0)
    mid = (q > 1e-3) & (q < 1 - 1e-3)
    np.testing.assert_allclose(dist.ppf(q[mid]), dist.scipy().ppf(q[mid]), rtol=2e-14)
    assert dist.ppf(0.0) == 0.0 and dist.ppf(1.0) == np.inf


def test_a_whole_diagnosis_does_not_import_scipy_stats():
    """The built-in folder's diagnosis in a fresh interpreter: mechanisms found, and
    scipy.stats never imported."""
    code = ("import json, sys, warnings\n"
            "warnings.simplefilter('ignore')\n"
            "from multiscale.diagnose import diagnose\n"
            f"rep = diagnose({str(PEPPERCORN)!r})\n"
            "print(json.dumps({'stats': 'scipy.stats' in sys.modules,"
            " 'mechanisms': [m['mechanism'] for m in rep.to_json_dict()['mechanisms']]}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=600)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["mechanisms"], "the built-in folder's diagnosis finds its hidden effect"
    assert not got["stats"]
