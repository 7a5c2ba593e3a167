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

import math
import os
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
    "write_csv",
    "write_netcdf",
]

from multiscale.recording_files import read_netcdf, read_setup, write_csv, write_netcdf
from multiscale.tables import (
    _FRAGMENT_LIMIT,
    KINDS,
    _attrs,
    _check,
    _Column,
    _covariate_vars,
    _floats,
    _ints,
    _need_rows,
    _parse_float,
    _prepare,
    _Table,
    _var,
)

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
