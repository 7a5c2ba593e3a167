"""Score a blind run against the truth: confusion matrix, false positives, coverage.

The only script that reads ``truth.json``.  Prints (and with ``--json`` writes) the confusion
matrix true x named (null and none included), the rate of correct names on the mechanism
cases, the false-positive rate on null cases, and how often the 95 % interval of the named
mechanism's parameter covers the true value (when the name is right).

Usage::

    python studies/concealed_effects/score.py STUDY [--json SCORES.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def score(study: Path) -> dict:
    truth = json.loads((study / "truth.json").read_text(encoding="utf-8"))
    rows: dict[str, dict[str, int]] = {}
    covered, coverable = {}, {}
    seconds = []
    for case, t in sorted(truth.items()):
        path = study / "results" / f"{case}.json"
        if not path.is_file():
            continue
        r = json.loads(path.read_text(encoding="utf-8"))
        seconds.append(r.get("seconds", float("nan")))
        true = t["mechanism"] if t["mechanism"] != "null" else "none"
        named = r["mechanism"]
        rows.setdefault(true, {})
        rows[true][named] = rows[true].get(named, 0) + 1
        if named == true and true != "none":
            for name, value in t["parameters"].items():
                lo, hi = r["intervals"].get(name, (None, None))
                key = f"{true}.{name}"
                coverable[key] = coverable.get(key, 0) + 1
                if lo is not None and hi is not None and lo <= value <= hi:
                    covered[key] = covered.get(key, 0) + 1
    mech_cases = sum(sum(v.values()) for k, v in rows.items() if k != "none")
    correct = sum(v.get(k, 0) for k, v in rows.items() if k != "none")
    nulls = sum(rows.get("none", {}).values())
    false_pos = nulls - rows.get("none", {}).get("none", 0)
    return {
        "confusion": rows,
        "n_cases": mech_cases + nulls,
        "correct_rate": correct / mech_cases if mech_cases else float("nan"),
        "correct": correct, "mechanism_cases": mech_cases,
        "false_positive_rate": false_pos / nulls if nulls else float("nan"),
        "false_positives": false_pos, "null_cases": nulls,
        "coverage": {k: {"covered": covered.get(k, 0), "of": n, "rate": covered.get(k, 0) / n}
                     for k, n in sorted(coverable.items())},
        "seconds_per_case": sum(seconds) / len(seconds) if seconds else float("nan"),
    }


def format_scores(s: dict) -> str:
    labels = sorted({*s["confusion"], *(n for v in s["confusion"].values() for n in v)},
                    key=lambda x: (x == "none", x))
    width = max(len(x) for x in labels) + 1
    lines = ["confusion matrix (rows: true, columns: named)",
             " " * width + " ".join(f"{lab[:6]:>6}" for lab in labels)]
    for t in labels:
        if t not in s["confusion"]:
            continue
        lines.append(f"{t:<{width}}" + " ".join(f"{s['confusion'][t].get(n, 0):>6}"
                                               for n in labels))
    lines.append(f"correct names: {s['correct']}/{s['mechanism_cases']} = "
                 f"{100 * s['correct_rate']:.1f} %")
    lines.append(f"false positives on null: {s['false_positives']}/{s['null_cases']} = "
                 f"{100 * s['false_positive_rate']:.1f} %")
    for k, v in s["coverage"].items():
        lines.append(f"interval coverage {k}: {v['covered']}/{v['of']}")
    lines.append(f"mean run time per case: {s['seconds_per_case']:.1f} s")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", type=Path)
    p.add_argument("--json", type=Path)
    a = p.parse_args(argv)
    s = score(a.study)
    print(format_scores(s))
    if a.json:
        a.json.write_text(json.dumps(s, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
