"""Recording files besides the CSV tables: ``recording.toml`` (the set-up of a recording
folder), the CSV and netCDF writers and the netCDF reader.

:func:`read_setup` checks the set-up's values (numbers with a unit finite and >= 0, text
where text belongs) and names the file and line of a fault. The writers write atomically
(:func:`multiscale.archive.atomic_write`): a temporary file beside the target, then a rename.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import tomllib
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale.archive import atomic_write
from multiscale.errors import MultiscaleError, RecordingError
from multiscale.tables import _FILE_UNIT, _SI_SUFFIX, KINDS, UNITS, _split_unit

#: unit suffixes of recording.toml values (besides those of the CSV columns)
_SETUP_UNITS = set(UNITS) | {"Pa", "kPa", "MPa", "GPa", "Hz", "kg_m3", "g_cm3", "J", "deg"}
#: unitless recording.toml values that must be numbers: name -> (low, high) bounds
_SETUP_NUMBERS = {
    "poisson": (-1.0, 0.5),
    "poisson_ratio": (-1.0, 0.5),
    "wall_poisson_ratio": (-1.0, 0.5),
    "dmax_ratio": (0.0, 1.0),
    "n_particles": (1, math.inf),
}
#: recording.toml values that are one number (the diagnosis and the DEM confirmation use them)
_SETUP_SCALARS = (
    "die_diameter_mm",
    "bed_height_mm",
    "compression_mm",
    "max_stress_Pa",
    "max_force_N",
    "smallest_fragment_mm",
    "poisson",
)
#: recording.toml keys that hold a table, and keys that hold text
_SETUP_TABLES = ("apparatus", "material_properties", "bed")
_SETUP_TEXT = ("material", "name", "compression_reference")


def read_setup(path: str | os.PathLike) -> dict:
    """Read and check a ``recording.toml`` (material, apparatus, set-up).

    Values whose key ends in a unit (``die_diameter_mm``, ``max_stress_Pa``,
    ``youngs_modulus_GPa``) must be finite numbers >= 0; ``poisson_ratio`` (and ``poisson``)
    lie in [-1, 0.5], ``dmax_ratio`` in [0, 1], ``n_particles`` is a whole number >= 1;
    ``material`` is text; ``[apparatus]``, ``[material_properties]`` and ``[bed]`` are
    tables. A fault names the file and, where the key is found, its line.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise RecordingError(path, None, f"cannot read the file ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise RecordingError(path, None, "not UTF-8 text") from exc
    try:
        setup = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        where = re.search(r"at line (\d+)", str(exc))
        line = int(where.group(1)) if where else None
        raise RecordingError(path, line, f"invalid TOML ({exc})") from exc
    lines = text.splitlines()

    def line_of(key: str) -> int | None:
        pattern = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
        return next((i + 1 for i, t in enumerate(lines) if pattern.match(t)), None)

    def check(table: dict, prefix: str) -> None:
        for key, value in table.items():
            name = prefix + key
            fault = None
            suffix = key.rpartition("_")[2]
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if key in _SETUP_TABLES and not isinstance(value, dict):
                fault = "must be a table"
            elif key in _SETUP_TEXT and not isinstance(value, str):
                fault = "must be text"
            elif key in _SETUP_NUMBERS:
                low, high = _SETUP_NUMBERS[key]
                if not number or not low <= value <= high:
                    fault = f"must be a number in [{low:g}, {high:g}]"
                elif key == "n_particles" and value != int(value):
                    fault = "must be a whole number"
            elif "_" in key and suffix in _SETUP_UNITS:
                items = value if isinstance(value, list) and key not in _SETUP_SCALARS else [value]
                if not all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    and v >= 0
                    for v in items
                ):
                    fault = f"must be a finite number >= 0 (in {suffix})"
            if fault is not None:
                raise RecordingError(path, line_of(key), f"{name} = {value!r}: {fault}")
            if isinstance(value, dict):
                check(value, name + ".")

    check(setup, "")
    return setup


# --------------------------------------------------------------------------- writers


def _format(value) -> str:
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else format(float(value), ".12g")
    return str(value)


def _file_column(name: str, var: xr.DataArray) -> tuple[str, float]:
    """Column name and SI->file factor for writing a variable."""
    file_column = var.attrs.get("file_column")
    if file_column:
        _, suffix = _split_unit(file_column)
        if suffix is not None:
            return file_column, 1.0 / UNITS[suffix][1]
        return file_column, 1.0
    units = var.attrs.get("units", "1")
    if units in _SI_SUFFIX:
        return f"{name}_{_SI_SUFFIX[units]}", 1.0
    return name, 1.0


def write_csv(ds: xr.Dataset, path: str | os.PathLike, kind: str | None = None) -> None:
    """Write a Dataset as read by the ``read_<kind>`` reader back to the CSV format.

    Required quantities are written in the DESIGN.md file units (mm, N, g, s); covariates in
    the unit of their original column (``file_column`` attribute) or their SI unit. String
    attributes become ``# key: value`` lines (``source_file``/``recording_kind`` excepted).
    Floats are written with 12 significant digits, so a round trip is exact to ~1e-12.
    """
    kind = kind or ds.attrs.get("recording_kind")
    if kind not in KINDS:
        raise MultiscaleError(f"write_csv: unknown kind {kind!r}; use one of {', '.join(KINDS)}")
    _, dim, quantities = KINDS[kind]
    lines = []
    for key, value in ds.attrs.items():
        if key in ("source_file", "recording_kind", "aperture_order_in_file"):
            continue
        if key == "comments":
            lines += [f"# {c}" for c in str(value).splitlines()]
            continue
        lines.append(f"# {key}: {' '.join(str(value).split())}")
    if kind == "sieve":
        flat = ds.drop_vars("stage_value", errors="ignore")
        flat = flat.stack(row=("test", "stage", "aperture")).dropna("row", subset=["mass_retained"])
        flat = flat.reset_index("row").rename({"test": "test_id"})
        flat = flat.rename({"mass_retained": "mass"})
        table = flat
        dim = "row"
    else:
        table = ds
    names, columns = [], []
    quantity_names = set()
    for q in quantities:
        if q.name not in table.variables:
            continue
        quantity_names.add(q.name)
        var = table[q.name]
        if q.dimension is None:
            name, factor = q.name, 1.0
        else:
            name, factor = (
                f"{q.name}_{_FILE_UNIT[q.dimension]}",
                1.0 / UNITS[_FILE_UNIT[q.dimension]][1],
            )
        names.append(name)
        columns.append(var.values * factor if var.dtype.kind == "f" else var.values)
    for vname, var in table.variables.items():
        if vname in quantity_names or vname == dim or var.dims != (dim,):
            continue
        name, factor = _file_column(str(vname), var)
        names.append(name)
        columns.append(var.values * factor if var.dtype.kind == "f" else var.values)
    buffer = io.StringIO()
    for line in lines:
        buffer.write(line + "\n")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    for row in zip(*columns, strict=True):
        writer.writerow([_format(v) for v in row])
    text = buffer.getvalue()

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    atomic_write(path, write)


def write_netcdf(ds: xr.Dataset, path: str | os.PathLike) -> None:
    """Write a Dataset to netCDF atomically (temporary file in the same folder, then rename)."""
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp))


def _check_netcdf3_complete(path: Path) -> None:
    """A truncated classic (netCDF-3) file reads as zeros through the netCDF library: refuse it.

    scipy's reader checks every variable's extent against the bytes in the file.
    """
    from scipy.io import netcdf_file

    try:
        with netcdf_file(path, "r", mmap=False) as nc:
            for var in nc.variables.values():
                _ = var.data
    except (OSError, ValueError, TypeError, IndexError, KeyError, OverflowError) as exc:
        raise RecordingError(path, None, f"truncated or damaged netCDF-3 file ({exc})") from exc


def read_netcdf(path: str | os.PathLike) -> xr.Dataset:
    """Load a netCDF file fully into memory (the file is closed on return).

    A missing, unreadable, truncated or garbage file is a :class:`RecordingError`.
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise RecordingError(path, None, f"cannot read the file ({exc.strerror or exc})") from exc
    if magic[:3] == b"CDF":
        _check_netcdf3_complete(path)
    try:
        return xr.load_dataset(path)
    except (OSError, ValueError, RuntimeError) as exc:
        raise RecordingError(path, None, f"cannot read netCDF ({exc})") from exc
