"""Run the diagnosis blind on the cases of ``generate.py`` and score it against their truth.

The diagnosis reads only ``OUT/case_*/recordings`` (never ``truth.json``); the scoring then
compares the mechanisms it named (``mechanisms`` of the ``--json`` report, in order) with
the truth:

* a catalogue effect is named right when the diagnosis names that identifier in that
  recording kind;
* an unlisted covariate effect (``covariate_strength_scale`` / ``_shape`` /
  ``covariate_bed_stress``) is named right when the diagnosis names a covariate-family member
  on that recording kind, that covariate (its file column) and that parameter (``a``, ``b``,
  ``bed_stress``); *modelled* when, in addition, its AIC gain exceeds 2;
* a null case is a false positive when anything is named;
* for two-effect cases: both named, one, or none.

Prints one JSON object: counts, the confusion matrix (truth -> first name), the false-positive
rate, the interval coverage of the fitted parameters whose truth is comparable, and the
per-case table.

Usage::

    python studies/blind_world/generate.py OUT --seed 1
    python studies/blind_world/score.py OUT [--workers 2] [--n-boot 19] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings
from collections import Counter, defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

_FAMILY = {"covariate_strength_scale": "a", "covariate_strength_shape": "b",
           "covariate_bed_stress": "bed_stress"}
#: truth parameter names of catalogue effects -> the diagnosis's parameter names
_CATALOGUE_VALUE = {"size_effect": ("k", "size_exponent"), "fatigue": ("beta", "damage_rate"),
                    "non_breaking_fraction": ("phi", "fraction"),
                    "secondary_breakage": ("s", "rebreak_fraction"),
                    "wall_friction": ("muK", "janssen_coefficient")}


def _run_one(args) -> tuple[str, float]:
    case, n_boot, seed = args
    from multiscale.diagnose import diagnose

    out = Path(case) / "diagnosis.json"
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            report = diagnose(Path(case) / "recordings", rng_seed=seed, n_boot=n_boot)
        result = report.to_json_dict()
    except Exception as exc:  # a refusal or a bug is a result to score, not a crash
        result = {"error": f"{type(exc).__name__}: {exc}", "mechanisms": []}
    result["seconds"] = time.perf_counter() - t0
    out.write_text(json.dumps(result, default=float), encoding="utf-8")
    return Path(case).name, result["seconds"]


def run(out: Path, workers: int, n_boot: int, seed: int) -> None:
    cases = sorted(p for p in out.glob("case_*") if not (p / "diagnosis.json").exists())
    with ProcessPoolExecutor(workers) as pool:
        futures = [pool.submit(_run_one, (str(c), n_boot, seed)) for c in cases]
        for i, fut in enumerate(as_completed(futures), 1):
            name, sec = fut.result()
            print(f"[{i}/{len(cases)}] {name} {sec:.1f} s", flush=True)


def _matches(effect: dict, named: dict) -> bool:
    kind = effect["effect"]
    if kind in _FAMILY:
        p = named.get("parameters", {})
        return (named.get("identifier", "").startswith("covariate|")
                and named.get("data") == effect["recording"]
                and p.get("covariate") == effect["covariate"]
                and p.get("parameter") == _FAMILY[kind])
    return named.get("identifier") == kind and named.get("data") == effect["recording"]


def _label(named: dict) -> str:
    ident = named.get("identifier", named.get("mechanism", "?"))
    if ident.startswith("covariate|"):
        _, data, parameter, _, _ = ident.split("|")
        return {"a": "covariate_strength_scale", "b": "covariate_strength_shape",
                "bed_stress": "covariate_bed_stress"}.get(parameter, f"covariate_{parameter}")
    return ident


def _covered(effect: dict, named: dict) -> bool | None:
    """Truth inside the named mechanism's 95 % interval, or None when not comparable."""
    values, intervals = effect.get("values", {}), named.get("intervals", {})
    if effect["effect"] in _CATALOGUE_VALUE:
        truth_key, key = _CATALOGUE_VALUE[effect["effect"]]
        if truth_key in values and key in intervals:
            lo, hi = intervals[key]
            return lo <= values[truth_key] <= hi
        return None
    if effect["effect"] in _FAMILY and named.get("parameters", {}).get("form") == effect.get(
            "form") and effect.get("form") in ("power", "power_log"):
        k = values.get("k")
        key = "exponent"
        if k is not None and key in intervals:
            lo, hi = intervals[key]
            return lo <= k <= hi
    return None


def score(out: Path) -> dict:
    rows, confusion = [], defaultdict(Counter)
    null_fp = null_n = single_ok = single_n = unlisted_n = unlisted_modelled = 0
    double = Counter()
    coverage = []
    seconds = []
    for case in sorted(out.glob("case_*")):
        truth = json.loads((case / "truth.json").read_text())
        path = case / "diagnosis.json"
        if not path.exists():
            continue
        result = json.loads(path.read_text())
        seconds.append(result.get("seconds", math.nan))
        named = result.get("mechanisms", [])
        effects = truth["effects"]
        first = _label(named[0]) if named else "none"
        row = {"case": case.name, "truth": [e["effect"] for e in effects],
               "named": [_label(m) for m in named], "error": result.get("error")}
        if not effects:
            null_n += 1
            null_fp += bool(named)
            confusion["null"][first] += 1
        elif len(effects) == 1:
            e = effects[0]
            single_n += 1
            hit = any(_matches(e, m) for m in named[:1])
            single_ok += hit
            confusion[e["effect"]][first if not hit else e["effect"]] += 1
            if e["effect"] in _FAMILY:
                unlisted_n += 1
                m = next((m for m in named if _matches(e, m)), None)
                unlisted_modelled += bool(m is not None and -m.get("delta_aic", 0) > 2)
        else:
            hits = sum(any(_matches(e, m) for m in named) for e in effects)
            double[{2: "both", 1: "one", 0: "none"}[min(hits, 2)]] += 1
        for e in effects:
            m = next((m for m in named if _matches(e, m)), None)
            if m is not None:
                c = _covered(e, m)
                if c is not None:
                    coverage.append(c)
        rows.append(row)
    return {
        "cases": len(rows),
        "single_effect_named_right": f"{single_ok}/{single_n}",
        "null_false_positives": f"{null_fp}/{null_n}",
        "unlisted_effects_modelled": f"{unlisted_modelled}/{unlisted_n}",
        "two_effect_cases": dict(double),
        "interval_coverage": f"{sum(coverage)}/{len(coverage)}",
        "confusion": {k: dict(v) for k, v in sorted(confusion.items())},
        "seconds_median": sorted(seconds)[len(seconds) // 2] if seconds else None,
        "rows": rows,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path, help="the folder generate.py wrote")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--n-boot", type=int, default=19)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--score-only", action="store_true", help="do not run missing cases")
    p.add_argument("--json", type=Path, help="also write the score to this file")
    args = p.parse_args()
    if not args.score_only:
        run(args.out, args.workers, args.n_boot, args.seed)
    result = score(args.out)
    text = json.dumps(result, indent=1)
    if args.json:
        args.json.write_text(text, encoding="utf-8")
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
