"""The table layer of the recording formats: CSV text to checked, SI-converted columns.

:func:`_read_table` reads a recording's text (encoding, separators, ``#`` metadata, a units
row refused), :func:`_locate_columns` maps header columns to the quantities of a recording
kind (:data:`KINDS`) with the units in their names (:data:`UNITS`), and the number parsers and
checks raise :class:`~multiscale.errors.RecordingError` naming the file, the 1-based line and
the fault. The readers of :mod:`multiscale.recordings` are built from these pieces; the
conventions are in that module's docstring.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale.errors import RecordingError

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
