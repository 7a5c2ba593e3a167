"""The multiscale link: contact-force statistics of a DEM bed become the PBM's force model.

Single-particle recordings give the strength distribution and the breakage function; a DEM
run of the bed tells how the platen stress reaches each particle. This module reads that
second piece from a DEM run and hands it to the PBM:

1. For every output record of the compression (per-particle *largest* normal contact force
   ``F``, the DEM's break criterion, and the particle diameter ``d``), the platen stress
   ``sigma = F_platen / A`` at that moment.
2. The load factor ``alpha = mean(F / (sigma d^2))`` over the records of the loaded part of
   the path (``sigma`` at least ``min_stress_fraction`` of its largest value): the mean largest
   contact force is ``alpha sigma d^2``
   (:class:`~multiscale.comminution.selection.ContactForceModel`).
3. The shape of the normalised force ``X = F / (alpha sigma d^2)`` (unit mean), zeros
   included (particles that carry no load), as an
   :class:`~multiscale.comminution.selection.EmpiricalForce` quantile table.

What breaks a particle is the *largest force it has seen so far*, and in a bed the force
network reorganises as the platen descends: a particle's share of the load is not fixed. With
``history="running_max"`` (default) ``F`` is therefore each particle's running maximum of its
largest contact force up to the record's time, so that ``E_X[P_S(X alpha sigma d^2)]`` is the
probability that the load history has exceeded the strength by stress ``sigma`` - what the
PBM's cumulative selection means. A particle that disappears (it broke) keeps its last
``X`` (its running-maximum force then grows with the stress), so the broken - the most loaded -
are not dropped from the statistics. ``history="snapshot"`` uses the force at the record
only (a particle keeps its place in the force network, the PBM's memory assumption).

The same statistics per size class and along the displacement are kept in a Dataset
(``mean_force``, ``alpha`` on ``displacement x size_class``) so that a study can show where the
single ``alpha sigma d^2`` law holds and where it does not (e.g. a size exponent other than 2,
or a load factor that drifts as the bed densifies).

This is an *equivalence* between scales in the sense of Kalman et al. (2009): the DEM's
force network is reduced to one distribution that the PBM's selection integrates against the
strength distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import xarray as xr

from multiscale.comminution.selection import ContactForceModel, EmpiricalForce
from multiscale.errors import MultiscaleError

__all__ = ["ForceStatistics", "contact_force_statistics"]


@dataclass(frozen=True)
class ForceStatistics:
    """Contact-force statistics of a DEM bed compression (see module docstring).

    Attributes
    ----------
    alpha : float
        Mean largest contact force over ``sigma d^2`` on the loaded path.
    shape : EmpiricalForce
        Distribution of ``X = F / (alpha sigma d^2)``.
    size_exponent : float
        Least-squares slope of ``ln(mean F / sigma)`` against ``ln d`` over the size classes
        (2 when the ``alpha sigma d^2`` law holds exactly).
    fraction_unloaded : float
        Share of records with no contact force (they never break).
    dataset : xarray.Dataset
        ``mean_force`` (N), ``alpha`` (1) and ``n_records`` on ``displacement x size_class``;
        ``stress`` (Pa) on ``displacement``.
    """

    alpha: float
    shape: EmpiricalForce
    size_exponent: float
    fraction_unloaded: float
    dataset: xr.Dataset

    def force_model(self) -> ContactForceModel:
        """The PBM's force model: ``F = X alpha sigma d^2`` with the measured shape of ``X``."""
        return ContactForceModel(alpha=self.alpha, shape=self.shape)


def _interp_series(series: xr.Dataset, name: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, series["time"].values, series[name].values)


def _running_max(t, pid, force, stress):
    """Each particle's running maximum force per record time; vanished particles keep ``X``.

    Returns flat ``(t, pid_index, force_history, stress)`` over (record time x particle)
    wherever the particle existed or had existed (duplicate records: the last one counts).
    """
    times, ti = np.unique(t, return_inverse=True)
    ids, pi = np.unique(pid, return_inverse=True)
    f = np.full((times.size, ids.size), np.nan)
    f[ti, pi] = force
    sig = np.full(times.size, np.nan)
    sig[ti] = stress
    present = ~np.isnan(f)
    hist = np.fmax.accumulate(np.where(present, f, -np.inf), axis=0)
    last = np.where(present, np.arange(times.size)[:, None], -1)
    last = np.maximum.accumulate(last, axis=0)  # last record index of each particle so far
    seen = last >= 0
    gone = seen & ~present
    sig_last = np.where(seen, sig[np.maximum(last, 0)], 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):  # vanished before any load: keep F
        ratio = np.where(gone & (sig_last > 0), sig[:, None] / sig_last, 1.0)
    hist = np.where(gone, hist * ratio, hist)
    k, j = np.nonzero(seen)
    return times[k], j, np.maximum(hist[k, j], 0.0), sig[k]


def contact_force_statistics(
    contacts: xr.Dataset,
    series: xr.Dataset,
    die_diameter: float,
    size_edges: np.ndarray | None = None,
    min_stress_fraction: float = 0.05,
    n_displacement: int = 12,
    history: str = "running_max",
) -> ForceStatistics:
    """Force model of the PBM from one DEM bed compression.

    Parameters
    ----------
    contacts : xarray.Dataset
        Per-particle records on dim ``record`` with ``time`` (s), ``diameter`` (m) and
        ``max_normal_force`` (N) (``dem.Simulation.contact_statistics()``).
    series : xarray.Dataset
        The DEM time series with ``time`` (s), ``platen_force`` (N) and ``displacement`` (m,
        platen travel after first contact).
    die_diameter : float
        Inner diameter of the die (m); ``sigma = F_platen / (pi D^2 / 4)``.
    size_edges : ndarray, optional
        Size-class edges (m, ascending) for the per-class statistics; default 5 classes
        spanning the recorded diameters.
    min_stress_fraction : float
        Records with platen stress below this fraction of the largest are left out of
        ``alpha`` and the shape (the platen is still levelling the top).
    n_displacement : int
        Displacement bins of the per-class Dataset.
    history : {"running_max", "snapshot"}
        Force of a record: the particle's running maximum so far (default) or the force
        at the record (module docstring). ``running_max`` needs ``particle_id``.

    Returns
    -------
    ForceStatistics
    """
    for name in ("time", "diameter", "max_normal_force"):
        if name not in contacts:
            raise MultiscaleError(f"contact statistics lack {name!r}")
    for name in ("time", "platen_force", "displacement"):
        if name not in series.variables:
            raise MultiscaleError(f"DEM time series lacks {name!r}")
    if not (die_diameter > 0):
        raise MultiscaleError(f"die diameter must be > 0 m, got {die_diameter}")
    if history not in ("running_max", "snapshot"):
        raise MultiscaleError(f"history must be running_max or snapshot, got {history!r}")
    area = math.pi * die_diameter**2 / 4.0
    t = contacts["time"].values
    t_series = series["time"].values
    inside = (t >= t_series[0]) & (t <= t_series[-1])
    t, d = t[inside], contacts["diameter"].values[inside]
    force = contacts["max_normal_force"].values[inside]
    stress = _interp_series(series, "platen_force", t) / area
    if history == "running_max":
        if "particle_id" not in contacts:
            raise MultiscaleError("history='running_max' needs particle_id in the records")
        pid = contacts["particle_id"].values[inside]
        ids, first = np.unique(pid, return_index=True)
        t, j, force, stress = _running_max(t, pid, force, stress)
        d = d[first][j]
    disp = _interp_series(series, "displacement", t)
    if stress.size == 0 or stress.max() <= 0:
        raise MultiscaleError("no contact records during a loaded compression")
    loaded = stress >= min_stress_fraction * stress.max()
    ratio = force[loaded] / (stress[loaded] * d[loaded] ** 2)
    alpha = float(ratio.mean())
    shape = EmpiricalForce.from_samples(ratio / alpha)
    unloaded = float(np.mean(force[loaded] <= 0))

    if size_edges is None:
        size_edges = np.linspace(d.min(), d.max() * (1 + 1e-9), 6)
    size_edges = np.asarray(size_edges, dtype=float)
    n_cls = size_edges.size - 1
    cls = np.clip(np.searchsorted(size_edges, d, side="right") - 1, 0, n_cls - 1)
    d_edges = np.linspace(disp[loaded].min(), disp[loaded].max() * (1 + 1e-12), n_displacement + 1)
    dbin = np.clip(np.searchsorted(d_edges, disp, side="right") - 1, 0, n_displacement - 1)
    mean_force = np.full((n_displacement, n_cls), np.nan)
    alpha_cls = np.full((n_displacement, n_cls), np.nan)
    count = np.zeros((n_displacement, n_cls), dtype=np.int64)
    stress_bin = np.full(n_displacement, np.nan)
    for i in range(n_displacement):
        in_bin = loaded & (dbin == i)
        if in_bin.any():
            stress_bin[i] = float(stress[in_bin].mean())
        for j in range(n_cls):
            sel = in_bin & (cls == j)
            count[i, j] = int(sel.sum())
            if count[i, j]:
                mean_force[i, j] = float(force[sel].mean())
                alpha_cls[i, j] = float(force[sel].sum() / (stress[sel] * d[sel] ** 2).sum())
    centres = np.sqrt(size_edges[:-1] * size_edges[1:])
    per_class = np.array([force[loaded & (cls == j)].sum()
                          / max(stress[loaded & (cls == j)].sum(), 1e-300) for j in range(n_cls)])
    ok = per_class > 0
    size_exponent = (float(np.polyfit(np.log(centres[ok]), np.log(per_class[ok]), 1)[0])
                     if ok.sum() >= 2 else math.nan)
    ds = xr.Dataset(
        {
            "mean_force": (("displacement", "size_class"), mean_force,
                           {"units": "N", "long_name": "mean largest normal contact force"}),
            "alpha": (("displacement", "size_class"), alpha_cls,
                      {"units": "1", "long_name": "load factor F / (sigma d^2)"}),
            "n_records": (("displacement", "size_class"), count,
                          {"units": "1", "long_name": "particle records in the bin"}),
            "stress": (("displacement",), stress_bin,
                       {"units": "Pa", "long_name": "mean platen stress in the bin"}),
            "shape_probability": (("quantile",), shape.probability,
                                  {"units": "1", "long_name": "cumulative probability of X"}),
            "shape_force": (("quantile",), shape.force,
                            {"units": "1", "long_name": "normalised largest contact force X"}),
        },
        coords={
            "displacement": ("displacement", 0.5 * (d_edges[:-1] + d_edges[1:]),
                             {"units": "m", "long_name": "platen travel after first contact"}),
            "size_class": ("size_class", centres,
                           {"units": "m", "long_name": "size class (geometric centre)"}),
        },
        attrs={"alpha": alpha, "size_exponent": size_exponent,
               "fraction_unloaded": unloaded, "min_stress_fraction": min_stress_fraction,
               "history": history,
               "die_diameter_m": die_diameter,
               "method": "multiscale.coupling.contact_force_statistics"},
    )
    return ForceStatistics(alpha, shape, size_exponent, unloaded, ds)
