"""netCDF archives: one file per run, groups per stage, written atomically.

An archive holds one group per stage of a study (``recordings``, ``fits``, ``dem``, ``pbm``,
``comparison``, ...), written with :class:`xarray.DataTree` so that it opens with
``xarray.open_datatree``, ``xarray.open_dataset(path, group=...)`` and ``ncdump``.

Every write goes to a temporary file in the target directory that is renamed over the target
only when complete (:func:`os.replace` is atomic on POSIX), so an interrupted run never leaves
a half-written file behind.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import subprocess
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import xarray as xr

from dem.results import atomic_write, checksum_encoding
from multiscale import __version__
from multiscale.errors import MultiscaleError

__all__ = [
    "atomic_write",
    "netcdf_attrs",
    "provenance",
    "read_archive",
    "read_dataset",
    "write_archive",
    "write_dataset",
]


def _attr_value(value):
    """One attribute value in a form netCDF stores and gives back unchanged."""
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, str | int | float | np.integer | np.floating):
        return value
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, np.ndarray) and value.dtype.kind in "if" and value.ndim == 1:
        return value
    if value is None:
        return "none"
    return json.dumps(value, default=_json_default, sort_keys=True)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot store {type(value).__name__} in an archive attribute")


def netcdf_attrs(attrs: Mapping) -> dict:
    """Attributes made storable: booleans as 0/1, ``None`` as ``"none"``, mappings as JSON."""
    return {str(k): _attr_value(v) for k, v in attrs.items()}


def _storable(ds: xr.Dataset) -> xr.Dataset:
    out = ds.copy()
    out.attrs = netcdf_attrs(ds.attrs)
    for name in out.variables:
        out[name].attrs = netcdf_attrs(out[name].attrs)
    return out


def git_revision() -> str:
    """The source tree's git revision, or ``"unknown"`` when not run from a checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def provenance(configuration: Mapping | None = None, seed: int | None = None) -> dict:
    """Provenance attributes: package version, git revision, seed, configuration, timestamp."""
    attrs = {
        "package": "multiscale-breakage",
        "package_version": __version__,
        "git_revision": git_revision(),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    if seed is not None:
        attrs["seed"] = int(seed)
    if configuration is not None:
        attrs["configuration"] = json.dumps(configuration, default=_json_default, sort_keys=True)
    return attrs


def write_dataset(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write one Dataset to netCDF4 atomically, with checksums; returns the path."""
    storable = _storable(ds)
    return atomic_write(path, lambda tmp: storable.to_netcdf(
        tmp, engine="netcdf4", encoding=checksum_encoding(storable)))


def _unreadable(path: Path, exc: Exception) -> MultiscaleError:
    """The package's error for a file the netCDF library cannot read (empty, text, truncated,
    a missing group): the file and what the library said."""
    return MultiscaleError(f"{path}: not a readable netCDF archive ({type(exc).__name__}: "
                           f"{exc})")


def read_dataset(path: str | os.PathLike, group: str | None = None) -> xr.Dataset:
    """Read a Dataset (or one group of an archive) fully into memory and close the file."""
    path = Path(path)
    if not path.is_file():
        raise MultiscaleError(f"{path}: no such archive")
    try:
        with xr.open_dataset(path, group=group, engine="netcdf4") as ds:
            return ds.load()
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        raise _unreadable(path, exc) from exc


def write_archive(
    groups: Mapping[str, xr.Dataset], path: str | os.PathLike, attrs: Mapping | None = None
) -> Path:
    """Write several Datasets as the groups of one netCDF4 file, atomically, with a
    Fletcher-32 checksum on every numeric array (a damaged file fails to read).

    Parameters
    ----------
    groups : mapping of str to Dataset
        Group name (``"dem"``, ``"pbm/sieve"``, ...) to its Dataset.
    path : path-like
        The archive file.
    attrs : mapping, optional
        Attributes of the root group (provenance).
    """
    tree = {"/": xr.Dataset(attrs=netcdf_attrs(attrs or {}))}
    for name, ds in groups.items():
        tree["/" + name.strip("/")] = _storable(ds)
    dt = xr.DataTree.from_dict(tree)
    encoding = {group: checksum_encoding(ds) for group, ds in tree.items()}
    return atomic_write(path, lambda tmp: dt.to_netcdf(tmp, engine="netcdf4",
                                                       encoding=encoding))


def read_archive(path: str | os.PathLike) -> tuple[dict[str, xr.Dataset], dict]:
    """Read an archive back: (groups as in :func:`write_archive`, root attributes)."""
    path = Path(path)
    if not path.is_file():
        raise MultiscaleError(f"{path}: no such archive")
    try:
        with xr.open_datatree(path, engine="netcdf4") as dt:
            groups = {
                node.path.lstrip("/"): node.to_dataset().load()
                for node in dt.subtree
                if node.path != "/" and (node.has_data or node.attrs)
            }
            attrs = dict(dt.attrs)
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        raise _unreadable(path, exc) from exc
    return groups, attrs
