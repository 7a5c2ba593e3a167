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

import os
import re
from pathlib import Path

import numpy as np
import xarray as xr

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
    "read_size_distribution",
    "write_csv",
    "write_netcdf",
]

from multiscale.columns import KINDS, locate
from multiscale.recording_files import read_netcdf, read_setup, write_csv, write_netcdf
from multiscale.sieve_tables import read_sieve
from multiscale.tables import (
    _FRAGMENT_LIMIT,
    _attrs,
    _check,
    _Column,
    _covariate_vars,
    _flags,
    _floats,
    _labels,
    _need_rows,
    _read_table,
    _Table,
    _var,
)

# --------------------------------------------------------------------------- readers


def _prepare(source, kind: str, columns: dict | None = None, report: dict | None = None):
    """Table, row dimension, quantities, located columns and covariates of one table."""
    _, dim, quantities = KINDS[kind]
    table = source if isinstance(source, _Table) else _read_table(source)
    located = locate(table, kind, columns)
    if report is not None:
        report.update(_table_report(table, kind, located))
    return table, dim, {q.name: q for q in quantities}, located.found, located.covariates


def _table_report(table: _Table, kind: str, located) -> dict:
    """What was understood of one table, for :mod:`multiscale.understanding`."""
    return {
        "file": str(table.path), "sheet": table.sheet, "kind": kind,
        "delimiter": {",": "comma", ";": "semicolon", "\t": "tab"}.get(table.delimiter,
                                                                      table.delimiter),
        "decimal": "comma" if table.decimal == "," else "point",
        "header_line": table.header_line, "n_rows": len(table.rows),
        "columns": located.report,
        "unused": [{"column": c, "why": why} for c, why in located.unused],
        "notes": list(table.notes),
        "metadata": {k: v for k, v in table.metadata.items() if k != "comments"},
    }


def read_crushing(path, min_tests: int = 3, *, columns: dict | None = None,
                  report: dict | None = None) -> xr.Dataset:
    """Read a single-particle strength file (``crushing.csv``).

    Parameters
    ----------
    path : path-like or table
        CSV with ``particle_id, diameter_<length>, crushing_force_<force>`` and optionally
        ``broken`` (1 broke at that force, 0 had not broken: right-censored; default 1), or
        any synonyms of them (:data:`multiscale.columns.KINDS`: ``specimen``,
        ``peak_force_N``, ``Force at break (kN)``, ``failed`` with Y/N, ...).
    min_tests : int
        Fewest broken tests accepted; a two-parameter strength distribution (paper Table 1)
        needs at least 3.
    columns : dict, optional
        ``[columns]`` of ``recording.toml`` (header -> canonical name).
    report : dict, optional
        Filled with what was understood (:func:`_table_report`).

    Returns
    -------
    xarray.Dataset
        Dimension ``test`` (n,): coordinate ``particle_id`` (text labels), variables ``diameter``
        (m), ``crushing_force`` (N), ``broken`` (int8) and any covariates; ``attrs`` hold the
        ``#`` metadata and ``source_file``.
    """
    table, dim, q, found, covariates = _prepare(path, "crushing", columns, report)
    ids = _labels(table, found["particle_id"])
    _check_unique(table, ids, found["particle_id"])
    diameter = _floats(table, found["diameter"])
    _check(table, diameter <= 0, found["diameter"], "diameter must be positive")
    force = _floats(table, found["crushing_force"])
    _check(table, force < 0, found["crushing_force"], "negative force")
    if "broken" in found:
        broken = _flags(table, found["broken"])
    else:
        broken = np.ones(len(ids), dtype=np.int64)
    n_broken = int(broken.sum())
    if n_broken < min_tests:
        raise table.error(
            None, f"too few tests to fit: {n_broken} broken, need at least {min_tests}"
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
    first: dict[str, int] = {}
    for i, value in enumerate(ids.tolist()):
        if value in first:
            raise table.error(
                table.lines[i],
                f"duplicate {col.file_column} {value!r} (first on line "
                f"{table.lines[first[value]]})",
            )
        first[value] = i


def _check_constant_per_group(table, groups: np.ndarray, values: np.ndarray, col: _Column):
    """Every row of a group must carry the group's first value (NaN equal to NaN)."""
    first: dict[str, int] = {}
    for i, g in enumerate(groups.tolist()):
        j = first.setdefault(g, i)
        a, b = values[i], values[j]
        if not (a == b or (np.isnan(a) and np.isnan(b))):
            raise table.error(
                table.lines[i],
                f"{col.file_column} changes within {g!r} "
                f"({table.rows[j][col.index]!r} on line {table.lines[j]})",
            )


def _check_time_increasing(table, groups, time, col, what="time"):
    last: dict[str, int] = {}
    for i, g in enumerate(groups.tolist()):
        j = last.get(g)
        if j is not None and not time[i] > time[j]:
            raise table.error(
                table.lines[i],
                f"{col.file_column} does not increase within "
                f"{g!r} (line {table.lines[j]} has {table.rows[j][col.index]!r})",
            )
        last[g] = i


def read_curves(path, *, label: str | None = None, columns: dict | None = None,
                report: dict | None = None) -> xr.Dataset:
    """Read a texture-analyser force-displacement export (``curves.csv``).

    Parameters
    ----------
    path : path-like or table
        CSV with ``time_<time>, displacement_<length>, force_<force>`` (or synonyms:
        ``Time (sec)``, ``Distance (mm)``, ``Force (N)``) and optionally ``particle_id``
        (several curves in one file) and ``diameter_<length>`` of the tested particle
        (needed for the modulus only; constant within a curve).
    label : str, optional
        Label of the one curve of a file without an id column (default: ``"0"``; the folder
        reader passes the file's stem or ``recording.toml``'s ``label``).

    Returns
    -------
    xarray.Dataset
        Dimension ``sample`` (n,): coordinate ``particle_id``, variables ``time`` (s),
        ``displacement`` (m), ``force`` (N), ``diameter`` (m, NaN when not given). Time must
        increase strictly within each curve; forces must be finite (small negative values,
        the tare noise of the load cell, are allowed).
    """
    table, dim, q, found, covariates = _prepare(path, "curves", columns, report)
    _need_rows(table, 2, "samples")
    n = len(table.rows)
    if "particle_id" in found:
        ids = _labels(table, found["particle_id"])
    else:
        ids = np.full(n, label if label is not None else "0")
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


def read_fragments(path, min_fragments: int = 2, *, columns: dict | None = None,
                   report: dict | None = None) -> xr.Dataset:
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
    table, dim, q, found, covariates = _prepare(path, "fragments", columns, report)
    _need_rows(table, 1, "fragments")
    ids = _labels(table, found["particle_id"])
    parent = _floats(table, found["parent_diameter"])
    _check(table, parent <= 0, found["parent_diameter"], "diameter must be positive")
    size = _floats(table, found["fragment_size"])
    _check(table, size <= 0, found["fragment_size"], "fragment size must be positive")
    with np.errstate(over="ignore"):  # a parent near the float maximum: inf, still larger
        too_large = size > _FRAGMENT_LIMIT * parent
    _check(
        table,
        too_large,
        found["fragment_size"],
        f"more than {_FRAGMENT_LIMIT:g} times the parent diameter (a unit slip?)",
    )
    _check_constant_per_group(table, ids, parent, found["parent_diameter"])
    unique, counts = np.unique(ids, return_counts=True)
    if (counts < min_fragments).any():
        bad = str(unique[np.argmax(counts < min_fragments)])
        raise table.error(
            None,
            f"too few fragments to fit: particle {bad!r} has "
            f"{int(counts[unique == bad][0])}, need at least {min_fragments}",
        )
    data = {
        "parent_diameter": _var(dim, parent, "m", q["parent_diameter"].long_name),
        "fragment_size": _var(dim, size, "m", q["fragment_size"].long_name),
    }
    data.update(_covariate_vars(table, covariates, dim))
    coords = {"particle_id": _var(dim, ids, "1", q["particle_id"].long_name)}
    return xr.Dataset(data, coords=coords, attrs=_attrs(table, "fragments"))


def read_bed_curve(path, *, columns: dict | None = None, report: dict | None = None
                   ) -> xr.Dataset:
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
    table, dim, q, found, covariates = _prepare(path, "bed_curve", columns, report)
    _need_rows(table, 2, "samples")
    tests = _labels(table, found["test_id"])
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


_BASIS_WORDS = (
    ("volume", re.compile(r"\bq3\b|volume|\bvol\b", re.I)),
    ("number", re.compile(r"\bq0\b|number|count", re.I)),
    ("mass", re.compile(r"\bmass\b|weight", re.I)),
    ("area", re.compile(r"\bq2\b|\barea\b", re.I)),
)


def _basis(texts: list[str]) -> str | None:
    said = {b for b, pattern in _BASIS_WORDS for t in texts if pattern.search(t)}
    return said.pop() if len(said) == 1 else None


def read_size_distribution(path, *, basis: str | None = None, stage: str | None = None,
                           columns: dict | None = None, report: dict | None = None
                           ) -> xr.Dataset:
    """Read an instrument's cumulative size distribution (laser diffraction, image analysis).

    Parameters
    ----------
    path : path-like or table
        Long table: ``size`` (a length: ``circular_diameter_um``, ``x (µm)``) and a
        cumulative fraction undersize (``cumulative_fraction``, ``Q3 (%)``,
        ``Undersize (%)``), optionally a test label and a stage; within a (test, stage)
        sizes increase strictly and the cumulative fraction does not fall.
    basis : str, optional
        ``number``, ``volume``, ``mass`` or ``area`` when the file does not say
        (``recording.toml`` ``[file."NAME"] basis``). Where neither says, the basis is
        ``"unknown"`` and the report asks for it.
    stage : str, optional
        Stage of a file without a stage column (default ``"after"``... stated in the report).

    Returns
    -------
    xarray.Dataset
        Dimension ``point`` (n,): coordinates ``test_id`` and ``stage`` (text), variables
        ``size`` (m) and ``cumulative_fraction`` (1, in [0, 1]); ``attrs["basis"]``.
    """
    table, dim, q, found, covariates = _prepare(path, "size_distribution", columns, report)
    _need_rows(table, 2, "points")
    n = len(table.rows)
    tests = (_labels(table, found["test_id"]) if "test_id" in found else
             np.full(n, table.path.stem))
    stages = (np.array([" ".join(r[found["stage"].index].lower().split()) or "after"
                        for r in table.rows], dtype=str) if "stage" in found else
              np.full(n, str(stage) if stage is not None else "after"))
    size = _floats(table, found["size"])
    _check(table, size <= 0, found["size"], "size must be positive")
    col = found["cumulative_fraction"]
    cumulative = _floats(table, col)
    if col.units == "1" and col.factor == 1.0 and not col.conversion and cumulative.max() > 1.0:
        raise table.error(table.lines[int(np.argmax(cumulative))], f"{col.file_column}: "
                          "cumulative fraction above 1 with no unit: percent? write "
                          f"'{col.file_column} (%)'")
    _check(table, (cumulative < -1e-9) | (cumulative > 1 + 1e-6), col,
           "cumulative fraction outside [0, 1]")
    groups = np.array([f"{t}\x00{s}" for t, s in zip(tests, stages, strict=True)])
    last: dict[str, int] = {}
    keep = np.ones(n, dtype=bool)
    notes = []
    for i, g in enumerate(groups.tolist()):
        j = last.get(g)
        if j is not None and size[i] == size[j] and cumulative[i] == cumulative[j]:
            keep[i] = False  # a digitised point given twice: one point
            notes.append(f"line {table.lines[i]} repeats line {table.lines[j]}: read once")
            continue
        if j is not None and (size[i] <= size[j] or cumulative[i] < cumulative[j] - 1e-9):
            raise table.error(table.lines[i], f"{found['size'].file_column}/{col.file_column}: "
                              "sizes must increase and the cumulative fraction must not fall "
                              f"within a test (line {table.lines[j]})")
        last[g] = i
    if not keep.all():
        table.rows = [r for r, k in zip(table.rows, keep, strict=True) if k]
        table.lines = [x for x, k in zip(table.lines, keep, strict=True) if k]
        tests, stages, size, cumulative = tests[keep], stages[keep], size[keep], cumulative[keep]
    said = _basis([col.file_column] + list(table.metadata.values()))
    if basis is not None:
        notes.append(f"basis {basis} (recording.toml)")
    elif said is not None:
        basis = said
        notes.append(f"basis {basis} (the file says so)")
    else:
        basis = "unknown"
        notes.append("the basis (number or volume) is not stated: state basis = \"volume\" "
                     f"(or number) in recording.toml [file.\"{table.path.name}\"]")
    if "stage" not in found:
        notes.append(f"no stage column: every point is stage {str(stages[0])!r}")
    data = {"size": _var(dim, size, "m", q["size"].long_name),
            "cumulative_fraction": _var(dim, cumulative, "1",
                                        q["cumulative_fraction"].long_name)}
    data.update(_covariate_vars(table, covariates, dim))
    coords = {"test_id": _var(dim, tests, "1", q["test_id"].long_name),
              "stage": _var(dim, stages, "1", q["stage"].long_name)}
    attrs = _attrs(table, "size_distribution")
    attrs["basis"] = basis
    if report is not None:
        report["basis"] = basis
        report["notes"] = report.get("notes", []) + notes
    return xr.Dataset(data, coords=coords, attrs=attrs)


def mass_basis(ds: xr.Dataset) -> tuple[xr.Dataset, str | None]:
    """A size distribution on a mass (volume) basis, and the assumption made, if any.

    A number-based cumulative distribution Q0 becomes mass-based by weighting each size
    interval with d³ (equal density and shape at every size): Q3(x_k) =
    Σ_{i<=k} ΔQ0_i d̄_i³ / Σ_i ΔQ0_i d̄_i³, d̄_i the interval's geometric mean size (the
    first point's own size for its step).
    """
    if ds.attrs.get("basis") in ("volume", "mass"):
        return ds, None
    if ds.attrs.get("basis") != "number":
        raise MultiscaleError(f"{ds.attrs.get('source_file', 'size distribution')}: basis "
                              f"{ds.attrs.get('basis')!r}: cannot convert to a mass basis")
    out = ds.copy(deep=True)
    key = np.char.add(np.char.add(ds["test_id"].values.astype(str), "\x00"),
                      ds["stage"].values.astype(str))
    q = out["cumulative_fraction"].values
    for g in dict.fromkeys(key.tolist()):
        idx = np.flatnonzero(key == g)
        d = ds["size"].values[idx]
        dq = np.diff(np.concatenate([[0.0], ds["cumulative_fraction"].values[idx]]))
        mid = np.concatenate([[d[0]], np.sqrt(d[1:] * d[:-1])])
        w = np.cumsum(dq * mid**3)
        q[idx] = w / w[-1] if w[-1] > 0 else w
    out.attrs["basis"] = "mass"
    return out, "number distribution converted to mass by d^3 weighting (equal density " \
        "and shape at every size)"


_READERS = {
    "crushing": read_crushing,
    "curves": read_curves,
    "fragments": read_fragments,
    "sieve": read_sieve,
    "bed_curve": read_bed_curve,
    "size_distribution": read_size_distribution,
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
    """Read every recording in a folder, whatever its files are called.

    Returns
    -------
    dict
        Keys ``"crushing"``, ``"curves"``, ``"fragments"``, ``"sieve"``, ``"bed_curve"``,
        ``"size_distribution"`` for the kinds present (any subset), ``"setup"``: the dict of
        ``recording.toml`` (empty when absent), and ``"report"``: what was understood
        (:func:`multiscale.folders.read_folder`, :func:`multiscale.folders.format_report`).
    """
    from multiscale.folders import read_folder

    return read_folder(directory)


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
