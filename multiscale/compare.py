"""DEM, PBM, experiment (and the paper) side by side in xarray Datasets.

* :func:`sieve_comparison` -- the product's sieve analysis on dims ``source x aperture``:
  ``mass_fraction``, ``cumulative_passing`` and the residual of every source against the
  experiment, plus the spread of a source over realisations (DEM seeds) where given.
* :func:`curve_comparison` -- platen force against displacement of every source on one
  common displacement coordinate (linear interpolation; NaN outside a source's range).

Every variable carries ``units`` and ``long_name``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import xarray as xr

from multiscale.errors import MultiscaleError
from multiscale.sieves import class_labels

__all__ = ["curve_comparison", "sieve_comparison"]


def _fractions_on(ds: xr.Dataset, apertures: np.ndarray, name: str) -> xr.Dataset:
    a = np.asarray(ds["aperture"].values, dtype=float)
    if a.shape != apertures.shape or not np.allclose(a, apertures, rtol=1e-9, atol=1e-12):
        raise MultiscaleError(f"sieve comparison: source {name!r} is on other apertures "
                              f"({a * 1e3} mm); regroup it first")
    return ds[["mass_fraction", "cumulative_passing"]].assign_coords(aperture=apertures)


def sieve_comparison(
    sources: Mapping[str, xr.Dataset],
    reference: str = "experiment",
    spread: Mapping[str, xr.Dataset] | None = None,
) -> xr.Dataset:
    """Sieve analyses of several sources on one ``aperture`` coordinate.

    Parameters
    ----------
    sources : mapping of str to Dataset
        ``source name -> Dataset`` with ``mass_fraction`` and ``cumulative_passing`` on
        ``aperture`` (as :func:`multiscale.sieves.sieve_analysis` returns), all on the same
        apertures. A source with extra dimensions (e.g. ``realisation``) is averaged over them.
    reference : str
        The source residuals are taken against (``mass_fraction - reference``).
    spread : mapping of str to Dataset, optional
        Per-source Datasets with a ``realisation`` dimension; their standard deviation over
        realisations becomes ``mass_fraction_sd``.

    Returns
    -------
    xarray.Dataset
        dims ``source x aperture``: ``mass_fraction``, ``cumulative_passing``, ``residual``
        (NaN when there is no reference), ``mass_fraction_sd`` (NaN where not given).
    """
    if not sources:
        raise MultiscaleError("sieve comparison needs at least one source")
    names = list(sources)
    first = sources[names[0]]
    apertures = np.asarray(first["aperture"].values, dtype=float)
    frames = []
    for name in names:
        ds = _fractions_on(sources[name], apertures, name)
        extra = [d for d in ds.dims if d != "aperture"]
        if extra:
            ds = ds.mean(extra)
        frames.append(ds.drop_vars([c for c in ds.coords if c != "aperture"]))
    out = xr.concat(frames, dim="source", coords="minimal", compat="override")
    out = out.assign_coords(source=("source", names, {"long_name": "source of the analysis"}))
    out = out.assign_coords(
        aperture=("aperture", apertures, {"units": "m", "long_name": "sieve aperture (0: pan)"}),
        size_class=("aperture", np.array(class_labels(apertures)),
                    {"units": "1", "long_name": "size class (mm)"}),
    )
    if reference in names:
        residual = out["mass_fraction"] - out["mass_fraction"].sel(source=reference)
    else:
        residual = xr.full_like(out["mass_fraction"], np.nan)
    out["residual"] = residual.assign_attrs(
        units="1", long_name=f"mass fraction minus the {reference}'s")
    sd = xr.full_like(out["mass_fraction"], np.nan)
    for name, ds in (spread or {}).items():
        if name in names and "realisation" in ds.dims and ds.sizes["realisation"] > 1:
            sd.loc[{"source": name}] = _fractions_on(ds, apertures, name)["mass_fraction"].std(
                "realisation", ddof=1).values
    out["mass_fraction_sd"] = sd.assign_attrs(
        units="1", long_name="standard deviation of the mass fraction over realisations")
    out["mass_fraction"].attrs.update(units="1", long_name="mass fraction retained")
    out["cumulative_passing"].attrs.update(
        units="1", long_name="cumulative mass fraction passing the aperture")
    out.attrs["reference"] = reference
    return out


def curve_comparison(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    displacement: np.ndarray | None = None,
) -> xr.Dataset:
    """Force-displacement curves of several sources on one displacement coordinate.

    Parameters
    ----------
    curves : mapping of str to (displacement, force)
        Each source's displacement (m, increasing) and force (N); a force array of shape
        (r, k) holds r realisations on the same displacements (mean and sd are stored).
    displacement : ndarray, optional
        The common coordinate (m); default 201 points over the longest curve.
    """
    if not curves:
        raise MultiscaleError("curve comparison needs at least one curve")
    if displacement is None:
        top = max(float(np.max(x)) for x, _ in curves.values())
        displacement = np.linspace(0.0, top, 201)
    x_common = np.asarray(displacement, dtype=float)
    mean = np.full((len(curves), x_common.size), np.nan)
    sd = np.full_like(mean, np.nan)
    for k, (x, f) in enumerate(curves.values()):
        x = np.asarray(x, dtype=float)
        f = np.atleast_2d(np.asarray(f, dtype=float))
        runs = np.array([np.interp(x_common, x, row, left=np.nan, right=np.nan) for row in f])
        mean[k] = runs.mean(axis=0)
        if runs.shape[0] > 1:
            sd[k] = runs.std(axis=0, ddof=1)
    return xr.Dataset(
        {"force": (("source", "displacement"), mean,
                   {"units": "N", "long_name": "platen force (mean over realisations)"}),
         "force_sd": (("source", "displacement"), sd,
                      {"units": "N", "long_name": "standard deviation over realisations"})},
        coords={"source": ("source", list(curves), {"long_name": "source of the curve"}),
                "displacement": ("displacement", x_common,
                                 {"units": "m",
                                  "long_name": "platen travel after first contact"})},
    )
