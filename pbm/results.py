"""PBM results as an xarray Dataset on (displacement, aperture), and regrouping to sieves."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from pbm.errors import PBMError

#: Version label written into the Dataset's provenance.
MODEL_NAME = "pbm staged compression (selection with load memory, class-integrated breakage)"


def _passing(mass: np.ndarray) -> np.ndarray:
    """Fraction passing each aperture: mass in strictly finer classes over the total.

    ``mass`` has shape (..., n + 1) on descending apertures with the pan last; the pan's
    value is 0 (nothing passes aperture 0).
    """
    total = mass.sum(axis=-1, keepdims=True)
    finer = np.cumsum(mass[..., ::-1], axis=-1)[..., ::-1]  # mass in classes >= i
    below = np.concatenate([finer[..., 1:], np.zeros_like(finer[..., :1])], axis=-1)
    return below / total


def to_dataset(result, density: float | None = None) -> xr.Dataset:
    """Dataset of a :class:`pbm.compression.Compression`.

    Parameters
    ----------
    result : Compression
    density : float, optional
        Particle density (kg/m^3).  When given, ``n_broken`` (particles broken out of each
        class, from the broken mass and the mass-weighted mean particle volume of the
        class, mass uniform in log d) is added.

    Returns
    -------
    xarray.Dataset
        dims ``displacement`` (k) x ``aperture`` (n + 1, m, descending, pan 0):
        ``mass_retained`` (kg), ``mass_fraction`` (1), ``cumulative_passing`` (1),
        ``broken_mass`` (kg, cumulative), ``selection`` (1, cumulative selection table),
        [``n_broken`` (1, cumulative)]; on ``displacement``: ``stress`` (Pa); on
        ``aperture``: ``upper_size`` (m), ``diameter`` (m).  The initial feed is
        ``feed_mass`` on ``aperture``.
    """
    grid, path = result.grid, result.path
    mass = result.mass
    total = mass.sum(axis=1, keepdims=True)
    broken_cum = np.cumsum(result.broken, axis=0)
    coords = {
        "displacement": (
            "displacement",
            path.displacement.copy(),
            {"units": "m", "long_name": "platen displacement"},
        ),
        "aperture": (
            "aperture",
            grid.apertures,
            {"units": "m", "long_name": "sieve aperture (lower class edge; 0 = pan)"},
        ),
    }
    data = {
        "mass_retained": (
            ("displacement", "aperture"),
            mass,
            {"units": "kg", "long_name": "mass retained on each sieve"},
        ),
        "mass_fraction": (
            ("displacement", "aperture"),
            mass / total,
            {"units": "1", "long_name": "mass fraction retained on each sieve"},
        ),
        "cumulative_passing": (
            ("displacement", "aperture"),
            _passing(mass),
            {"units": "1", "long_name": "cumulative mass fraction passing the aperture"},
        ),
        "broken_mass": (
            ("displacement", "aperture"),
            broken_cum,
            {"units": "kg", "long_name": "mass broken out of each class so far (cumulative)"},
        ),
        "selection": (
            ("displacement", "aperture"),
            result.selection,
            {"units": "1", "long_name": "cumulative selection P(d, stress) of untested particles"},
        ),
        "stress": (
            "displacement",
            path.stress.copy(),
            {"units": "Pa", "long_name": "bed stress on the platen"},
        ),
        "feed_mass": (
            "aperture",
            result.feed.copy(),
            {"units": "kg", "long_name": "mass retained on each sieve before compression"},
        ),
        "upper_size": (
            "aperture",
            grid.upper,
            {"units": "m", "long_name": "upper edge of the size class"},
        ),
        "diameter": (
            "aperture",
            grid.diameters,
            {"units": "m", "long_name": "representative (geometric mean) class diameter"},
        ),
    }
    if density is not None:
        if not (np.isfinite(density) and density > 0):
            raise PBMError(f"density must be > 0 kg/m^3, got {density}")
        per_kg = np.nan_to_num(grid.mean_inverse_volume(), nan=0.0) / density
        data["n_broken"] = (
            ("displacement", "aperture"),
            broken_cum * per_kg,
            {"units": "1", "long_name": "number of particles broken out of each class so far"},
        )
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(
        {
            "model": MODEL_NAME,
            "load_memory": int(result.memory),
            "parent_points": int(result.parent_points),
            "top_size_m": float(grid.edges[0]),
        }
    )
    return ds


def regroup(ds: xr.Dataset, apertures) -> xr.Dataset:
    """Regroup a PBM Dataset on a fine grid onto a sieve series (exact for nested grids).

    ``mass_retained``, ``broken_mass``, ``feed_mass`` and ``n_broken`` are summed;
    ``mass_fraction`` and ``cumulative_passing`` recomputed; per-class ``selection``,
    ``diameter`` and ``upper_size`` are dropped.
    """
    from pbm.grid import SizeGrid

    edges = np.concatenate([[float(ds["upper_size"].values[0])], ds["aperture"].values[:-1]])
    m = SizeGrid(edges).sieve_map(apertures)
    a = np.asarray(apertures, dtype=float)
    a = np.concatenate([a[a > 0], [0.0]])
    out = {}
    for name in ("mass_retained", "broken_mass", "n_broken"):
        if name in ds:
            out[name] = (("displacement", "aperture"), ds[name].values @ m.T, ds[name].attrs)
    out["feed_mass"] = ("aperture", m @ ds["feed_mass"].values, ds["feed_mass"].attrs)
    mass = out["mass_retained"][1]
    out["mass_fraction"] = (("displacement", "aperture"), mass / mass.sum(axis=1, keepdims=True),
                            ds["mass_fraction"].attrs)
    out["cumulative_passing"] = (("displacement", "aperture"), _passing(mass),
                                 ds["cumulative_passing"].attrs)
    out["stress"] = ds["stress"]
    coords = {
        "displacement": ds["displacement"],
        "aperture": ("aperture", a, ds["aperture"].attrs),
    }
    res = xr.Dataset(out, coords=coords)
    res.attrs.update(ds.attrs)
    return res


def _umask() -> int:
    """The process umask, read without changing it where the system allows (Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return umask


def _atomic_write(path, write) -> Path:
    """``write(tmp)`` on ``.NAME.XXXXXXXX.tmp`` beside ``path``, then rename it to ``path``.

    The same contract as ``dem.results.atomic_write`` (which pbm may not import): the
    temporary file is flushed to disk, given the permissions of a normal new file and renamed
    with :func:`os.replace` (atomic on POSIX); on any exception, ``KeyboardInterrupt``
    included, it is removed and ``path`` keeps its previous content.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        try:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        except OSError:
            pass
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write ``ds`` to netCDF atomically: a temporary name beside ``path``, then rename."""
    return _atomic_write(path, lambda tmp: ds.to_netcdf(tmp))
