"""Readers and writers for the recording formats of DESIGN.md ("Recording formats").

Every reader turns one CSV file into an :class:`xarray.Dataset` in SI units (m, N, kg, s,
m s-1) with ``units`` and ``long_name`` on every variable, and rejects bad input with a
:class:`~multiscale.errors.RecordingError` naming the file, the 1-based line and the fault.

File conventions
----------------
* One header row; units in the column names (``diameter_mm``, ``crushing_force_N``).
  Known unit suffixes: length ``_mm _um _m``, force ``_N _kN _mN``, mass ``_g _kg _mg``,
  time ``_s _ms _min``, speed ``_mm_s _m_s _mm_min``. A required quantity may come in any
  known unit of its dimension (``diameter_um``); an unknown suffix on a quantity that has a
  unit - required, optional or a covariate of known meaning - (``diameter_in``,
  ``base_force_lb``, ``depth_furlong``, ``force_N_m``) is an error naming the column.
  Suffixes are case-sensitive (``MM`` is not ``mm``); quantity names are not. Two columns
  of one quantity (``diameter_mm`` and ``Diameter_um``) are an error.
* UTF-8 text, with or without a byte-order mark, any line ending. UTF-16 (a spreadsheet's
  "Unicode text"), ``;``/tab separators and a units row under the header (``mm``, ``(N)``)
  are refused with a hint. Numbers are ASCII decimals (``1.5e-3``; not ``1,5``, ``1_0`` or
  non-ASCII digits); ``nan``/``inf`` are never a value of a required quantity.
* Lines starting with ``#`` are metadata ``key: value`` pairs (keys lower-cased, spaces
  become ``_``) and go into ``Dataset.attrs``; ``#`` lines without a colon are comments,
  joined into ``attrs["comments"]``. Blank lines are ignored. After the header, a ``#`` line
  with as many fields as the header is a data row (a spreadsheet's ``#N/A`` in the first
  column), refused by the number check rather than skipped.
* Any extra column is a covariate kept as a variable on the file's row dimension: numeric
  columns (empty or ``nan`` cells become NaN; ``inf`` is refused; text in a column with a
  unit is refused) are SI-converted when they carry a known unit suffix
  (``depth_mm`` -> variable ``depth`` in m; the file column is kept in the ``file_column``
  attribute); other columns are kept as strings. ``preload_N``, ``preload_cycles``,
  ``loading_rate_mm_s``, ``layer``, ``depth_mm``, ``compression_mm`` and ``cycle`` get their
  documented long names.
* Forces in ``crushing.csv`` must be finite and >= 0. Forces in force-displacement curves
  (``curves.csv``, ``bed_curve.csv``) must be finite but may be slightly negative: a tared
  load cell reads noise around zero before contact. A fragment more than twice its parent's
  diameter is refused (a unit slip).
* ``recording.toml`` is checked by :func:`read_setup` (numbers with a unit finite and >= 0).
* ``sieve.csv``: within each (test, stage) the rows must list apertures in strictly
  monotonic order, and the same direction throughout the file (descending as a sieve stack
  is stacked, pan last, or ascending, pan first); the Dataset is always descending with the
  pan (aperture 0) last. Sieves missing from one stack but present in another are NaN.

The writers (:func:`write_csv`, :func:`write_netcdf`) write atomically: a temporary file in
the target directory, then :func:`os.replace`.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale.archive import atomic_write
from multiscale.errors import MultiscaleError, RecordingError

__all__ = [
    "KINDS",
    "builtin_recordings",
    "read_bed_curve",
    "read_crushing",
    "read_curves",
    "read_fragments",
    "read_netcdf",
    "read_recording",
    "read_recording_folder",
    "read_setup",
    "read_sieve",
    "write_csv",
    "write_netcdf",
]

#: unit suffix -> (dimension, factor to SI, SI unit)
UNITS: dict[str, tuple[str, float, str]] = {
    "mm": ("length", 1e-3, "m"),
    "um": ("length", 1e-6, "m"),
    "m": ("length", 1.0, "m"),
    "N": ("force", 1.0, "N"),
    "kN": ("force", 1e3, "N"),
    "mN": ("force", 1e-3, "N"),
    "g": ("mass", 1e-3, "kg"),
    "kg": ("mass", 1.0, "kg"),
    "mg": ("mass", 1e-6, "kg"),
    "s": ("time", 1.0, "s"),
    "ms": ("time", 1e-3, "s"),
    "min": ("time", 60.0, "s"),
    "mm_s": ("speed", 1e-3, "m s-1"),
    "m_s": ("speed", 1.0, "m s-1"),
    "mm_min": ("speed", 1e-3 / 60.0, "m s-1"),
}
# longest first so that "rate_mm_s" splits as ("rate", "mm_s"), not ("rate_mm", "s")
_SUFFIXES = sorted(UNITS, key=len, reverse=True)
#: the unit each kind's writer uses for a dimension (the DESIGN.md file units)
_FILE_UNIT = {"length": "mm", "force": "N", "mass": "g", "time": "s", "speed": "mm_s"}
_SI_SUFFIX = {"m": "m", "N": "N", "kg": "kg", "s": "s", "m s-1": "m_s"}

#: long names of the covariates with a documented meaning (DESIGN.md)
KNOWN_COVARIATES: dict[str, str] = {
    "preload": "preload force applied below the strength before the crushing test",
    "preload_cycles": "number of preload cycles before the crushing test",
    "loading_rate": "platen loading rate",
    "layer": "bed layer the sample came from",
    "depth": "depth in the bed the sample came from",
    "compression": "bed compression",
    "cycle": "compression cycle of the same bed",
}


@dataclass(frozen=True)
class _Quantity:
    name: str  # variable name in the Dataset
    dimension: str | None  # None: dimensionless / identifier
    long_name: str
    required: bool = True
    kind: str = "float"  # "float", "int", "str"


#: kind -> (file name, row dimension, quantities)
KINDS: dict[str, tuple[str, str, tuple[_Quantity, ...]]] = {
    "crushing": (
        "crushing.csv",
        "test",
        (
            _Quantity("particle_id", None, "particle identifier", kind="int"),
            _Quantity("diameter", "length", "particle diameter"),
            _Quantity("crushing_force", "force", "crushing force"),
            _Quantity(
                "broken",
                None,
                "particle broke at this force (0: right-censored)",
                required=False,
                kind="int",
            ),
        ),
    ),
    "curves": (
        "curves.csv",
        "sample",
        (
            _Quantity("particle_id", None, "particle identifier", required=False, kind="int"),
            _Quantity("time", "time", "time"),
            _Quantity("displacement", "length", "probe displacement"),
            _Quantity("force", "force", "probe force"),
            _Quantity("diameter", "length", "particle diameter", required=False),
        ),
    ),
    "fragments": (
        "fragments.csv",
        "fragment",
        (
            _Quantity("particle_id", None, "parent particle identifier", kind="int"),
            _Quantity("parent_diameter", "length", "parent particle diameter"),
            _Quantity("fragment_size", "length", "fragment Feret diameter"),
        ),
    ),
    "sieve": (
        "sieve.csv",
        "row",
        (
            _Quantity("test_id", None, "sieve test identifier", kind="int"),
            _Quantity("stage", None, "stage of the test (before/after or a number)", kind="str"),
            _Quantity("aperture", "length", "sieve aperture (0: pan)"),
            _Quantity("mass", "mass", "mass retained"),
        ),
    ),
    "bed_curve": (
        "bed_curve.csv",
        "sample",
        (
            _Quantity("test_id", None, "bed test identifier", kind="int"),
            _Quantity("displacement", "length", "platen displacement"),
            _Quantity("force", "force", "platen force"),
            _Quantity("base_force", "force", "force on the base", required=False),
        ),
    ),
}

#: dimension of the covariates with a documented meaning that carry a unit (DESIGN.md)
_COVARIATE_DIMENSION = {
    "preload": "force",
    "loading_rate": "speed",
    "depth": "length",
    "compression": "length",
}

_INT_LIMIT = 2**62
#: a fragment's Feret diameter above this multiple of its parent's diameter is a fault (a
#: unit slip, a misplaced decimal point): a fragment cannot be that much larger than the
#: particle it came from, whatever the size definitions (built-in data: at most 0.97)
_FRAGMENT_LIMIT = 2.0
#: a number as a CSV cell may write it: ASCII decimal, optional exponent, or nan/inf.
#: Stricter than :func:`float`, which also takes "1_000" and non-ASCII digits ("١").
_NUMBER = re.compile(
    r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|[+-]?(nan|inf|infinity)", re.IGNORECASE
)


# --------------------------------------------------------------------------- table level


@dataclass
class _Table:
    path: Path
    metadata: dict[str, str]
    header: list[str]
    header_line: int
    rows: list[list[str]]
    lines: list[int]


def _looks_utf16(raw: bytes) -> bool:
    """A UTF-16 byte-order mark, or ASCII text with a NUL byte after (or before) each byte."""
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return True
    head = raw[:16]
    return len(head) >= 4 and (not any(head[1::2]) or not any(head[0::2])) and any(head)


def _spreadsheet_error_row(line: str, header: list[str] | None) -> bool:
    """After the header, a ``#`` line with as many fields as the header is a data row whose
    first cell is a spreadsheet error (``#N/A``, ``#VALUE!``), not a comment to skip."""
    if header is None or len(header) < 2:
        return False
    try:
        return len(next(csv.reader(io.StringIO(line)))) == len(header)
    except (csv.Error, StopIteration):
        return False


def _read_table(path: str | os.PathLike) -> _Table:
    """Split a recording CSV into metadata, header and rows, remembering line numbers."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RecordingError(path, None, f"cannot read the file ({exc.strerror or exc})") from exc
    if _looks_utf16(raw):
        raise RecordingError(path, 1, "UTF-16 text (a 'Unicode text' export?): save as UTF-8 CSV")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise RecordingError(path, line, "not UTF-8 text") from exc
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise RecordingError(path, line, "NUL byte in the file")
    metadata: dict[str, str] = {}
    comments: list[str] = []
    header: list[str] | None = None
    header_line = 0
    rows: list[list[str]] = []
    lines: list[int] = []
    for number, line in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), 1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#") and not _spreadsheet_error_row(line, header):
            body = stripped[1:].strip()
            key, sep, value = body.partition(":")
            key = "_".join(key.strip().lower().split())
            if sep and key and key.replace("_", "").isalnum():
                if key in metadata:
                    raise RecordingError(path, number, f"metadata key {key!r} given twice")
                metadata[key] = value.strip()
            elif body:
                comments.append(body)
            continue
        try:
            fields = next(csv.reader(io.StringIO(line), strict=True))
        except (csv.Error, StopIteration) as exc:
            raise RecordingError(path, number, f"malformed CSV line ({exc})") from exc
        fields = [f.strip() for f in fields]
        if header is None:
            header, header_line = fields, number
            continue
        if len(fields) != len(header):
            raise RecordingError(
                path, number, f"{len(fields)} fields where the header has {len(header)}"
            )
        rows.append(fields)
        lines.append(number)
    if header is None:
        raise RecordingError(path, None, "no header row")
    if comments:
        metadata["comments"] = "\n".join(comments)
    return _Table(path, metadata, header, header_line, rows, lines)


def _split_unit(column: str) -> tuple[str, str | None]:
    """``"depth_mm"`` -> ``("depth", "mm")``; a column without a known suffix -> (name, None)."""
    for suffix in _SUFFIXES:
        if column.endswith("_" + suffix) and len(column) > len(suffix) + 1:
            return column[: -len(suffix) - 1].lower(), suffix
    return column.lower(), None


def _unknown_unit(column: str, dimensions: dict[str, str]) -> tuple[str, str] | None:
    """(dimension, unit) when ``column`` is a quantity with a unit (``dimensions``: name ->
    dimension) followed by something that is not a known unit (``force_lb``,
    ``diameter_mm_h``, ``force_N_m``); None otherwise (``preload_cycles`` is a name)."""
    low = column.lower()
    if low in KNOWN_COVARIATES:
        return None
    for name in sorted(dimensions, key=len, reverse=True):
        if low.startswith(name + "_"):
            token = column[len(name) + 1 :]
            return None if token in UNITS else (dimensions[name], token)
    return None


@dataclass
class _Column:
    index: int
    name: str
    factor: float
    units: str
    file_column: str


def _locate_columns(
    table: _Table, quantities: tuple[_Quantity, ...], reserved: set[str]
) -> tuple[dict[str, _Column], list[_Column]]:
    """Map the header onto the kind's quantities; the rest are covariates."""
    path, line = table.path, table.header_line
    wanted = {q.name: q for q in quantities}
    # quantities that carry a unit: the kind's own, and the covariates of known meaning
    dimensions = dict(_COVARIATE_DIMENSION)
    dimensions.update({q.name: q.dimension for q in quantities if q.dimension is not None})
    found: dict[str, _Column] = {}
    covariates: list[_Column] = []
    seen: dict[str, str] = {}
    if len(table.header) == 1:
        for sep, what in ((";", "';'"), ("\t", "tabs"), ("|", "'|'")):
            if sep in table.header[0]:
                raise RecordingError(
                    path,
                    line,
                    f"missing column(s): the header is one column: separated by {what}? "
                    "use commas",
                )
    for index, column in enumerate(table.header):
        if not column:
            raise RecordingError(path, line, f"empty column name (column {index + 1})")
        if not column.isprintable():
            raise RecordingError(
                path, line, f"column {index + 1} name {column[:40]!r} has a control character"
            )
        base, suffix = _split_unit(column)
        unknown = _unknown_unit(column, dimensions)
        if unknown is not None:
            dimension, token = unknown
            raise RecordingError(
                path,
                line,
                f"unknown unit suffix '_{token}' in column {column!r} "
                f"(a {dimension}: use one of "
                f"{', '.join('_' + s for s, u in UNITS.items() if u[0] == dimension)})",
            )
        if base in seen:
            raise RecordingError(
                path, line, f"columns {seen[base]!r} and {column!r} give the same quantity"
            )
        seen[base] = column
        q = wanted.get(base)
        if q is not None:
            if q.dimension is None and suffix is not None:
                raise RecordingError(path, line, f"column {column!r}: {base} takes no unit")
            if q.dimension is not None:
                if suffix is None:
                    raise RecordingError(
                        path,
                        line,
                        f"column {column!r}: {base} needs a unit suffix "
                        f"(e.g. {base}_{_FILE_UNIT[q.dimension]})",
                    )
                dim, factor, units = UNITS[suffix]
                if dim != q.dimension:
                    raise RecordingError(
                        path,
                        line,
                        f"column {column!r}: unit '_{suffix}' is a {dim}, "
                        f"{base} is a {q.dimension}",
                    )
            else:
                factor, units = 1.0, "1"
            found[base] = _Column(index, base, factor, units, column)
            continue
        if base in reserved:
            raise RecordingError(path, line, f"column {column!r} clashes with the name {base!r}")
        dimension = _COVARIATE_DIMENSION.get(base)
        if dimension is not None and suffix is None:
            raise RecordingError(
                path,
                line,
                f"column {column!r}: {base} needs a unit suffix "
                f"(e.g. {base}_{_FILE_UNIT[dimension]})",
            )
        if dimension is not None and UNITS[suffix][0] != dimension:
            raise RecordingError(
                path,
                line,
                f"column {column!r}: unit '_{suffix}' is a {UNITS[suffix][0]}, "
                f"{base} is a {dimension}",
            )
        if suffix is None:
            covariates.append(_Column(index, column, 1.0, "1", column))
        else:
            _, factor, units = UNITS[suffix]
            covariates.append(_Column(index, base, factor, units, column))
    missing = [q for q in quantities if q.required and q.name not in found]
    if missing:
        names = ", ".join(
            q.name + (f"_{_FILE_UNIT[q.dimension]}" if q.dimension else "") for q in missing
        )
        near = [
            c
            for c in table.header
            for q in missing
            if c.lower().startswith(q.name + "_") and _split_unit(c)[0] != q.name
        ]
        hint = f" ({', '.join(map(repr, near))}: an unknown unit?)" if near else ""
        raise RecordingError(path, line, f"missing column(s): {names}{hint}")
    return found, covariates


def _parse_float(text: str) -> float | None:
    """The number in a cell, or None when the cell is not an ASCII decimal (or nan/inf)."""
    if _NUMBER.fullmatch(text) is None:
        return None
    return float(text)


def _floats(table: _Table, col: _Column, *, allow_empty: bool = False) -> np.ndarray:
    out = np.empty(len(table.rows))
    for i, row in enumerate(table.rows):
        cell = row[col.index]
        if cell == "" and allow_empty:
            out[i] = np.nan
            continue
        value = _parse_float(cell)
        if allow_empty and value is not None and math.isnan(value):
            out[i] = np.nan  # "nan" is a missing value, as an empty cell
            continue
        if value is None or not math.isfinite(value):
            what = "empty" if cell == "" else f"{cell[:40]!r} is not a finite number"
            raise RecordingError(table.path, table.lines[i], f"{col.file_column}: {what}")
        out[i] = value * col.factor
        if not math.isfinite(out[i]):
            raise RecordingError(
                table.path, table.lines[i], f"{col.file_column}: {cell[:40]!r} overflows in SI"
            )
    return out


def _ints(table: _Table, col: _Column) -> np.ndarray:
    out = np.empty(len(table.rows), dtype=np.int64)
    for i, row in enumerate(table.rows):
        cell = row[col.index]
        value = _parse_float(cell)
        if value is None or not math.isfinite(value) or value != int(value):
            raise RecordingError(
                table.path, table.lines[i], f"{col.file_column}: {cell[:40]!r} is not an integer"
            )
        if abs(value) >= _INT_LIMIT:
            raise RecordingError(table.path, table.lines[i], f"{col.file_column}: too large")
        out[i] = int(value)
    return out


def _check(table: _Table, bad: np.ndarray, col: _Column, fault: str) -> None:
    """Raise for the first row where ``bad`` is true."""
    if bad.any():
        i = int(np.argmax(bad))
        raise RecordingError(
            table.path,
            table.lines[i],
            f"{col.file_column} = {table.rows[i][col.index][:40]!r}: " + fault,
        )


def _covariate_vars(table: _Table, covariates: list[_Column], dim: str) -> dict[str, xr.Variable]:
    out = {}
    for col in covariates:
        cells = [row[col.index] for row in table.rows]
        numeric = all(c == "" or _parse_float(c) is not None for c in cells)
        long_name = KNOWN_COVARIATES.get(col.name, col.name.replace("_", " "))
        attrs = {"long_name": long_name, "units": col.units, "file_column": col.file_column}
        if numeric:
            values = _floats(table, col, allow_empty=True)
            out[col.name] = xr.Variable(dim, values, attrs)
        elif col.units != "1" or col.name in _COVARIATE_DIMENSION:
            # a column with a unit is a number: text in it is a fault, not a text covariate
            i = next(i for i, c in enumerate(cells) if c and _parse_float(c) is None)
            raise RecordingError(
                table.path, table.lines[i], f"{col.file_column}: {cells[i][:40]!r} is not a number"
            )
        else:
            attrs["units"] = "1"
            out[col.name] = xr.Variable(dim, np.array(cells, dtype=str), attrs)
    return out


def _attrs(table: _Table, kind: str) -> dict[str, str]:
    attrs = dict(table.metadata)
    attrs["source_file"] = str(table.path)
    attrs["recording_kind"] = kind
    return attrs


def _var(dim, values, units: str, long_name: str) -> xr.Variable:
    return xr.Variable(dim, values, {"units": units, "long_name": long_name})


def _prepare(path, kind: str):
    _, dim, quantities = KINDS[kind]
    table = _read_table(path)
    reserved = {q.name for q in quantities} | {
        dim,
        "test",
        "stage",
        "stage_value",
        "aperture",
        "sample",
        "fragment",
        "row",
        "mass_retained",
        "particle_id",
        "test_id",
    }
    found, covariates = _locate_columns(table, quantities, reserved)
    _refuse_units_row(table)
    return table, dim, {q.name: q for q in quantities}, found, covariates


def _is_unit_token(cell: str) -> bool:
    """``mm``, ``(N)``, ``[g]``, ``mm/s``: a cell of a units row (spreadsheet exports)."""
    token = cell.strip().strip("()[]{}").strip()
    return token in UNITS or token.replace("/", "_") in UNITS or token in ("1", "-", "Pa", "%")


def _refuse_units_row(table: _Table) -> None:
    """A spreadsheet export with a units row under the header is refused, not read as data."""
    if not table.rows:
        return
    row = table.rows[0]
    units = [c for c in row if c and _is_unit_token(c)]
    if units and not any(c and _parse_float(c) is not None and c != "1" for c in row):
        raise RecordingError(
            table.path,
            table.lines[0],
            f"a units row under the header ({', '.join(units[:4])}): put each unit in its "
            f"column name (diameter_mm, force_N) and delete this row",
        )


def _need_rows(table: _Table, n: int, what: str) -> None:
    if len(table.rows) < n:
        raise RecordingError(table.path, None, f"{len(table.rows)} {what}: need at least {n}")


# --------------------------------------------------------------------------- readers


def read_crushing(path: str | os.PathLike, min_tests: int = 3) -> xr.Dataset:
    """Read a single-particle strength file (``crushing.csv``).

    Parameters
    ----------
    path : path-like
        CSV with ``particle_id, diameter_<length>, crushing_force_<force>`` and optionally
        ``broken`` (1 broke at that force, 0 had not broken: right-censored; default 1).
    min_tests : int
        Fewest broken tests accepted; a two-parameter strength distribution (paper Table 1)
        needs at least 3.

    Returns
    -------
    xarray.Dataset
        Dimension ``test`` (n,): coordinate ``particle_id`` (int64), variables ``diameter``
        (m), ``crushing_force`` (N), ``broken`` (int8) and any covariates; ``attrs`` hold the
        ``#`` metadata and ``source_file``.
    """
    table, dim, q, found, covariates = _prepare(path, "crushing")
    ids = _ints(table, found["particle_id"])
    _check_unique(table, ids, found["particle_id"])
    diameter = _floats(table, found["diameter"])
    _check(table, diameter <= 0, found["diameter"], "diameter must be positive")
    force = _floats(table, found["crushing_force"])
    _check(table, force < 0, found["crushing_force"], "negative force")
    if "broken" in found:
        broken = _ints(table, found["broken"])
        _check(table, (broken != 0) & (broken != 1), found["broken"], "broken must be 1 or 0")
    else:
        broken = np.ones(len(ids), dtype=np.int64)
    n_broken = int(broken.sum())
    if n_broken < min_tests:
        raise RecordingError(
            table.path, None, f"too few tests to fit: {n_broken} broken, need at least {min_tests}"
        )
    data = {
        "diameter": _var(dim, diameter, "m", q["diameter"].long_name),
        "crushing_force": _var(dim, force, "N", q["crushing_force"].long_name),
        "broken": _var(dim, broken.astype(np.int8), "1", q["broken"].long_name),
    }
    data.update(_covariate_vars(table, covariates, dim))
    coords = {"particle_id": _var(dim, ids, "1", q["particle_id"].long_name)}
    return xr.Dataset(data, coords=coords, attrs=_attrs(table, "crushing"))


def _check_unique(table: _Table, ids: np.ndarray, col: _Column) -> None:
    first: dict[int, int] = {}
    for i, value in enumerate(ids.tolist()):
        if value in first:
            raise RecordingError(
                table.path,
                table.lines[i],
                f"duplicate {col.file_column} {value} (first on line {table.lines[first[value]]})",
            )
        first[value] = i


def _check_constant_per_group(table, groups: np.ndarray, values: np.ndarray, col: _Column):
    """Every row of a group must carry the group's first value (NaN equal to NaN)."""
    first: dict[int, int] = {}
    for i, g in enumerate(groups.tolist()):
        j = first.setdefault(g, i)
        a, b = values[i], values[j]
        if not (a == b or (np.isnan(a) and np.isnan(b))):
            raise RecordingError(
                table.path,
                table.lines[i],
                f"{col.file_column} changes within id {g} "
                f"({table.rows[j][col.index]!r} on line {table.lines[j]})",
            )


def _check_time_increasing(table, groups, time, col, what="time"):
    last: dict[int, int] = {}
    for i, g in enumerate(groups.tolist()):
        j = last.get(g)
        if j is not None and not time[i] > time[j]:
            raise RecordingError(
                table.path,
                table.lines[i],
                f"{col.file_column} does not increase within "
                f"id {g} (line {table.lines[j]} has {table.rows[j][col.index]!r})",
            )
        last[g] = i


def read_curves(path: str | os.PathLike) -> xr.Dataset:
    """Read a texture-analyser force-displacement export (``curves.csv``).

    Parameters
    ----------
    path : path-like
        CSV with ``time_<time>, displacement_<length>, force_<force>`` and optionally
        ``particle_id`` (several curves in one file; default 0) and ``diameter_<length>`` of
        the tested particle (needed for the modulus; constant within a curve).

    Returns
    -------
    xarray.Dataset
        Dimension ``sample`` (n,): coordinate ``particle_id``, variables ``time`` (s),
        ``displacement`` (m), ``force`` (N), ``diameter`` (m, NaN when not given). Time must
        increase strictly within each curve; forces must be finite (small negative values,
        the tare noise of the load cell, are allowed).
    """
    table, dim, q, found, covariates = _prepare(path, "curves")
    _need_rows(table, 2, "samples")
    n = len(table.rows)
    ids = _ints(table, found["particle_id"]) if "particle_id" in found else np.zeros(n, np.int64)
    time = _floats(table, found["time"])
    displacement = _floats(table, found["displacement"])
    force = _floats(table, found["force"])
    if "diameter" in found:
        diameter = _floats(table, found["diameter"])
        _check(table, diameter <= 0, found["diameter"], "diameter must be positive")
        _check_constant_per_group(table, ids, diameter, found["diameter"])
    else:
        diameter = np.full(n, np.nan)
    _check_time_increasing(table, ids, time, found["time"])
    data = {
        "time": _var(dim, time, "s", q["time"].long_name),
        "displacement": _var(dim, displacement, "m", q["displacement"].long_name),
        "force": _var(dim, force, "N", q["force"].long_name),
        "diameter": _var(dim, diameter, "m", q["diameter"].long_name),
    }
    data.update(_covariate_vars(table, covariates, dim))
    coords = {"particle_id": _var(dim, ids, "1", q["particle_id"].long_name)}
    return xr.Dataset(data, coords=coords, attrs=_attrs(table, "curves"))


def read_fragments(path: str | os.PathLike, min_fragments: int = 2) -> xr.Dataset:
    """Read the Feret diameters of the fragments of broken particles (``fragments.csv``).

    Parameters
    ----------
    path : path-like
        CSV with ``particle_id, parent_diameter_<length>, fragment_size_<length>``, one row
        per fragment; the parent diameter is constant within a particle.
    min_fragments : int
        Fewest fragments per particle accepted (fitting c of Eq 4 needs at least 2). A
        fragment more than twice its parent's diameter is refused (a unit slip).

    Returns
    -------
    xarray.Dataset
        Dimension ``fragment`` (n,): coordinate ``particle_id``, variables
        ``parent_diameter`` (m) and ``fragment_size`` (m).
    """
    table, dim, q, found, covariates = _prepare(path, "fragments")
    _need_rows(table, 1, "fragments")
    ids = _ints(table, found["particle_id"])
    parent = _floats(table, found["parent_diameter"])
    _check(table, parent <= 0, found["parent_diameter"], "diameter must be positive")
    size = _floats(table, found["fragment_size"])
    _check(table, size <= 0, found["fragment_size"], "fragment size must be positive")
    _check(
        table,
        size > _FRAGMENT_LIMIT * parent,
        found["fragment_size"],
        f"more than {_FRAGMENT_LIMIT:g} times the parent diameter (a unit slip?)",
    )
    _check_constant_per_group(table, ids, parent, found["parent_diameter"])
    unique, counts = np.unique(ids, return_counts=True)
    if (counts < min_fragments).any():
        bad = int(unique[np.argmax(counts < min_fragments)])
        raise RecordingError(
            table.path,
            None,
            f"too few fragments to fit: particle {bad} has "
            f"{int(counts[unique == bad][0])}, need at least {min_fragments}",
        )
    data = {
        "parent_diameter": _var(dim, parent, "m", q["parent_diameter"].long_name),
        "fragment_size": _var(dim, size, "m", q["fragment_size"].long_name),
    }
    data.update(_covariate_vars(table, covariates, dim))
    coords = {"particle_id": _var(dim, ids, "1", q["particle_id"].long_name)}
    return xr.Dataset(data, coords=coords, attrs=_attrs(table, "fragments"))


def _stage_label(cell: str) -> tuple[str, float]:
    """``"Before"`` -> ("before", -inf); ``"2.50"`` -> ("2.5", 2.5); else ValueError."""
    word = cell.strip().lower()
    if word == "before":
        return "before", -math.inf
    if word == "after":
        return "after", math.inf
    value = _parse_float(word)
    if value is None or not math.isfinite(value):
        raise ValueError(word)
    value += 0.0  # -0.0 -> 0.0
    return repr(value).removesuffix(".0") if value == int(value) else repr(value), value


def read_sieve(path: str | os.PathLike) -> xr.Dataset:
    """Read a sieve analysis before/after bed compression (``sieve.csv``).

    Parameters
    ----------
    path : path-like
        CSV with ``test_id, stage, aperture_<length>, mass_<mass>``; ``stage`` is ``before``,
        ``after`` or a number (compression in mm, or a cycle); aperture 0 is the pan.
        Within a (test, stage) the rows list the apertures in strictly monotonic order, in the
        same direction throughout the file; (test, stage, aperture) appears at most once.

    Returns
    -------
    xarray.Dataset
        Dimensions ``test`` (t,), ``stage`` (s,), ``aperture`` (a,): ``mass_retained`` (kg,
        NaN where a stack lacks that sieve or a test lacks that stage), coordinates ``test``
        (int), ``stage`` (str: "before", numbers ascending, "after"), ``stage_value`` (float,
        -inf/+inf for before/after) and ``aperture`` (m, descending, pan 0 last). Covariates
        (``layer``, ``depth``, ``compression``, ...) must be constant within a (test, stage)
        and become variables on (test, stage).
    """
    table, _, q, found, covariates = _prepare(path, "sieve")
    _need_rows(table, 1, "sieve rows")
    tests = _ints(table, found["test_id"])
    col_stage = found["stage"]
    labels, values = [], []
    for i, row in enumerate(table.rows):
        try:
            label, value = _stage_label(row[col_stage.index])
        except ValueError:
            raise RecordingError(
                table.path,
                table.lines[i],
                f"stage {row[col_stage.index][:40]!r}: use before, after or a number",
            ) from None
        labels.append(label)
        values.append(value)
    aperture = _floats(table, found["aperture"])
    _check(table, aperture < 0, found["aperture"], "negative aperture")
    mass = _floats(table, found["mass"])
    _check(table, mass < 0, found["mass"], "negative mass")

    blocks: dict[tuple[int, str], list[int]] = {}
    for i, key in enumerate(zip(tests.tolist(), labels, strict=True)):
        blocks.setdefault(key, []).append(i)
    direction = 0  # -1 descending, +1 ascending, 0 not yet known
    for key, rows in blocks.items():
        for a, b in zip(rows[:-1], rows[1:], strict=True):
            if aperture[b] == aperture[a]:
                raise RecordingError(
                    table.path,
                    table.lines[b],
                    f"duplicate aperture {aperture[b]:g} m for "
                    f"test {key[0]}, stage {key[1]} (line {table.lines[a]})",
                )
            step = 1 if aperture[b] > aperture[a] else -1
            if direction == 0:
                direction = step
            elif step != direction:
                order = "descending" if direction < 0 else "ascending"
                raise RecordingError(
                    table.path,
                    table.lines[b],
                    f"apertures not monotonic: test {key[0]}, stage "
                    f"{key[1]} breaks the {order} order of the file (line {table.lines[a]})",
                )

    test_coord = np.unique(tests)
    stage_pairs = sorted(set(zip(values, labels, strict=True)))
    stage_coord = np.array([label for _, label in stage_pairs], dtype=str)
    stage_value = np.array([v for v, _ in stage_pairs])
    aperture_coord = np.unique(aperture)[::-1]
    ti = np.searchsorted(test_coord, tests)
    si = np.array([stage_coord.tolist().index(lab) for lab in labels])
    ai = np.searchsorted(-aperture_coord, -aperture)
    grid = np.full((test_coord.size, stage_coord.size, aperture_coord.size), np.nan)
    grid[ti, si, ai] = mass

    data = {
        "mass_retained": (
            ("test", "stage", "aperture"),
            grid,
            {"units": "kg", "long_name": "mass retained on the sieve"},
        )
    }
    for name, var in _covariate_vars(table, covariates, "row").items():
        block_values = np.full((test_coord.size, stage_coord.size), np.nan)
        if var.dtype.kind in "US":
            block_values = np.full(block_values.shape, "", dtype=object)
        for (t, s), rows in blocks.items():
            first = rows[0]
            for r in rows[1:]:
                a, b = var.values[r], var.values[first]
                if not (a == b or (var.dtype.kind == "f" and np.isnan(a) and np.isnan(b))):
                    raise RecordingError(
                        table.path,
                        table.lines[r],
                        f"{var.attrs['file_column']} changes within "
                        f"test {t}, stage {s} (line {table.lines[first]})",
                    )
            block_values[np.searchsorted(test_coord, t), stage_coord.tolist().index(s)] = (
                var.values[first]
            )
        if block_values.dtype == object:
            block_values = block_values.astype(str)
        data[name] = (("test", "stage"), block_values, dict(var.attrs))
    coords = {
        "test": ("test", test_coord, {"units": "1", "long_name": q["test_id"].long_name}),
        "stage": ("stage", stage_coord, {"units": "1", "long_name": q["stage"].long_name}),
        "stage_value": (
            "stage",
            stage_value,
            {"units": "1", "long_name": "stage as a number (before -inf, after inf)"},
        ),
        "aperture": ("aperture", aperture_coord, {"units": "m", "long_name": "sieve aperture"}),
    }
    attrs = _attrs(table, "sieve")
    attrs["aperture_order_in_file"] = "ascending" if direction > 0 else "descending"
    return xr.Dataset(data, coords=coords, attrs=attrs)


def read_bed_curve(path: str | os.PathLike) -> xr.Dataset:
    """Read the platen force during bed compression (``bed_curve.csv``).

    Parameters
    ----------
    path : path-like
        CSV with ``test_id, displacement_<length>, force_<force>`` and optionally
        ``base_force_<force>``.

    Returns
    -------
    xarray.Dataset
        Dimension ``sample`` (n,): coordinate ``test_id``, variables ``displacement`` (m),
        ``force`` (N) and ``base_force`` (N) when given. Forces must be finite (tare noise
        may be slightly negative).
    """
    table, dim, q, found, covariates = _prepare(path, "bed_curve")
    _need_rows(table, 2, "samples")
    tests = _ints(table, found["test_id"])
    displacement = _floats(table, found["displacement"])
    force = _floats(table, found["force"])
    data = {
        "displacement": _var(dim, displacement, "m", q["displacement"].long_name),
        "force": _var(dim, force, "N", q["force"].long_name),
    }
    if "base_force" in found:
        data["base_force"] = _var(
            dim, _floats(table, found["base_force"]), "N", q["base_force"].long_name
        )
    data.update(_covariate_vars(table, covariates, dim))
    coords = {"test_id": _var(dim, tests, "1", q["test_id"].long_name)}
    return xr.Dataset(data, coords=coords, attrs=_attrs(table, "bed_curve"))


_READERS = {
    "crushing": read_crushing,
    "curves": read_curves,
    "fragments": read_fragments,
    "sieve": read_sieve,
    "bed_curve": read_bed_curve,
}


def read_recording(path: str | os.PathLike, kind: str | None = None) -> xr.Dataset:
    """Read one recording file; ``kind`` defaults to the file's name (``crushing.csv`` ...)."""
    path = Path(path)
    kind = kind or path.name.removesuffix(".csv")
    if kind not in _READERS:
        raise RecordingError(
            path, None, f"unknown recording kind {kind!r}: use one of {', '.join(_READERS)}"
        )
    return _READERS[kind](path)


def read_recording_folder(directory: str | os.PathLike) -> dict[str, xr.Dataset | dict]:
    """Read every recording in a folder.

    Returns
    -------
    dict
        Keys ``"crushing"``, ``"curves"``, ``"fragments"``, ``"sieve"``, ``"bed_curve"`` for
        the files present (any subset) and ``"setup"``: the dict of ``recording.toml``
        (empty when absent).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise RecordingError(directory, None, "not a folder")
    out: dict[str, xr.Dataset | dict] = {}
    for kind, (name, _, _) in KINDS.items():
        if (directory / name).is_file():
            out[kind] = _READERS[kind](directory / name)
    setup_path = directory / "recording.toml"
    out["setup"] = read_setup(setup_path) if setup_path.exists() else {}
    return out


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


def builtin_recordings(material: str) -> Path:
    """Folder of the built-in (reconstructed, not measured) recordings of a paper material.

    ``material`` is one of ``mustard_seed``, ``peppercorn``, ``cane_sugar``,
    ``cake_decoration``. The files are reconstructed from the paper's summary tables by
    ``studies/reconstruct_recordings.py`` and say so in their metadata.
    """
    root = Path(__file__).parent / "data" / "recordings"
    folder = root / material
    if not folder.is_dir():
        available = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
        raise MultiscaleError(
            f"no built-in recordings for {material!r}; available: {', '.join(available) or 'none'}"
        )
    return folder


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
