"""Recording files besides the CSV tables: ``recording.toml`` (the set-up of a recording
folder), the CSV and netCDF writers and the netCDF reader.

:func:`read_setup` reads the set-up as labs write it: keys the code does not use are kept as
metadata (and listed by :func:`setup_report`), a free-text value where a table is expected
(``apparatus = "TA XTPlus texture analyser"``) is kept as that table's ``description`` with
a warning, and only the values a computation uses are checked hard (type, dimension,
range), naming the file, line and key. ``[columns]`` maps headers to canonical names and
``[file."NAME"]`` gives per-file instructions (kind, stage, delimiter, decimal, values,
basis, label). The writers write atomically (:func:`multiscale.archive.atomic_write`): a
temporary file beside the target, then a rename.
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
from multiscale.columns import KINDS
from multiscale.errors import MultiscaleError, RecordingError
from multiscale.tables import FILE_UNIT
from multiscale.units import parse_unit, split_header

#: recording.toml values a computation uses, with their check: a number >= 0 in the key's
#: unit ("unit"), a number in [low, high], or text. Looked up at the top level and in [bed]
#: (the DEM confirmation) and [material_properties].
_USED_NUMBERS = {
    "die_diameter_mm": "unit", "bed_height_mm": "unit", "compression_mm": "unit",
    "max_stress_Pa": "unit", "max_force_N": "unit", "smallest_fragment_mm": "unit",
    "youngs_modulus_GPa": "unit", "wall_youngs_modulus_GPa": "unit",
    "poisson": (-1.0, 0.5), "poisson_ratio": (-1.0, 0.5), "wall_poisson_ratio": (-1.0, 0.5),
    "dmax_ratio": (0.0, 1.0), "n_particles": (1, math.inf), "particle_density_kg_m3": "unit",
}
_USED_TEXT = ("material", "name", "compression_reference")
#: keys that hold a table (free text there becomes the table's description)
_SETUP_TABLES = ("apparatus", "material_properties", "bed", "columns", "file")
_FILE_KEYS = {
    "kind": (*KINDS, "ignore"), "delimiter": (",", ";", "\t", "tab", "comma", "semicolon"),
    "decimal": (".", ",", "point", "comma"),
    "values": ("mass_retained", "percent_retained", "cumulative_passing"),
    "basis": ("number", "volume", "mass", "area"), "stage": None, "label": None,
    "sheet": None,
}


def setup_report(path: str | os.PathLike) -> tuple[dict, list[str], dict]:
    """Read ``recording.toml``: ``(setup, warnings, unused)``.

    ``unused`` maps the dotted keys no computation reads to their values (kept as metadata);
    ``warnings`` say what was kept in another form than written.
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

    def fail(key: str, name: str, value, fault: str):
        raise RecordingError(path, line_of(key), f"{name} = {value!r}: {fault}")

    warnings: list[str] = []
    unused: dict = {}
    for key in _SETUP_TABLES:
        if key in setup and not isinstance(setup[key], dict):
            if key in ("columns", "file"):
                if key == "file" and isinstance(setup[key], list):
                    continue  # an old-style list of file names: metadata
                fail(key, key, setup[key], "must be a table ([columns] header = name; "
                     "[file.\"NAME\"] kind = ...)")
            warnings.append(f"{path.name}: {key} = {setup[key]!r} is not a table: kept as "
                            f"{key}.description")
            setup[key] = {"description": setup[key]}

    def check(table: dict, prefix: str) -> None:
        for key, value in table.items():
            name = prefix + key
            if isinstance(value, dict):
                if prefix == "" and key in ("columns", "file"):
                    continue
                check(value, name + ".")
                continue
            number = isinstance(value, int | float) and not isinstance(value, bool)
            rule = _USED_NUMBERS.get(key)
            if rule == "unit":
                if not (number and math.isfinite(value) and value >= 0):
                    fail(key, name, value, f"must be a finite number >= 0 (in "
                         f"{key.rpartition('_')[2]})")
            elif rule is not None:
                low, high = rule
                if not number or not low <= value <= high:
                    fail(key, name, value, f"must be a number in [{low:g}, {high:g}]")
                if key == "n_particles" and value != int(value):
                    fail(key, name, value, "must be a whole number")
            elif key in _USED_TEXT and prefix == "":
                if not isinstance(value, str):
                    fail(key, name, value, "must be text")
            else:
                unused[name] = value

    check(setup, "")
    columns = setup.get("columns", {})
    for header, target in columns.items():
        if not isinstance(target, str) or not target.strip():
            fail(header, f"columns.{header}", target, "must be a canonical column name "
                 "(e.g. \"crushing_force_N\")")
        _, unit, bad = split_header(target)
        if bad is not None:
            fail(header, f"columns.{header}", target, f"unit {bad!r} not understood")
    files = setup.get("file", {}) if isinstance(setup.get("file"), dict) else {}
    for name, entry in files.items():
        if not isinstance(entry, dict):
            fail(name, f"file.{name}", entry, "must be a table (kind = ..., stage = ...)")
        for key, value in entry.items():
            allowed = _FILE_KEYS.get(key, ())
            if key not in _FILE_KEYS:
                warnings.append(f"{path.name}: file.{name}.{key} is not a file instruction "
                                f"({', '.join(_FILE_KEYS)}): kept, not used")
                unused[f"file.{name}.{key}"] = value
            elif allowed is None:
                if not isinstance(value, str | int | float) or isinstance(value, bool):
                    fail(key, f"file.{name}.{key}", value, "must be text or a number")
            elif value not in allowed:
                fail(key, f"file.{name}.{key}", value, f"use one of {', '.join(allowed)}")
    return setup, warnings, unused


def read_setup(path: str | os.PathLike) -> dict:
    """Read and check a ``recording.toml`` (material, apparatus, set-up): the dict of
    :func:`setup_report` (a fault names the file and, where the key is found, its line)."""
    return setup_report(path)[0]


def file_options(setup: dict, name: str) -> dict:
    """The ``[file."NAME"]`` instructions of a file, in the readers' spelling."""
    files = setup.get("file", {}) if isinstance(setup.get("file"), dict) else {}
    entry = dict(files.get(name, {}))
    spell = {"tab": "\t", "\\t": "\t", "comma": ",", "semicolon": ";", "point": "."}
    if "delimiter" in entry:
        entry["delimiter"] = spell.get(entry["delimiter"], entry["delimiter"])
    if "decimal" in entry:
        entry["decimal"] = {"comma": ",", "point": "."}.get(entry["decimal"], entry["decimal"])
    return entry


# --------------------------------------------------------------------------- writers


def _format(value) -> str:
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else format(float(value), ".12g")
    return str(value)


def _file_unit(dimension: str) -> tuple[str, float, float]:
    """The column suffix a writer uses for a dimension, and its (scale, offset) to SI."""
    suffix = FILE_UNIT[dimension]
    unit = parse_unit(suffix.replace("_", "/") if suffix != "1_s" else "1/s")
    return suffix, unit.scale, unit.offset


def _file_column(name: str, var: xr.DataArray) -> tuple[str, float, float]:
    """Column name and the SI -> file (scale, offset) for writing a variable: the file's own
    column name when the variable carries one, else the name with its SI unit."""
    file_column = var.attrs.get("file_column")
    if file_column:
        _, unit, _ = split_header(file_column)
        if unit is not None:
            return file_column, unit.scale, unit.offset
        return file_column, 1.0, 0.0
    units = var.attrs.get("units", "1")
    dimension = {"m": "length", "N": "force", "kg": "mass", "s": "time", "m s-1": "speed",
                 "s-1": "rate"}.get(units)
    if dimension is not None:
        suffix, scale, offset = _file_unit(dimension)
        return f"{name}_{suffix}", scale, offset
    if units not in ("1", ""):
        return f"{name} ({units})", 1.0, 0.0
    return name, 1.0, 0.0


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
        if key in ("source_file", "recording_kind", "aperture_order_in_file",
                   "sieve_table_shape"):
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
            name, scale, offset = q.name, 1.0, 0.0
        elif var.attrs.get("units") == "1" and q.dimension != "fraction":
            name, scale, offset = f"{q.name}_pct", 0.01, 0.0  # fractions of a percent table
        else:
            suffix, scale, offset = _file_unit(q.dimension)
            name = f"{q.name}_{suffix}"
        names.append(name)
        columns.append((var.values - offset) / scale if var.dtype.kind == "f" else var.values)
    for vname, var in table.variables.items():
        if vname in quantity_names or vname == dim or var.dims != (dim,):
            continue
        name, scale, offset = _file_column(str(vname), var)
        names.append(name)
        columns.append((var.values - offset) / scale if var.dtype.kind == "f" else var.values)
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
