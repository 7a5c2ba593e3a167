"""The catalogue of mechanisms the base model may have left out.

Each mechanism is a parametrised extension of the base model: with its parameters at their
``null`` values it *is* the base model (nested), so a likelihood-ratio gain measures what
it explains.  Effects on covariates no entry lists are the covariate family of
:mod:`multiscale.diagnose.covariates`.  This module holds the catalogue itself
(identifiers, parameters, bounds, expected signature, on which recordings it acts); the
likelihoods live with the recording kind they act on (``crushing.py``, ``sieve.py``, ...).

=====================  =========================  ============================================
identifier             parameters                 expected signature
=====================  =========================  ============================================
size_effect            size_exponent k            strength residuals trend with diameter;
                                                  a(d) = a_ref (d/d_ref)^k (crushing)
fatigue                damage_rate beta           preloaded tests weaker: D = 1 - exp(-beta n P/a),
                                                  strength S (1 - D) (crushing, needs preload_N)
non_breaking_fraction  fraction phi               broken = 0 tests far above the strength
                                                  distribution; P(F) plateaus at 1 - phi (crushing)
rate_effect            rate_exponent r            strength residuals trend with loading rate;
                                                  a(v) = a_ref (v/v_ref)^r (crushing; no longer
                                                  offered: the covariate family of
                                                  covariates.py models any rate column)
bimodal_breakage       chip_fraction w,           excess fine fragments:
                       chip_exponent c_f          B = (1 - w) x^c + w x^c_f (fragments)
fines_truncation       cut_diameter d_cut (m)     mass below d_cut missing: pan and unaccounted
                                                  mass mis-predicted (sieve; on fragments the
                                                  detection limit is part of the base model)
elastoplastic_contact  yield_pressure p_y (Pa)    force below Hertz after yield in Region B;
                                                  Thornton (1997) linear branch (curves)
secondary_breakage     rebreak_fraction s         excess fines after compression vs a
                                                  single-break PBM: a fraction s of the fresh
                                                  fragments breaks again by B (sieve)
wall_friction          janssen_coefficient muK    less breakage deeper in the die: stress
                                                  sigma(z) = sigma_0 exp(-4 muK z / D) (sieve)
=====================  =========================  ============================================
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CATALOGUE", "Mechanism", "Parameter", "get_mechanism"]


@dataclass(frozen=True)
class Parameter:
    """One parameter of a mechanism.

    ``null`` is the value at which the extended model equals the base model; ``lower`` and
    ``upper`` bound the fit; ``unit`` is the SI unit (``"1"`` for dimensionless).
    """

    name: str
    lower: float
    upper: float
    null: float
    unit: str = "1"
    long_name: str = ""


@dataclass(frozen=True)
class Mechanism:
    """A catalogue entry: a nested extension of the base model with its signature."""

    identifier: str
    parameters: tuple[Parameter, ...]
    data: tuple[str, ...]
    signature: str
    description: str

    @property
    def n_parameters(self) -> int:
        """Number of extra parameters over the base model."""
        return len(self.parameters)


_M = [
    Mechanism(
        "size_effect",
        (Parameter("size_exponent", -4.0, 4.0, 0.0, "1", "k of a(d) = a_ref (d/d_ref)^k"),),
        ("crushing",),
        "crushing-force residuals trend with particle diameter",
        "strength depends on particle size",
    ),
    Mechanism(
        "fatigue",
        (Parameter("damage_rate", 0.0, 5.0, 0.0, "1", "beta of D = 1 - exp(-beta n P / a)"),),
        ("crushing",),
        "preloaded tests (preload_N, preload_cycles) break at lower force",
        "damage accumulates under repeated or sustained loading",
    ),
    Mechanism(
        "non_breaking_fraction",
        (Parameter("fraction", 0.0, 0.95, 0.0, "1", "fraction phi that deforms without breaking"),),
        ("crushing",),
        "a cluster of broken = 0 tests where the strength distribution says all break; "
        "P(F) plateaus below 1",
        "a fraction deforms without fragmenting (the paper's mustard seeds)",
    ),
    Mechanism(
        "rate_effect",
        (Parameter("rate_exponent", -2.0, 2.0, 0.0, "1", "r of a(v) = a_ref (v/v_ref)^r"),),
        ("crushing",),
        "crushing-force residuals trend with loading_rate_mm_s",
        "strength depends on loading rate",
    ),
    Mechanism(
        "bimodal_breakage",
        (
            # w < 1/2: the chips are the minor mass mode, which identifies the two modes
            # ((w, c, c_f) and (1 - w, c_f, c) are the same B: label switching otherwise)
            Parameter("chip_fraction", 0.0, 0.5, 0.0, "1",
                      "mass fraction w of the chipping mode (the minor mode, w < 1/2)"),
            Parameter("chip_exponent", 0.2, 3.0, 1.0, "1", "exponent c_f of the chipping mode"),
        ),
        ("fragments",),
        "excess of fine fragments over B = x^c",
        "chipping plus body breakage: B = (1 - w) x^c + w x^c_f",
    ),
    Mechanism(
        "fines_truncation",
        (Parameter("cut_diameter", 0.0, 3e-3, 0.0, "m", "diameter below which mass is missing"),),
        ("fragments", "sieve"),
        "no mass below a cut size: cumulative B starts late (fragments); pan mass "
        "mis-predicted (sieve)",
        "mass below the smallest simulated (or recorded) fragment lost or misplaced",
    ),
    Mechanism(
        "elastoplastic_contact",
        (Parameter("yield_pressure", 1e6, 1e10, 1e10, "Pa", "contact yield pressure p_y"),),
        ("curves",),
        "force below Hertz after a yield displacement (Region B)",
        "force-displacement softer than Hertz after yield (Thornton 1997)",
    ),
    Mechanism(
        "secondary_breakage",
        (Parameter("rebreak_fraction", 0.0, 1.0, 0.0, "1", "fraction of fragments broken again"),),
        ("sieve",),
        "excess fines after compression over a single-break PBM",
        "fragments break again in the bed",
    ),
    Mechanism(
        "wall_friction",
        (Parameter("janssen_coefficient", 0.0, 2.0, 0.0, "1", "mu_w K of Janssen's law"),),
        ("sieve",),
        "less breakage in deeper layers (layer / depth_mm covariate)",
        "Janssen: stress falls with depth in the die, sigma(z) = sigma_0 exp(-4 mu_w K z / D)",
    ),
]

#: identifier -> Mechanism, in catalogue order.
CATALOGUE: dict[str, Mechanism] = {m.identifier: m for m in _M}


def get_mechanism(identifier: str) -> Mechanism:
    """The catalogue entry; raises :class:`multiscale.errors.MultiscaleError` if unknown."""
    from multiscale.errors import MultiscaleError

    try:
        return CATALOGUE[identifier]
    except KeyError:
        raise MultiscaleError(
            f"unknown mechanism {identifier!r}; known: {', '.join(CATALOGUE)}"
        ) from None
