"""Covariate dependence: a mechanism family for effects no catalogue lists.

Real recordings carry effects nobody wrote a mechanism for: strength rising with strain
rate, falling with moisture, a bed breaking more at one temperature. For any numeric
covariate ``x`` (whatever its name and unit) and any base-model parameter ``theta`` of the
component where a trend is located, the family extends the base model by

=============  ===========================================  ================================
form           theta(x) / theta_ref                         for
=============  ===========================================  ================================
power          (x / x_ref)^k                                positive covariates
power_log      1 + k log10(x / x_ref)   (floored at 0.05)   positive covariates spanning
                                                            >= 1 decade (rates: the
                                                            Johnson-Cook / dynamic increase
                                                            factor law)
exponential    exp(k (x - x_ref) / s_x)                     additive covariates (moisture,
                                                            temperature); s_x the covariate's
                                                            standard deviation
=============  ===========================================  ================================

``x_ref`` is the covariate's median, so ``k = 0`` is the base model (nested) and
``theta_ref`` stays the base parameter. A member is named by the physics its unit says
(:func:`physics_name`): a rate (s-1, m s-1) gives ``rate_effect``, a fraction or percent
named like moisture gives ``moisture_effect``, a temperature (K) ``temperature_effect``,
anything else ``covariate_dependence``. Missing covariate values leave their units at the
base model (factor 1).

Identifiers are ``"covariate|<data>|<parameter>|<covariate>|<form>"``; several mechanisms
acting together (forward selection) are joined by ``" + "``.
"""

from __future__ import annotations

import numpy as np

from multiscale.diagnose.mechanisms import CATALOGUE, Mechanism, Parameter

__all__ = [
    "FORMS",
    "combine",
    "factor",
    "family",
    "is_covariate",
    "parse",
    "physics_name",
    "resolve",
    "split",
]

FORMS = ("power", "power_log", "exponential")
_PREFIX = "covariate|"
#: covariates a catalogue mechanism already models for a parameter: (covariate, parameter)
#: pairs the family leaves to it (fatigue: preload; wall friction: where in the die a sample
#: came from, for every bed parameter - depth acts on a bed through its stress)
_CATALOGUE_OWNS = {("preload", "a"), ("preload_cycles", "a")} | {
    (where, parameter) for where in ("depth", "layer")
    for parameter in ("bed_stress", "c", "dmax_ratio")}
_BOUNDS = {"power": (-4.0, 4.0), "power_log": (-2.0, 2.0), "exponential": (-3.0, 3.0)}
_FLOOR = 0.05


def is_covariate(identifier: str | None) -> bool:
    return bool(identifier) and identifier.startswith(_PREFIX)


def parse(identifier: str) -> tuple[str, str, str, str]:
    """``(data, parameter, covariate, form)`` of a family identifier."""
    _, data, parameter, covariate, form = identifier.split("|")
    return data, parameter, covariate, form


def identifier(data: str, parameter: str, covariate: str, form: str) -> str:
    return f"{_PREFIX}{data}|{parameter}|{covariate}|{form}"


def split(mechanism: str | None) -> list[str]:
    """The parts of a (possibly combined) mechanism identifier."""
    return [] if not mechanism else mechanism.split(" + ")


def combine(*parts: str | None) -> str | None:
    flat = [p for part in parts for p in split(part)]
    return " + ".join(flat) if flat else None


def resolve(mechanism: str) -> Mechanism:
    """The :class:`Mechanism` of a catalogue id, a family id or a combination of them."""
    parts = split(mechanism)
    if len(parts) > 1:
        pieces = [resolve(p) for p in parts]
        params = tuple(p for m in pieces for p in m.parameters)
        return Mechanism(mechanism, params, pieces[0].data, "; ".join(m.signature for m in
                                                                       pieces),
                         " and ".join(m.description for m in pieces))
    if not is_covariate(mechanism):
        return CATALOGUE[mechanism]
    data, parameter, covariate, form = parse(mechanism)
    lo, hi = _BOUNDS[form]
    name = "exponent" if form != "exponential" else "coefficient"
    law = {"power": f"{parameter}(x) = {parameter}_ref (x/x_ref)^k",
           "power_log": f"{parameter}(x) = {parameter}_ref (1 + k log10(x/x_ref))",
           "exponential": f"{parameter}(x) = {parameter}_ref exp(k (x - x_ref)/s_x)"}[form]
    return Mechanism(mechanism, (Parameter(name, lo, hi, 0.0, "1", f"k of {law}"),), (data,),
                     f"residuals of {data} trend with {covariate}",
                     f"{parameter} depends on {covariate}: {law}")


class Covariate:
    """One covariate column of a component: values per unit and what its unit says."""

    def __init__(self, name: str, values, units: str = "1", file_column: str | None = None):
        self.name = name
        self.values = np.asarray(values, dtype=float)
        self.units = units or "1"
        self.file_column = file_column or name
        ok = self.values[np.isfinite(self.values)]
        self.ok = ok
        self.reference = float(np.median(ok)) if ok.size else 0.0
        self.spread = float(ok.std()) if ok.size > 1 else 0.0
        self.positive = bool(ok.size and ok.min() > 0)
        self.decades = float(np.log10(ok.max() / ok.min())) if self.positive else 0.0

    def forms(self) -> tuple[str, ...]:
        if np.unique(self.ok).size < 3 or self.spread == 0:
            return ()
        if self.positive and self.decades >= 1.0:
            return ("power_log", "power", "exponential")
        if self.positive:
            return ("power", "exponential")
        return ("exponential",)


def factor(form: str, cov: Covariate, k: float) -> np.ndarray:
    """theta(x) / theta_ref per unit (1 where the covariate is missing)."""
    x = cov.values
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if form == "power":
            f = (x / cov.reference) ** k
        elif form == "power_log":
            f = np.maximum(1.0 + k * np.log10(x / cov.reference), _FLOOR)
        else:
            f = np.exp(np.clip(k * (x - cov.reference) / cov.spread, -700, 700))
    return np.where(np.isfinite(f), f, 1.0)


def family(data: str, covariates: dict[str, Covariate], parameters: tuple[str, ...]
           ) -> dict[str, str | None]:
    """Every applicable family member of a component: identifier -> None."""
    out: dict[str, str | None] = {}
    for name, cov in covariates.items():
        for parameter in parameters:
            if (name, parameter) in _CATALOGUE_OWNS:
                continue
            for form in cov.forms():
                out[identifier(data, parameter, name, form)] = None
    return out


def physics_name(cov: Covariate | None, name: str = "") -> str:
    """What a covariate's unit (and, for fractions, its name) says it is."""
    units = cov.units if cov is not None else ""
    words = (cov.name if cov is not None else name).lower()
    if units in ("s-1", "m s-1") or "rate" in words or "speed" in words:
        return "rate_effect"
    if units == "K" or "temp" in words:
        return "temperature_effect"
    if "moist" in words or "water" in words or "humid" in words:
        return "moisture_effect"
    return "covariate_dependence"


def describe(mechanism: str, ext, covariates: dict[str, Covariate]) -> tuple[str, dict]:
    """Report name and parameters of one family member (``ext``: its fitted k)."""
    data, parameter, covariate, form = parse(mechanism)
    cov = covariates.get(covariate)
    key = "exponent" if form != "exponential" else "coefficient"
    params = {"covariate": cov.file_column if cov is not None else covariate,
              "parameter": parameter, "form": form, key: float(ext[0]),
              "reference": cov.reference if cov is not None else float("nan"),
              "covariate_units": cov.units if cov is not None else ""}
    if form == "exponential" and cov is not None and cov.spread > 0:
        params["coefficient_per_unit"] = float(ext[0]) / cov.spread
    return physics_name(cov, covariate), params
