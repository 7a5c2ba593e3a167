"""Sieve analysis: one sieve definition shared by the DEM, the PBM and the recordings.

A sieve series is a descending array of apertures (m) ending with the pan (0). A particle of
diameter d is retained on the largest sieve whose aperture is <= d (a sphere passes an
aperture larger than itself); particles larger than the top sieve stay on the top sieve;
fines (mass below the smallest tracked size) go to the pan. Class ``i`` of the analysis is
therefore ``[aperture[i], aperture[i-1])`` with ``aperture[-1] = inf`` above the top sieve.

The default series is the sqrt(2)/fourth-root-of-2 series around the peppercorns of the
paper's bulk test (3.34-5.15 mm): 5.6, 4.75, 4.0, 3.35, 2.8, 2.36, 1.7, 1.18 mm and the pan.
The classes of the paper's Fig 13 (< 1.7, 1.7-2.36, 2.36-3.35, ...) are the coarser series
:data:`FIG13_APERTURES` (1.7, 2.36, 3.35, 4.75 mm: every other sieve of the sqrt(2) series;
the paper names only the lower three classes explicitly), reached with :func:`regroup`.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from multiscale.errors import MultiscaleError

__all__ = [
    "DEFAULT_APERTURES",
    "FIG13_APERTURES",
    "class_labels",
    "regroup",
    "sieve_analysis",
    "sieve_fractions",
]

#: Default sieve stack (m, descending), the pan (0) last.
DEFAULT_APERTURES = np.array([5.6, 4.75, 4.0, 3.35, 2.8, 2.36, 1.7, 1.18, 0.0]) * 1e-3
DEFAULT_APERTURES.flags.writeable = False
#: The size classes of the paper's Fig 13 (m, descending, pan last).
FIG13_APERTURES = np.array([4.75, 3.35, 2.36, 1.7, 0.0]) * 1e-3
FIG13_APERTURES.flags.writeable = False


def _series(apertures, pan: bool = True) -> np.ndarray:
    """Validate a sieve series; append the pan when missing (and ``pan``)."""
    a = np.asarray(apertures, dtype=float).ravel()
    if a.size == 0 or not np.isfinite(a).all() or (a < 0).any():
        raise MultiscaleError("apertures must be finite and >= 0")
    if pan and a[-1] != 0.0:
        a = np.append(a, 0.0)
    if not (np.diff(a) < 0).all():
        raise MultiscaleError("apertures must be strictly descending (pan 0 last)")
    return a


def class_labels(apertures=DEFAULT_APERTURES, unit: str = "mm") -> list[str]:
    """Labels of the size classes of a series: ``">= 5.6"``, ``"4.75-5.6"``, ..., ``"< 1.18"``.

    Parameters
    ----------
    apertures : array_like (a,)
        Descending series (m); the pan is appended when missing.
    unit : {"mm", "um", "m"}
        Unit of the numbers in the labels.
    """
    scale = {"mm": 1e3, "um": 1e6, "m": 1.0}.get(unit)
    if scale is None:
        raise MultiscaleError(f"unit {unit!r}: use mm, um or m")
    a = _series(apertures, pan=False) * scale
    labels = []
    for i, lo in enumerate(a):
        if i == 0:
            labels.append(f">= {lo:g}" if lo > 0 else "all")
        elif lo == 0:
            labels.append(f"< {a[i - 1]:g}")
        else:
            labels.append(f"{lo:g}-{a[i - 1]:g}")
    return labels


def _coords(a: np.ndarray) -> dict:
    upper = np.concatenate([[np.inf], a[:-1]])
    return {
        "aperture": ("aperture", a, {"units": "m", "long_name": "sieve aperture (0: pan)"}),
        "upper_aperture": (
            "aperture",
            upper,
            {"units": "m", "long_name": "aperture of the sieve above (upper class bound)"},
        ),
        "size_class": (
            "aperture",
            np.array(class_labels(a)),
            {"units": "1", "long_name": "size class (mm)"},
        ),
    }


def _fractions(mass: xr.DataArray) -> xr.Dataset:
    """mass_retained (..., aperture) -> + mass_fraction and cumulative_passing."""
    known = mass.fillna(0.0)
    total = known.sum("aperture")
    fraction = mass / total.where(total > 0)
    # mass finer than each aperture: what is retained on the smaller sieves and the pan
    finer = known.isel(aperture=slice(None, None, -1)).cumsum("aperture")
    finer = finer.isel(aperture=slice(None, None, -1)) - known
    passing = (finer / total.where(total > 0)).where(mass.notnull())
    return xr.Dataset(
        {
            "mass_retained": mass.assign_attrs(units="kg", long_name="mass retained on the sieve"),
            "mass_fraction": fraction.assign_attrs(units="1", long_name="mass fraction retained"),
            "cumulative_passing": passing.assign_attrs(
                units="1", long_name="cumulative mass fraction passing the aperture"
            ),
        }
    )


def sieve_analysis(
    diameters,
    masses,
    fines_mass: float = 0.0,
    apertures=DEFAULT_APERTURES,
) -> xr.Dataset:
    """Bin a particle population into a sieve series.

    Parameters
    ----------
    diameters : array_like (n,)
        Particle (sphere-equivalent) diameters, m, finite and >= 0.
    masses : array_like (n,)
        Particle masses, kg, finite and >= 0.
    fines_mass : float
        Mass below the smallest tracked particle size (the DEM's fines), kg; goes to the pan.
    apertures : array_like (a,)
        Descending sieve series, m; the pan (0) is appended when missing.

    Returns
    -------
    xarray.Dataset
        On coordinate ``aperture`` (a,) (descending, pan last) with ``upper_aperture`` and
        ``size_class``: ``mass_retained`` (kg), ``mass_fraction`` (1) and
        ``cumulative_passing`` (1, fraction finer than the aperture). The retained masses sum
        to ``sum(masses) + fines_mass`` (to rounding; each bin is a sum of its particles).
    """
    a = _series(apertures)
    d = np.asarray(diameters, dtype=float).ravel()
    m = np.asarray(masses, dtype=float).ravel()
    if d.shape != m.shape:
        raise MultiscaleError(f"diameters {d.shape} and masses {m.shape} differ in shape")
    if not (np.isfinite(d).all() and np.isfinite(m).all()) or (d < 0).any() or (m < 0).any():
        raise MultiscaleError("diameters and masses must be finite and >= 0")
    fines_mass = float(fines_mass)
    if not np.isfinite(fines_mass) or fines_mass < 0:
        raise MultiscaleError("fines_mass must be finite and >= 0")
    # index of the largest aperture <= d in the descending series
    index = a.size - np.searchsorted(a[::-1], d, side="right")
    retained = np.bincount(index, weights=m, minlength=a.size).astype(float)  # int if n == 0
    retained[-1] += fines_mass
    mass = xr.DataArray(retained, dims="aperture")
    ds = _fractions(mass).assign_coords(_coords(a))
    ds.attrs["sieve_rule"] = "retained on the largest aperture <= diameter; fines in the pan"
    return ds


def regroup(ds: xr.Dataset, apertures) -> xr.Dataset:
    """Merge the classes of a sieve Dataset into a coarser series.

    Parameters
    ----------
    ds : xarray.Dataset
        Has ``mass_retained`` on a descending ``aperture`` coordinate (any other dimensions,
        e.g. ``test``/``stage``, are kept).
    apertures : array_like (b,)
        The coarser series (m, descending); every aperture must be one of ``ds.aperture``.

    Returns
    -------
    xarray.Dataset
        Same variables on the new ``aperture`` coordinate; the mass retained on a coarse
        sieve A is the sum over the fine sieves in ``[A, next larger coarse sieve)``.
    """
    new = _series(apertures)
    old = np.asarray(ds["aperture"].values, dtype=float)
    missing = [x for x in new if not np.isclose(old, x, rtol=1e-9, atol=1e-12).any()]
    if missing:
        raise MultiscaleError(
            f"regroup: apertures {[f'{x * 1e3:g} mm' for x in missing]} are not in the series"
        )
    target = new.size - np.searchsorted(new[::-1], old * (1 + 1e-9) + 1e-12, side="right")
    mass = ds["mass_retained"]
    group = xr.DataArray(target, dims="aperture")
    summed = mass.fillna(0.0).groupby(group.rename("group")).sum("aperture")
    all_nan = mass.isnull().groupby(group.rename("group")).all("aperture")
    summed = summed.where(~all_nan)
    summed = summed.reindex(group=np.arange(new.size)).rename(group="aperture")
    out = _fractions(summed.drop_vars("aperture", errors="ignore")).assign_coords(_coords(new))
    for name in ds.coords:
        if "aperture" not in ds[name].dims and name not in out.coords:
            out = out.assign_coords({name: ds[name]})
    out.attrs = dict(ds.attrs)
    return out.transpose(*[d for d in mass.dims])


def sieve_fractions(ds: xr.Dataset, apertures=None) -> xr.Dataset:
    """Mass fractions per test and stage of a :func:`multiscale.recordings.read_sieve` Dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        ``mass_retained`` (kg) on (test, stage, aperture).
    apertures : array_like, optional
        Regroup onto this series first (e.g. :data:`DEFAULT_APERTURES` or
        :data:`FIG13_APERTURES`, which must be sieves of the recorded stacks).

    Returns
    -------
    xarray.Dataset
        ``mass_retained``, ``mass_fraction`` and ``cumulative_passing`` on (test, stage,
        aperture), the same coordinate convention as :func:`sieve_analysis`. Sieves missing
        from a stack (NaN) count as empty for the totals; their fraction and passing are NaN.
    """
    if "mass_retained" not in ds:
        raise MultiscaleError("sieve_fractions: the Dataset has no mass_retained")
    if apertures is not None:
        return regroup(ds, apertures)
    a = _series(ds["aperture"].values, pan=False)
    out = _fractions(ds["mass_retained"].drop_vars("aperture")).assign_coords(_coords(a))
    for name in ds.coords:
        if "aperture" not in ds[name].dims:
            out = out.assign_coords({name: ds[name]})
    for name in ds.data_vars:  # covariates per test/stage (layer, depth, ...)
        if "aperture" not in ds[name].dims:
            out[name] = ds[name]
    out.attrs = dict(ds.attrs)
    return out
