"""End to end: the concealed-effects study in miniature, the report, any subset of files."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from multiscale.diagnose import diagnose

STUDY = Path(__file__).resolve().parents[1] / "studies" / "concealed_effects"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"concealed_{name}", STUDY / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """Two blind folders (a hidden size effect, a null) with crushing tests only."""
    gen, run, score = _load("generate"), _load("run_blind"), _load("score")
    out = tmp_path_factory.mktemp("study")
    gen.generate(out, replicates=1, seed=7, mechanisms=("null", "size_effect"),
                 kinds=("crushing",), null_factor=1)
    run.run(out, workers=1, n_boot=19)
    return out, score.score(out)


def test_blind_run_names_the_hidden_mechanism_and_not_the_null(small_study):
    out, s = small_study
    truth = json.loads((out / "truth.json").read_text())
    assert not (out / "recordings" / "truth.json").exists()
    assert s["n_cases"] == 2
    assert s["confusion"]["size_effect"] == {"size_effect": 1}
    assert s["confusion"]["none"] == {"none": 1}
    case = next(k for k, v in truth.items() if v["mechanism"] == "size_effect")
    r = json.loads((out / "results" / f"{case}.json").read_text())
    lo, hi = r["intervals"]["size_exponent"]
    assert lo <= truth[case]["parameters"]["size_exponent"] <= hi
    assert r["fit_after"]["loglik"] > r["fit_before"]["loglik"]
    assert any(c["axis"] == "diameter" for c in r["located"])


def test_report_outputs(small_study, tmp_path):
    out, _ = small_study
    folder = sorted((out / "recordings").glob("case_*"))[0]
    rep = diagnose(folder, rng_seed=1, n_boot=5)
    js = rep.to_json_dict()
    for key in ("mechanism", "parameters", "intervals", "fit_before", "fit_after", "located"):
        assert key in js
    json.dumps(js)  # JSON-serialisable
    ds = rep.to_dataset()
    assert isinstance(ds, xr.Dataset) and "residual_before" in ds and "score" in ds
    ds.to_netcdf(tmp_path / "r.nc")
    assert rep.plot(tmp_path / "r.png").stat().st_size > 1000
    assert "mechanism" in rep.summary()


@pytest.mark.parametrize("kinds", [("fragments",), ("curves",), ("sieve",)])
def test_any_single_recording_kind_runs(tmp_path, kinds):
    gen = _load("generate")
    rng = np.random.default_rng(3)
    gen.write_case(tmp_path / "c", rng, "null", {}, kinds=kinds)
    rep = diagnose(tmp_path / "c", rng_seed=0, n_boot=3, k_folds=3)
    from multiscale.diagnose import CATALOGUE

    assert rep.mechanism == "none" or rep.mechanism in CATALOGUE
    assert {c["data"] for c in rep.candidates} == {
        {"fragments": "fragments", "curves": "curves", "sieve": "sieve"}[kinds[0]]}


def test_figure_labels_of_family_members_are_short():
    from multiscale.diagnose.covariates import identifier
    from multiscale.diagnose.report import _short_mechanism

    fam = identifier("sieve", "dmax_ratio", "strain_rate", "exponential")
    assert _short_mechanism(fam) == "dmax_ratio ~ strain_rate (exp)"
    assert _short_mechanism(f"secondary_breakage + {fam}") == \
        "secondary_breakage + dmax_ratio ~ strain_rate (exp)"
    assert _short_mechanism("size_effect") == "size_effect"
