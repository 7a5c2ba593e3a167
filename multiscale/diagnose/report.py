"""The diagnosis report: JSON, xarray Dataset, summary text and figure."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from multiscale.diagnose.covariates import is_covariate, parse, split

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["DiagnosisReport"]


def _clean(value):
    """JSON-safe copy (numpy scalars to float, inf/nan to None)."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


@dataclass
class DiagnosisReport:
    """Result of :func:`multiscale.diagnose.diagnose`.

    Attributes
    ----------
    mechanism : str
        Catalogue identifier of the named mechanism, or ``"none"``.
    data : str or None
        Recording kind it was found in (``"crushing"``, ``"fragments"``, ``"curves"``, ``"sieve"``).
    parameters, intervals : dict
        Fitted extra parameters (SI) and their 95 % profile-likelihood intervals.
    fit_before, fit_after : dict
        ``loglik``, ``aic``, ``bic``, ``n_parameters``, ``n_located`` (significant comparisons)
        and ``max_abs_residual`` of the base model and of the base model plus the mechanism.
    located : list of dict
        The significant comparisons under the base model (Benjamini-Hochberg, FDR ``q``).
    located_after : list of dict
        The significant comparisons once the mechanism is in.
    comparisons_before, comparisons_after : list of dict
        All comparisons (for the figure and the Dataset).
    candidates : list of dict
        Every catalogue entry with its scores and verdict (named / ruled out and why).
    calibration : dict
        ``threshold``, ``bootstrap`` (max scores under the base), ``family_p``, ``alpha``, ``q``.
    dem_confirmation : DemConfirmation or None
        The opt-in DEM check of a bed-data winner (:mod:`multiscale.diagnose.confirm`).
    """

    mechanism: str
    data: str | None
    parameters: dict
    intervals: dict
    fit_before: dict
    fit_after: dict
    located: list
    located_after: list
    comparisons_before: list
    comparisons_after: list
    candidates: list
    calibration: dict
    base_model: dict = field(default_factory=dict)
    recordings: str = ""
    seed: int = 0
    figure_data: dict = field(default_factory=dict, repr=False)
    dem_confirmation: object | None = None
    #: every mechanism named by forward selection, in order (the first is ``mechanism``)
    mechanisms: list = field(default_factory=list)
    #: per component: located before -> after and what stays unexplained
    per_component: dict = field(default_factory=dict)
    #: the base parameters of every component's final model (with its named mechanisms)
    final_model: dict = field(default_factory=dict)
    #: what the readers understood of the recordings folder (:func:`multiscale.folders.
    #: read_folder`'s report); printed by the CLI, in ``--json`` as ``recordings_understood``
    understanding: dict | None = field(default=None, repr=False)

    # ------------------------------------------------------------------ outputs
    def to_json_dict(self) -> dict:
        """One JSON-ready dict: mechanism, parameters, intervals, fit_before, fit_after,
        located (and more: located_after, candidates, calibration, base_model)."""
        return _clean({
            "mechanism": self.mechanism,
            "data": self.data,
            "parameters": self.parameters,
            "intervals": {k: list(v) for k, v in self.intervals.items()},
            "fit_before": self.fit_before,
            "fit_after": self.fit_after,
            "mechanisms": self.mechanisms,
            "per_component": self.per_component,
            "final_model": self.final_model,
            "located": self.located,
            "located_after": self.located_after,
            "ruled_out": [c for c in self.candidates
                          if not c.get("verdict", "").startswith("named")],
            "candidates": self.candidates,
            "calibration": {k: v for k, v in self.calibration.items() if k != "bootstrap"},
            "base_model": self.base_model,
            "recordings": self.recordings,
            "seed": self.seed,
            "dem_confirmation": (None if self.dem_confirmation is None
                                 else self.dem_confirmation.to_dict()),
        })

    def to_dataset(self) -> xr.Dataset:
        """The report as an xarray Dataset (comparisons and candidates as dimensions)."""
        import xarray as xr  # here, not at import: a diagnosis without an archive needs none

        comp = self.comparisons_before
        after = {(c["data"], c["axis"], c["where"]): c for c in self.comparisons_after}
        ds = xr.Dataset(
            {
                "residual_before": ("comparison", [c["residual"] for c in comp],
                                    {"units": "1", "long_name": "standardized residual, base"}),
                "residual_after": ("comparison", [after.get((c["data"], c["axis"], c["where"]),
                                                            {}).get("residual", np.nan)
                                                  for c in comp],
                                   {"units": "1", "long_name": "standardized residual, with "
                                    "the named mechanism"}),
                "p_value": ("comparison", [c["p_value"] for c in comp],
                            {"units": "1", "long_name": "two-sided p-value, base"}),
                "significant": ("comparison", np.array([c["significant"] for c in comp],
                                                       dtype=np.int8),
                                {"units": "1", "long_name": "significant after "
                                 "Benjamini-Hochberg control"}),
                "score": ("candidate", [c.get("score", np.nan) for c in self.candidates],
                          {"units": "1", "long_name": "-log p of the likelihood-ratio gain"}),
                "lr_gain": ("candidate", [c.get("lr_gain", np.nan) for c in self.candidates],
                            {"units": "1", "long_name": "2 (l_ext - l_base)"}),
                "held_out_gain": ("candidate", [c.get("held_out_gain", np.nan)
                                                for c in self.candidates],
                                  {"units": "1", "long_name": "K-fold held-out loglik gain"}),
                "bootstrap_max_score": ("replicate", np.asarray(self.calibration.get(
                    "bootstrap", []), dtype=float), {"units": "1", "long_name":
                    "max score over the catalogue under the base model"}),
            },
            coords={
                "comparison": np.arange(len(comp)),
                "comparison_axis": ("comparison", np.array([c["axis"] for c in comp], dtype=str)),
                "comparison_where": ("comparison", np.array([c["where"] for c in comp],
                                                            dtype=str)),
                "comparison_data": ("comparison", np.array([c["data"] for c in comp], dtype=str)),
                "candidate": np.array([f"{c['mechanism']}:{c['data']}" for c in self.candidates],
                                      dtype=str),
                "verdict": ("candidate", np.array([c.get("verdict", "") for c in self.candidates],
                                                  dtype=str)),
            },
        )
        ds.attrs.update({
            "title": "multiscale diagnosis report",
            "mechanism": self.mechanism,
            "data": self.data or "",
            "parameters": json.dumps(_clean(self.parameters)),
            "intervals": json.dumps(_clean({k: list(v) for k, v in self.intervals.items()})),
            "fit_before": json.dumps(_clean(self.fit_before)),
            "fit_after": json.dumps(_clean(self.fit_after)),
            "threshold": float(self.calibration.get("threshold", np.nan)),
            "family_p": float(self.calibration.get("family_p", np.nan)),
            "recordings": self.recordings,
            "seed": int(self.seed),
        })
        if self.dem_confirmation is not None:
            ds.attrs["dem_confirmation"] = json.dumps(_clean(self.dem_confirmation.to_dict()))
            ds.attrs["dem_verdict"] = self.dem_confirmation.verdict
        return ds

    def summary(self) -> str:
        """A few lines for the terminal."""
        lines = [f"diagnosis of {self.recordings}"]
        fb, fa = self.fit_before, self.fit_after
        lines.append(f"  base model: {json.dumps(_clean(self.base_model))}")
        if self.located:
            lines.append(f"  mismatch located ({len(self.located)} significant, "
                         f"Benjamini-Hochberg FDR {self.calibration.get('q', 0.05)}):")
            for c in self.located[:10]:
                lines.append(f"    {c['data']} / {c['axis']}: {c['where']}  residual "
                             f"{c['residual']:+.2f}  p = {c['p_value']:.2g}")
        else:
            lines.append("  no significant mismatch located")
        if self.mechanism == "none":
            lines.append("  mechanism: none (no mechanism earns its parameters)")
        for i, m in enumerate(self.mechanisms or []):
            lines.append(f"  mechanism {i + 1}: {m['mechanism']} (in {m['data']}; likelihood "
                         f"gain {m['lr_gain']:.2f}, AIC {m['delta_aic']:+.2f}, held-out "
                         f"{m['held_out_gain']:+.2f})")
            for k, v in m["parameters"].items():
                if isinstance(v, float):
                    lo, hi = m["intervals"].get(k, (np.nan, np.nan))
                    iv = f"  95% interval [{lo:.4g}, {hi:.4g}]" if k in m["intervals"] else ""
                    lines.append(f"    {k} = {v:.4g}{iv}")
                else:
                    lines.append(f"    {k} = {v}")
        for kind, pc in (self.per_component or {}).items():
            lines.append(f"  {kind}: located {pc['located_before']} -> {pc['located_after']}"
                         + (f"; unexplained: {'; '.join(pc['unexplained'][:4])}"
                            if pc["unexplained"] else ""))
        lines.append(f"  fit before: loglik {fb['loglik']:.2f}  AIC {fb['aic']:.2f}  "
                     f"located {fb['n_located']}")
        lines.append(f"  fit after:  loglik {fa['loglik']:.2f}  AIC {fa['aic']:.2f}  "
                     f"located {fa['n_located']}")
        lines.append(f"  calibrated score threshold {self.calibration['threshold']:.2f} "
                     f"(bootstrap of the max over the catalogue, "
                     f"{len(self.calibration.get('bootstrap', []))} replicates)")
        lines.append("  ruled out (round 1):")
        screened = 0
        for c in self.candidates:
            verdict = c.get("verdict", "")
            if verdict.startswith("screened out"):
                screened += 1
            elif not verdict.startswith("named") and c.get("round", 1) == 1:
                lines.append(f"    {c['mechanism']} ({c['data']}): {verdict}")
        if screened:
            lines.append(f"    ({screened} covariate-family candidates, over all rounds, "
                         "screened out by their quick gain)")
        if self.dem_confirmation is not None:
            lines.extend(self.dem_confirmation.summary_lines())
        return "\n".join(lines)

    def plot(self, path: str | Path) -> Path:
        """Figure: residuals before/after, candidate scores vs threshold, the data fit."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(16, 5))
        ax = axes[0]
        comp = self.comparisons_before
        after = {(c["data"], c["axis"], c["where"]): c["residual"] for c in
                 self.comparisons_after}
        y = np.arange(len(comp))
        ax.barh(y - 0.2, [c["residual"] for c in comp], 0.4, label="base model",
                color=["tab:red" if c["significant"] else "tab:gray" for c in comp])
        ax.barh(y + 0.2, [after.get((c["data"], c["axis"], c["where"]), np.nan)
                          for c in comp], 0.4, label=f"+ {self.mechanism}", color="tab:blue")
        ax.set_yticks(y, [f"{c['data']}: {c['where']}"[:38] for c in comp], fontsize=6)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("standardized residual (red: significant, BH)")
        ax.legend(fontsize=7)
        ax = axes[1]  # one bar per scored candidate, labelled in rows (dozens of them)
        cands = [c for c in self.candidates if "score" in c]
        y = np.arange(len(cands))
        ax.barh(y, [c["score"] for c in cands],
                color=["tab:green" if c["verdict"].startswith("named") else "tab:gray"
                       for c in cands])
        ax.axvline(self.calibration["threshold"], color="tab:red", ls="--",
                   label="calibrated threshold (round 1)")
        ax.set_yticks(y, [f"{_short_mechanism(c['mechanism'])} ({c['data']}, round "
                          f"{c.get('round', 1)})"[:60] for c in cands],
                      fontsize=max(3, min(7, 240 // max(len(cands), 1))))
        ax.invert_yaxis()
        ax.set_xlabel("score  -log p(LR gain) (green: named)")
        ax.legend(fontsize=7)
        ax = axes[2]
        fd = self.figure_data
        if fd:
            ax.plot(fd["x"], fd["observed"], "ko", ms=3, label="recordings")
            ax.plot(fd["x"], fd["before"], "-", color="tab:gray", label="base model")
            if fd.get("after") is not None:
                ax.plot(fd["x"], fd["after"], "-", color="tab:blue",
                        label=f"+ {self.mechanism}")
            ax.set_xlabel(fd.get("xlabel", ""))
            ax.set_ylabel(fd.get("ylabel", ""))
            ax.set_title(fd.get("title", ""), fontsize=9)
            ax.legend(fontsize=7)
        fig.suptitle(f"diagnosis: {self.mechanism}")
        fig.tight_layout()
        from multiscale.figures import save  # atomic: temporary name, then rename

        return save(fig, path, dpi=120, bbox_inches=None)


def _short_mechanism(mechanism: str) -> str:
    """A mechanism as a figure labels it: a covariate-family member
    ``covariate|data|parameter|covariate|form`` as ``parameter ~ covariate (form)``, the
    parts of a combination joined by ``+``."""
    parts = []
    for part in split(mechanism):
        if is_covariate(part):
            _, parameter, covariate, form = parse(part)
            parts.append(f"{parameter} ~ {covariate} ({form[:3]})")
        else:
            parts.append(part)
    return " + ".join(parts)
