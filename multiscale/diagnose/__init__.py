"""Diagnosis: where simulation and recordings disagree, which physics is missing, and how
much better the fit becomes with it.

``diagnose(recordings_dir, simulation=None, rng_seed=0)`` is the entry point of
``multiscale diagnose``.  Steps: build a component (base model + catalogue likelihoods) per
recording kind present (:mod:`.crushing`, :mod:`.fragments`, :mod:`.curves`, :mod:`.sieve`);
*locate* (:mod:`.locate`: standardized residuals on every axis, Benjamini-Hochberg control);
*explain* (:mod:`.explain`: fit the catalogue of :mod:`.mechanisms`, held-out check, bootstrap
calibration of the largest gain); *report* (:mod:`.report`); optionally *confirm* a bed-data
winner with the DEM (:mod:`.confirm`, ``diagnose(..., confirm_dem=True)``).
"""

from multiscale.diagnose.confirm import DemConfirmation, confirm_with_dem
from multiscale.diagnose.mechanisms import CATALOGUE, Mechanism, get_mechanism
from multiscale.diagnose.report import DiagnosisReport
from multiscale.diagnose.run import build_components, diagnose, diagnose_components

__all__ = [
    "CATALOGUE",
    "DemConfirmation",
    "DiagnosisReport",
    "Mechanism",
    "build_components",
    "confirm_with_dem",
    "diagnose",
    "diagnose_components",
    "get_mechanism",
]
