"""The table layer of the recording formats: a file's text (or a workbook's sheet) to rows.

:func:`read_tables` reads a CSV/TSV text file or an ``.xlsx`` workbook into :class:`_Table`
objects: the separator (comma, semicolon or tab) and the decimal mark (a decimal comma
where the separator is not a comma) are detected per file, or taken from
``recording.toml`` (``[file."NAME"] delimiter = ";"``, ``decimal = ","``); ``#`` lines and
the preamble lines an instrument writes above its table (``Sample ID:,B3-2``) become
metadata; a units row under the header (``(s)``, ``mm``, ``[N]``) is moved into the column
names. What was detected is recorded on the table, for the report.

The number parsers and checks raise :class:`~multiscale.errors.RecordingError` naming the
file (and sheet), the 1-based line (row) and the fault. The readers of
:mod:`multiscale.recordings` are built from these pieces.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale.errors import RecordingError
from multiscale.units import parse_unit, split_header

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
#: dimension of the covariates with a documented meaning that carry a unit (DESIGN.md)
COVARIATE_DIMENSION = {
    "preload": "force",
    "loading_rate": "speed",
    "depth": "length",
    "compression": "length",
}
#: the unit each dimension is written in by the CSV writer (the DESIGN.md file units)
FILE_UNIT = {"length": "mm", "force": "N", "mass": "g", "time": "s", "speed": "mm_s",
             "rate": "1_s", "fraction": "pct"}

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
_COMMA_NUMBER = re.compile(r"[+-]?[0-9]*,[0-9]+([eE][+-]?[0-9]+)?")
_POINT_NUMBER = re.compile(r"[+-]?[0-9]*\.[0-9]+([eE][+-]?[0-9]+)?")
_THOUSANDS = re.compile(r"[+-]?[1-9][0-9]{0,2},[0-9]{3}")
_DELIMITERS = {",": "comma", ";": "semicolon", "\t": "tab"}


@dataclass
class _Table:
    """One table: a CSV file or one sheet of a workbook, split into header and rows.

    ``lines`` are the 1-based line numbers in the file (row numbers in a sheet) of ``rows``;
    ``where`` names the file, and the sheet of a workbook, in messages.
    """

    path: Path
    metadata: dict[str, str]
    header: list[str]
    header_line: int
    rows: list[list[str]]
    lines: list[int]
    sheet: str | None = None
    delimiter: str = ","
    decimal: str = "."
    units_row: list[str] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def where(self) -> str:
        return f"{self.path} [sheet {self.sheet}]" if self.sheet else str(self.path)

    def error(self, line: int | None, fault: str) -> RecordingError:
        return RecordingError(self.where, line, fault)


def _looks_utf16(raw: bytes) -> bool:
    """A UTF-16 byte-order mark, or ASCII text with a NUL byte after (or before) each byte."""
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return True
    head = raw[:16]
    return len(head) >= 4 and (not any(head[1::2]) or not any(head[0::2])) and any(head)


def _decode(path: Path, raw: bytes) -> str:
    if _looks_utf16(raw):
        codec = "utf-16"  # a byte-order mark says the order
        if raw[:2] not in (b"\xff\xfe", b"\xfe\xff"):
            codec = "utf-16-be" if not any(raw[:16][0::2]) else "utf-16-le"
        try:
            text = raw.decode(codec)
        except UnicodeDecodeError as exc:
            raise RecordingError(path, 1, "UTF-16 text that does not decode") from exc
        return text.lstrip("\ufeff")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise RecordingError(path, line, "not UTF-8 text (save the file as UTF-8)") from exc
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise RecordingError(path, line, "NUL byte in the file")
    return text


def _split(line: str, delimiter: str) -> list[str] | None:
    """The stripped fields of one line as :mod:`csv` reads them (strict), None when it cannot.

    A line without a quote character and shorter than csv's field size limit is what csv
    makes of it, the text between delimiters: split directly (a csv reader per line cost
    more than the rest of reading a table)."""
    if line and '"' not in line and len(line) <= csv.field_size_limit():
        return [f.strip() for f in line.split(delimiter)]
    try:
        return [f.strip() for f in next(csv.reader(io.StringIO(line), delimiter=delimiter,
                                                   strict=True))]
    except (csv.Error, StopIteration):
        return None


def _modal(counts: list[int]) -> tuple[int, float]:
    """The field count of the table and its share of the lines: the most common count of the
    lower 60 % of the lines (an instrument's preamble sits on top), the wider on a tie."""
    if not counts:
        return 0, 0.0
    tail = counts[len(counts) * 2 // 5:] if len(counts) >= 5 else counts
    n, value = max((n, v) for v, n in Counter(tail).items())
    return value, n / len(tail)


def _sniff_delimiter(path: Path, lines: list[tuple[int, str]], stated: str | None) -> str:
    """The separator of a text table: the one whose modal field count (>= 2) covers the
    header and nearly every line; ``stated`` (``recording.toml``) overrides."""
    if stated is not None:
        return stated
    body = lines[-200:]
    good = []
    for d in _DELIMITERS:
        counts = [len(f) if (f := _split(t, d)) is not None else -1 for _, t in body]
        mode, share = _modal(counts)
        if mode >= 2 and share >= 0.5:
            # the table starts at its header: the first line as wide as the table; with
            # decimal commas a ';' file splits on ',' as often, but not its header
            start = next((i for i, (_, t) in enumerate(lines)
                          if (f := _split(t, d)) and len(f) == mode), None)
            first = _split(lines[start][1], d) if start is not None else None
            if first is not None and any(c and _NUMBER.fullmatch(c) is None for c in first):
                good.append((-start, share, mode, _numeric_share(lines[start + 1:], d), d))
    if not good:
        return ","
    good.sort(reverse=True)
    # a tie is settled by the cells: split the right way, a row's cells read as numbers
    # ("A0", "0,00", "100,00" by ';' - not "A0;0", "00;100" by ',', when the class headers
    # of a decimal-comma file carry commas too)
    if len(good) > 1 and good[0][:4] == good[1][:4]:
        # still a tie: split the wrong way, some cell that is no number holds the other
        # separator ("00;A0;50" by ',' of "0,00;A0;50,00"); the one that leaves fewest wins
        tied = [g for g in good if g[:4] == good[0][:4]]
        stray = sorted((_stray_cells(lines[-g[0]:], g[4], [h[4] for h in tied if h is not g]),
                        g[4]) for g in tied)
        if stray[0][0] < stray[1][0]:
            return stray[0][1]
        names = " and ".join(_DELIMITERS[d] for *_, d in good[:2])
        raise RecordingError(
            path, None, f"the separator is ambiguous ({names} both split every line into "
            f"{good[0][2]} fields): state it in recording.toml as "
            f"[file.\"{path.name}\"] delimiter = \"{good[0][4]}\"".replace("\t", "\\t"))
    return good[0][4]


def _cells(lines: list[tuple[int, str]], delimiter: str) -> list[str]:
    """The non-empty cells of the first 200 lines split by ``delimiter``."""
    return [c for _, t in lines[:200] if (f := _split(t, delimiter)) for c in f if c]


def _is_number(cell: str) -> bool:
    """A number with a decimal point or a decimal comma."""
    return bool(_NUMBER.fullmatch(cell) or _COMMA_NUMBER.fullmatch(cell))


def _stray_cells(lines: list[tuple[int, str]], delimiter: str, others: list[str]) -> int:
    """Cells, split by ``delimiter``, that are no number and hold one of the ``others``
    separators (of the first 200 lines)."""
    return sum(1 for c in _cells(lines, delimiter)
               if any(o in c for o in others) and not _is_number(c))


def _numeric_share(lines: list[tuple[int, str]], delimiter: str) -> float:
    """Share of the non-empty cells that are numbers (decimal point or comma) when the lines
    are split by ``delimiter``."""
    cells = _cells(lines, delimiter)
    if not cells:
        return 0.0
    return sum(1 for c in cells if _is_number(c)) / len(cells)


def _sniff_decimal(path: Path, rows: list[list[str]], delimiter: str, stated: str | None
                   ) -> str:
    """``","`` where numbers are written with a decimal comma (never with a comma separator)."""
    if stated is not None:
        return stated
    if delimiter == ",":
        return "."
    cells = [c for r in rows for c in r if c]
    comma = [c for c in cells if _COMMA_NUMBER.fullmatch(c)]
    point = [c for c in cells if _POINT_NUMBER.fullmatch(c)]
    if not comma:
        return "."
    if point:
        raise RecordingError(
            path, None, f"numbers with a decimal comma ({comma[0]!r}) and a decimal point "
            f"({point[0]!r}) in one file: state the decimal mark in recording.toml as "
            f"[file.\"{path.name}\"] decimal = \",\" (or \".\")")
    if all(_THOUSANDS.fullmatch(c) for c in comma):
        raise RecordingError(
            path, None, f"{comma[0]!r} may be a decimal comma or a thousands separator: "
            f"state the decimal mark in recording.toml as [file.\"{path.name}\"] "
            "decimal = \",\" (or \".\")")
    return ","


def _is_units_row(cells: list[str]) -> bool:
    """``(s)``, ``mm``, ``[N]``, ``%`` and empty cells only: a units row under a header."""
    tokens = [c for c in cells if c]
    if not tokens:
        return False
    for c in tokens:
        if _NUMBER.fullmatch(c) is not None:
            return False
        inner = c.strip().strip("()[]{}").strip()
        if not inner or len(inner) > 12 or parse_unit(inner) is None:
            return False
    return True


def _metadata_line(body: str, metadata: dict, comments: list, path, number: int) -> None:
    key, sep, value = body.partition(":")
    key = "_".join(key.strip().lower().split())
    if sep and key and key.replace("_", "").isalnum():
        if key in metadata:
            raise RecordingError(path, number, f"metadata key {key!r} given twice")
        metadata[key] = value.strip()
    elif body:
        comments.append(body)


def _assemble(path: Path, entries: list[tuple[int, list[str] | None, str]], *,
              sheet: str | None, delimiter: str, decimal: str, metadata: dict,
              comments: list) -> _Table:
    """Header, units row, preamble and rows from split lines ``(number, fields, raw)``."""
    counts = [len(f) for _, f, _ in entries if f is not None]
    mode, _ = _modal(counts)
    where = f"{path} [sheet {sheet}]" if sheet else path
    header: list[str] | None = None
    header_line = 0
    rows: list[list[str]] = []
    lines: list[int] = []
    units_row = None
    notes: list[str] = []
    preamble = 0
    for number, fields, _raw in entries:
        if fields is None:
            raise RecordingError(where, number, "malformed CSV line (an unclosed quote?)")
        if header is None:
            first = fields[0] if fields else ""
            if mode >= 2 and (len(fields) != mode or first.endswith(":")):
                # an instrument's preamble above its table: "Sample ID:,B3-2", "Results"
                cells = [f for f in fields if f]
                if cells:
                    key = cells[0].rstrip(":")
                    _metadata_line(f"{key}: {' '.join(cells[1:])}" if len(cells) > 1 else
                                   key, metadata, comments, where, number)
                    preamble += 1
                continue
            header, header_line = fields, number
            continue
        if units_row is None and not rows and _is_units_row(fields) and \
                len(fields) == len(header):
            units_row = fields
            continue
        if len(fields) != len(header):
            if all(not f for f in fields[len(header):]) and len(fields) > len(header):
                fields = fields[: len(header)]  # trailing empty fields a spreadsheet writes
            else:
                raise RecordingError(
                    where, number, f"{len(fields)} fields where the header has {len(header)}"
                )
        if decimal == ",":
            fields = [f.replace(",", ".") if _COMMA_NUMBER.fullmatch(f) else f for f in fields]
        rows.append(fields)
        lines.append(number)
    if header is None:
        raise RecordingError(where, None, "no header row")
    if preamble:
        notes.append(f"{preamble} preamble line(s) above the header kept as metadata")
    if units_row is not None:
        merged = []
        for name, unit in zip(header, units_row, strict=True):
            if unit and split_header(name)[1] is None:
                merged.append(f"{name} ({unit.strip().strip('()[]{}').strip()})")
            else:
                merged.append(name)
        header = merged
        notes.append("a units row under the header: each unit joined to its column")
    if comments:
        metadata["comments"] = "\n".join(comments)
    return _Table(Path(path), metadata, header, header_line, rows, lines, sheet, delimiter,
                  decimal, units_row, notes)


def _read_text_table(path: Path, options: dict) -> _Table:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RecordingError(path, None, f"cannot read the file ({exc.strerror or exc})") from exc
    text = _decode(path, raw)
    metadata: dict[str, str] = {}
    comments: list[str] = []
    body: list[tuple[int, str]] = []
    for number, line in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), 1):
        stripped = line.strip()
        if not stripped:
            continue
        body.append((number, line))
    plain = [(n, t) for n, t in body if not t.strip().startswith("#")]
    delimiter = _sniff_delimiter(path, plain, options.get("delimiter"))
    split = {n: _split(t, delimiter) for n, t in body}  # every line split once
    mode, _ = _modal([len(f) for n, _ in plain if (f := split[n]) is not None])
    first_plain = plain[0][0] if plain else None
    entries = []
    for number, line in body:
        stripped = line.strip()
        fields = split[number]
        if stripped.startswith("#"):
            # after the header, a '#' line as wide as the table is a data row ('#N/A')
            if (first_plain is None or number < first_plain or mode < 2 or fields is None
                    or len(fields) != mode):
                _metadata_line(stripped[1:].strip(), metadata, comments, path, number)
                continue
        entries.append((number, fields, line))
    split_rows = [f for _, f, _ in entries if f is not None]
    decimal = _sniff_decimal(path, split_rows[1:], delimiter, options.get("decimal"))
    table = _assemble(path, entries, sheet=None, delimiter=delimiter, decimal=decimal,
                      metadata=metadata, comments=comments)
    if len(table.header) == 1:
        for sep, what in ((";", "';'"), ("\t", "tabs"), ("|", "'|'")):
            if sep in table.header[0]:
                raise table.error(table.header_line, f"the header is one column although it "
                                  f"holds {what}: state the separator in recording.toml as "
                                  f"[file.\"{path.name}\"] delimiter = ...")
    return table


def _cell_text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    return str(value).strip()


def _read_workbook(path: Path, options: dict) -> list[_Table]:
    """Every non-empty sheet of an ``.xlsx`` workbook (openpyxl), one :class:`_Table` each."""
    try:
        import openpyxl
    except ImportError as exc:  # pragma: no cover - a core dependency
        raise RecordingError(path, None, "reading .xlsx needs openpyxl") from exc
    try:
        book = openpyxl.load_workbook(path, read_only=True, data_only=True)
    except Exception as exc:  # zipfile, KeyError, InvalidFileException, ...
        raise RecordingError(path, None, f"not a readable .xlsx workbook ({exc})") from exc
    tables = []
    try:
        for sheet in book.worksheets:
            metadata: dict[str, str] = {}
            comments: list[str] = []
            entries = []
            for number, values in enumerate(sheet.iter_rows(values_only=True), 1):
                cells = [_cell_text(v) for v in values]
                while cells and not cells[-1]:
                    cells.pop()
                if not cells:
                    continue
                if cells[0].startswith("#") and not entries:
                    _metadata_line(" ".join(cells)[1:].strip(), metadata, comments,
                                   f"{path} [sheet {sheet.title}]", number)
                    continue
                entries.append((number, cells, ""))
            if not entries:
                continue
            width = max(len(f) for _, f, _ in entries)
            entries = [(n, f + [""] * (width - len(f)), r) for n, f, r in entries]
            tables.append(_assemble(path, entries, sheet=sheet.title, delimiter="xlsx",
                                    decimal=".", metadata=metadata, comments=comments))
    finally:
        book.close()
    if not tables:
        raise RecordingError(path, None, "the workbook has no sheet with a table")
    return tables


def read_tables(path: str | os.PathLike, options: dict | None = None) -> list[_Table]:
    """The tables of a recording file: one for a CSV/TSV text file, one per sheet of a
    workbook (``.xlsx``). ``options``: ``delimiter``/``decimal`` stated in
    ``recording.toml``."""
    path = Path(path)
    options = options or {}
    if path.suffix.lower() in (".xlsx", ".xlsm"):
        return _read_workbook(path, options)
    if path.suffix.lower() == ".xls":
        raise RecordingError(path, None, "an old binary .xls workbook: save it as .xlsx or CSV")
    return [_read_text_table(path, options)]


def _read_table(path: str | os.PathLike) -> _Table:
    """The one table of a CSV file (the first sheet of a workbook)."""
    return read_tables(path)[0]


# --------------------------------------------------------------------------- cells


def _parse_float(text: str) -> float | None:
    """The number in a cell, or None when the cell is not an ASCII decimal (or nan/inf)."""
    if _NUMBER.fullmatch(text) is None:
        return None
    return float(text)


@dataclass
class _Column:
    """A located column: ``si = factor * value + offset``; ``units`` is the SI unit."""

    index: int
    name: str
    factor: float
    units: str
    file_column: str
    offset: float = 0.0
    conversion: str = ""
    dimension: str | None = None


def _floats(table: _Table, col: _Column, *, allow_empty: bool = False) -> np.ndarray:
    """The column's values in SI (``value * factor + offset``), NaN for a missing value
    where ``allow_empty``; the first faulty cell (not a finite number, or overflowing in SI)
    is reported."""
    values = np.empty(len(table.rows))
    for i, row in enumerate(table.rows):
        cell = row[col.index]
        if cell == "" and allow_empty:
            values[i] = np.nan
            continue
        value = _parse_float(cell)
        if allow_empty and value is not None and math.isnan(value):
            values[i] = np.nan  # "nan" is a missing value, as an empty cell
            continue
        if value is None or not math.isfinite(value):
            _overflow(table, col, values[:i])  # an earlier cell's fault first
            what = "empty" if cell == "" else f"{cell[:40]!r} is not a finite number"
            raise table.error(table.lines[i], f"{col.file_column}: {what}")
        values[i] = value
    # the conversion of the whole column: the same two roundings per value as one by one
    _overflow(table, col, values)
    return values * col.factor + col.offset


def _overflow(table: _Table, col: _Column, values: np.ndarray) -> None:
    """Raise at the first of ``values`` (rows from the first) that is finite but not in SI."""
    with np.errstate(over="ignore", invalid="ignore"):
        bad = np.flatnonzero(~np.isfinite(values * col.factor + col.offset) & ~np.isnan(values))
    if bad.size:
        i = int(bad[0])
        cell = table.rows[i][col.index]
        raise table.error(table.lines[i], f"{col.file_column}: {cell[:40]!r} overflows in SI")


def _labels(table: _Table, col: _Column) -> np.ndarray:
    """Text labels (``MbG-SHPB-001``, ``B3-2``, ``pepper 17``); an empty label is a fault."""
    out = []
    for i, row in enumerate(table.rows):
        cell = " ".join(row[col.index].split())
        if not cell:
            raise table.error(table.lines[i], f"{col.file_column}: empty label")
        if not cell.isprintable():
            raise table.error(table.lines[i], f"{col.file_column}: control character in label")
        out.append(cell)
    return np.array(out, dtype=str)


_FLAGS = {"1": 1, "0": 0, "y": 1, "n": 0, "yes": 1, "no": 0, "true": 1, "false": 0,
          "1.0": 1, "0.0": 0, "t": 1, "f": 0}


def _flags(table: _Table, col: _Column) -> np.ndarray:
    """1/0, Y/N, yes/no, true/false (any case) -> int64 1/0."""
    out = np.empty(len(table.rows), dtype=np.int64)
    for i, row in enumerate(table.rows):
        value = _FLAGS.get(row[col.index].strip().lower())
        if value is None:
            raise table.error(
                table.lines[i], f"{col.file_column} = {row[col.index][:40]!r}: "
                "use 1/0, Y/N, yes/no or true/false")
        out[i] = value
    return out


def _check(table: _Table, bad: np.ndarray, col: _Column, fault: str) -> None:
    """Raise for the first row where ``bad`` is true."""
    if bad.any():
        i = int(np.argmax(bad))
        raise table.error(
            table.lines[i], f"{col.file_column} = {table.rows[i][col.index][:40]!r}: " + fault
        )


def _covariate_vars(table: _Table, covariates: list[_Column], dim: str) -> dict[str, xr.Variable]:
    out = {}
    for col in covariates:
        cells = [row[col.index] for row in table.rows]
        numeric = all(c == "" or _parse_float(c) is not None for c in cells)
        long_name = KNOWN_COVARIATES.get(col.name, col.name.replace("_", " "))
        attrs = {"long_name": long_name, "units": col.units, "file_column": col.file_column}
        if col.dimension:
            attrs["dimension"] = col.dimension
        if numeric:
            values = _floats(table, col, allow_empty=True)
            out[col.name] = xr.Variable(dim, values, attrs)
        elif col.units != "1" or col.name in COVARIATE_DIMENSION:
            # a column with a unit is a number: text in it is a fault, not a text covariate
            i = next(i for i, c in enumerate(cells) if c and _parse_float(c) is None)
            raise table.error(table.lines[i], f"{col.file_column}: {cells[i][:40]!r} is not a "
                              "number")
        else:
            attrs["units"] = "1"
            out[col.name] = xr.Variable(dim, np.array(cells, dtype=str), attrs)
    return out


def _attrs(table: _Table, kind: str) -> dict[str, str]:
    attrs = dict(table.metadata)
    attrs["source_file"] = table.where
    attrs["recording_kind"] = kind
    return attrs


def _var(dim, values, units: str, long_name: str) -> xr.Variable:
    return xr.Variable(dim, values, {"units": units, "long_name": long_name})


def _need_rows(table: _Table, n: int, what: str) -> None:
    if len(table.rows) < n:
        raise table.error(None, f"{len(table.rows)} {what}: need at least {n}")
