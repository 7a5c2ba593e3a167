"""The diagnosis on real recordings: three crystalline rocks of Rae et al. (2020).

Reads ``shared/real/rae2020/<rock>/`` exactly as the lab keeps it (strength tests with
string labels and Y/N failure, wide percent sieve tables of the split-Hopkinson-bar
fragments) and reports, per rock: what is located, what is named (with its covariate,
parameter, form and interval), the fit before -> after, and what stays unexplained.
Writes ``OUT/real_rocks.json``, ``OUT/real_rocks.md`` (the table) and
``OUT/strength_vs_rate.png`` (crushing force against strain rate with the base model's and
the named model's median strength), plus each rock's diagnosis figure.

Usage::

    python studies/real_rocks.py [--data ../shared/real/rae2020] [--output results/real_rocks]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROCKS = ("malsburg_granite", "maggia_gneiss_parallel", "maggia_gneiss_perpendicular")


def _default_data() -> Path:
    here = Path(__file__).resolve().parents[1]
    return here.parent / "shared" / "real" / "rae2020"


def run(data: Path, output: Path, n_boot: int = 19, seed: int = 0) -> list[dict]:
    from multiscale.diagnose import diagnose

    output.mkdir(parents=True, exist_ok=True)
    rows = []
    for rock in ROCKS:
        folder = data / rock
        t0 = time.perf_counter()
        report = diagnose(folder, rng_seed=seed, n_boot=n_boot)
        d = report.to_json_dict()
        report.plot(output / f"{rock}_diagnosis.png")
        rows.append({
            "rock": rock, "seconds": time.perf_counter() - t0,
            "located_before": d["fit_before"]["n_located"],
            "located_after": d["fit_after"]["n_located"],
            "aic_before": d["fit_before"]["aic"], "aic_after": d["fit_after"]["aic"],
            "mechanisms": [{"mechanism": m["mechanism"], "data": m["data"],
                            **{k: v for k, v in m["parameters"].items()
                               if k in ("covariate", "parameter", "form", "exponent",
                                        "coefficient")},
                            "intervals": m["intervals"], "delta_aic": m["delta_aic"]}
                           for m in d["mechanisms"]],
            "per_component": d["per_component"],
            "at_bounds": {k: v.get("at_bounds", []) for k, v in d["base_model"].items()},
            "report": d,
        })
    (output / "real_rocks.json").write_text(json.dumps(rows, indent=1, default=float),
                                            encoding="utf-8")
    (output / "real_rocks.md").write_text(table(rows), encoding="utf-8")
    figure(data, rows, output / "strength_vs_rate.png")
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| rock | located before -> after | named (data: covariate -> parameter, form) "
             "| AIC before -> after | unexplained |", "|---|---|---|---|---|"]
    for r in rows:
        named = "; ".join(
            f"{m['mechanism']} ({m['data']}" + (f": {m['covariate']} -> {m['parameter']}, "
                                                f"{m['form']}" if "covariate" in m else "")
            + ")" for m in r["mechanisms"]) or "none"
        left = "; ".join(f"{k}: " + ", ".join(v["unexplained"]) for k, v in
                         r["per_component"].items() if v["unexplained"]) or "-"
        lines.append(f"| {r['rock']} | {r['located_before']} -> {r['located_after']} | "
                     f"{named} | {r['aic_before']:.1f} -> {r['aic_after']:.1f} | {left} |")
    return "\n".join(lines) + "\n"


def figure(data: Path, rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from multiscale.diagnose.covariates import Covariate, factor
    from multiscale.recordings import read_recording_folder

    fig, axes = plt.subplots(1, len(rows), figsize=(5 * len(rows), 4), squeeze=False)
    for ax, r in zip(axes[0], rows, strict=True):
        ds = read_recording_folder(data / r["rock"])["crushing"]
        rate, force = ds["strain_rate"].values, ds["crushing_force"].values
        ax.loglog(rate, force / 1e3, "o", ms=4, label="tests")
        base = r["report"]["base_model"]["crushing"]
        ax.axhline(base["a_N"] / 1e3, color="k", ls="--", lw=1, label="base model median a")
        named = next((m for m in r["report"]["mechanisms"] if m["data"] == "crushing"
                      and m["parameters"].get("parameter") == "a"), None)
        if named is not None:
            p = named["parameters"]
            grid = np.geomspace(rate.min(), rate.max(), 200)
            cov = Covariate("strain_rate", rate, "s-1")
            k = p.get("exponent", p.get("coefficient"))
            grid_cov = Covariate("strain_rate", grid, "s-1")
            grid_cov.reference, grid_cov.spread = cov.reference, cov.spread
            # the final fit's a with the named factor (the report's base a is the base fit's)
            a = _final_a(r["report"])
            ax.loglog(grid, a * factor(p["form"], grid_cov, k) / 1e3, "r-",
                      label=f"{named['mechanism']} ({p['form']})")
        ax.set_xlabel("strain rate (1/s)")
        ax.set_ylabel("peak force (kN)")
        ax.set_title(r["rock"].replace("_", " "))
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _final_a(report: dict) -> float:
    return float(report["final_model"]["crushing"]["a_N"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=_default_data())
    p.add_argument("--output", type=Path, default=Path("results/real_rocks"))
    p.add_argument("--n-boot", type=int, default=19)
    args = p.parse_args()
    rows = run(args.data, args.output, args.n_boot)
    print(table(rows))
    print(f"written: {args.output}/real_rocks.json, real_rocks.md, strength_vs_rate.png")


if __name__ == "__main__":
    main()
