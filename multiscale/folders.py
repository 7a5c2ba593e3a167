"""A folder of recordings as a lab keeps it: files recognised, read, joined and reported.

File names are free: each file (each sheet of a workbook) is recognised by its columns
(:func:`multiscale.columns.recognise`), read by its kind's reader, and files of one kind are
joined (two sieve tables, a feed and a product, become one analysis; one curve file per
particle becomes one curves dataset). A curve without a diameter takes its particle's
diameter from the crushing table by label. ``recording.toml`` settles what the files leave
open (``[file."NAME"] kind = ...``, ``stage``, ``basis``, ``delimiter``, ``decimal``,
``label``; ``[columns]``).

:func:`read_folder` returns the datasets and a report of what was understood: for every
file its kind and why, each column -> quantity and unit (and the conversion), labels and
counts, covariates, what was not used and why, and the warnings. :func:`format_report`
prints it (``multiscale inspect``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from multiscale.columns import recognise
from multiscale.errors import RecordingError
from multiscale.recording_files import file_options, setup_report
from multiscale.sieve_tables import class_columns
from multiscale.tables import read_tables

__all__ = ["format_report", "read_folder", "read_kind"]

_TABLE_SUFFIXES = {".csv", ".tsv", ".txt", ".dat", ".xlsx", ".xlsm", ".xls"}
_ROW_DIM = {"crushing": "test", "curves": "sample", "fragments": "fragment",
            "bed_curve": "sample", "size_distribution": "point"}
_LABEL = {"crushing": "particle_id", "curves": "particle_id", "fragments": "particle_id",
          "bed_curve": "test_id", "size_distribution": "test_id", "sieve": "test"}
_PARTICLE_WORDS = {"particle", "particle_id", "specimen", "specimen_id", "sample", "sample_id",
                   "name", "label", "particle_no", "specimen_name", "sample_name"}


def _read(kind: str, table, options: dict, columns: dict, report: dict) -> xr.Dataset:
    from multiscale import recordings as rec

    if kind == "crushing":
        return rec.read_crushing(table, columns=columns, report=report)
    if kind == "curves":
        label = options.get("label")
        return rec.read_curves(table, label=str(label) if label is not None else
                               table.path.stem if table.sheet is None else table.sheet,
                               columns=columns, report=report)
    if kind == "fragments":
        return rec.read_fragments(table, columns=columns, report=report)
    if kind == "sieve":
        return rec.read_sieve(table, stage=options.get("stage"), values=options.get("values"),
                              columns=columns, report=report)
    if kind == "bed_curve":
        return rec.read_bed_curve(table, columns=columns, report=report)
    return rec.read_size_distribution(table, basis=options.get("basis"),
                                      stage=options.get("stage"), columns=columns,
                                      report=report)


def _summary(kind: str, ds: xr.Dataset) -> dict:
    """Labels, counts and covariates of one dataset, for the report."""
    labels = ds[_LABEL[kind]].values.astype(str)
    distinct = list(dict.fromkeys(labels.tolist()))
    out = {"labels": {"n": len(distinct), "examples": distinct[:4]}}
    if kind == "crushing":
        out["n_tests"] = int(ds.sizes["test"])
        out["n_broken"] = int(ds["broken"].sum())
    elif kind == "curves":
        out["n_curves"] = len(distinct)
        out["n_samples"] = int(ds.sizes["sample"])
    elif kind == "fragments":
        out["n_fragments"] = int(ds.sizes["fragment"])
    elif kind == "sieve":
        out["stages"] = ds["stage"].values.tolist()
        out["apertures_m"] = [float(a) for a in ds["aperture"].values]
        out["mass_units"] = ds["mass_retained"].attrs.get("units")
    elif kind == "size_distribution":
        out["n_points"] = int(ds.sizes["point"])
        out["basis"] = ds.attrs.get("basis")
    quantities = {"mass_retained", "diameter", "crushing_force", "broken", "time",
                  "displacement", "force", "parent_diameter", "fragment_size", "base_force",
                  "size", "cumulative_fraction", "mass_unreported"}
    out["covariates"] = [
        {"name": str(k), "file_column": v.attrs.get("file_column", str(k)),
         "units": v.attrs.get("units", "1"), "numeric": v.dtype.kind in "fiu"}
        for k, v in ds.data_vars.items() if k not in quantities]
    return out


def _merge(kind: str, parts: list[xr.Dataset], where: list[str]) -> xr.Dataset:
    """One dataset of a kind from several files (labels must not repeat across files)."""
    if len(parts) == 1:
        return parts[0]
    label = _LABEL[kind]
    if kind == "sieve":
        # a fault between files is the folder's, and names the files
        folder = str(Path(where[0]).parent)
        names = ", ".join(Path(w).name for w in where)
        units = {p["mass_retained"].attrs.get("units") for p in parts}
        if len(units) > 1:
            raise RecordingError(folder, None, f"sieve tables {names}: in masses and in "
                                 "percentages without a recovered mass, they cannot be joined")
        try:
            merged = xr.merge(parts, compat="no_conflicts", join="outer",
                              combine_attrs="drop_conflicts")
        except (ValueError, xr.MergeError) as exc:
            reason = str(exc).split(". You can skip")[0]  # xarray's advice is not the user's
            raise RecordingError(folder, None, f"sieve tables {names} overlap with "
                                 f"different values ({reason})") from None
        merged = merged.sortby("stage_value").sortby("aperture", ascending=False)
        merged.attrs["source_file"] = "; ".join(where)
        return merged
    if kind in ("crushing", "fragments"):
        seen: dict[str, str] = {}
        for p, w in zip(parts, where, strict=True):
            for value in dict.fromkeys(p[label].values.astype(str).tolist()):
                if value in seen and kind == "crushing":
                    raise RecordingError(w, None, f"{label} {value!r} is also in {seen[value]}")
                seen[value] = w
    merged = xr.concat(parts, dim=_ROW_DIM[kind], data_vars="all", coords="all",
                       join="outer", combine_attrs="drop_conflicts", fill_value=np.nan)
    merged.attrs["source_file"] = "; ".join(where)
    merged.attrs["recording_kind"] = kind
    return merged


def _join_diameters(curves: xr.Dataset, crushing: xr.Dataset) -> tuple[xr.Dataset, str]:
    """Curves without a diameter take their particle's diameter from the crushing table."""
    ids = curves["particle_id"].values.astype(str)
    diameter = curves["diameter"].values.copy()
    lookup = dict(zip(crushing["particle_id"].values.astype(str).tolist(),
                      crushing["diameter"].values.tolist(), strict=True))
    missing = sorted(set(ids[~np.isfinite(diameter)].tolist()))
    joined = [p for p in missing if p in lookup]
    for p in joined:
        diameter[ids == p] = lookup[p]
    out = curves.copy()
    out["diameter"] = curves["diameter"].copy(data=diameter)
    if joined:
        out["diameter"].attrs["joined_from"] = crushing.attrs.get("source_file", "crushing")
    left = [p for p in missing if p not in lookup]
    text = (f"diameter of {len(joined)} of {len(missing)} curve(s) without one joined from "
            f"the crushing table by label")
    if left:
        text += f"; no diameter for {', '.join(map(repr, left[:5]))}: shape-only analysis " \
                "(contact point, break, Hertz exponent), no modulus"
    return out, text


def read_kind(path: str | os.PathLike, kind: str) -> tuple[xr.Dataset, dict]:
    """One kind of recording from a file (read as that kind, whatever its name) or a folder
    (recognised among its files): ``(dataset, report)``; the CLI's ``fit`` uses it."""
    path = Path(path)
    if path.is_dir():
        data = read_folder(path)
        if kind not in data:
            found = [k for k in data if k not in ("setup", "report")]
            raise RecordingError(path, None, f"no {kind} recording in the folder (found: "
                                 f"{', '.join(found) or 'none'}; see multiscale inspect)")
        return data[kind], data["report"]
    if not path.exists():
        raise RecordingError(path, None, "no such file")
    data = read_folder(path.parent, only={path.name: kind})
    if kind not in data:
        raise RecordingError(path, None, f"not read as {kind}")
    return data[kind], data["report"]


def read_folder(directory: str | os.PathLike, only: dict[str, str] | None = None) -> dict:
    """Read every recording in a folder, whatever the files are called.

    Returns
    -------
    dict
        Keys ``"crushing"``, ``"curves"``, ``"fragments"``, ``"sieve"``, ``"bed_curve"``,
        ``"size_distribution"`` for the kinds present (any subset), ``"setup"`` (the dict of
        ``recording.toml``, empty when absent) and ``"report"`` (what was understood: a
        JSON-ready dict; :func:`format_report`).
    only : dict, optional
        Read only these files (name -> kind), ignoring the folder's other files.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise RecordingError(directory, None, "not a folder")
    setup, setup_warnings, unused = {}, [], {}
    setup_path = directory / "recording.toml"
    if setup_path.exists():
        setup, setup_warnings, unused = setup_report(setup_path)
    columns = setup.get("columns", {}) if isinstance(setup.get("columns"), dict) else {}
    report: dict = {"folder": str(directory), "files": [], "joins": [],
                    "warnings": list(setup_warnings),
                    "setup": {"file": str(setup_path) if setup_path.exists() else None,
                              "unused_keys": {k: v for k, v in unused.items()}}}
    parts: dict[str, list[tuple[xr.Dataset, str]]] = {}
    pending = []
    for path in sorted(directory.iterdir()):
        if path.name.startswith(".") or not path.is_file() or path.name == "recording.toml":
            continue
        if only is not None and path.name not in only:
            continue
        if path.suffix.lower() not in _TABLE_SUFFIXES:
            report["files"].append({"file": str(path), "kind": None, "used": False,
                                    "why": f"not a table file ({path.suffix or 'no suffix'})"})
            continue
        options = file_options(setup, path.name)
        if only is not None:
            options["kind"] = only[path.name]
        if options.get("kind") == "ignore":
            report["files"].append({"file": str(path), "kind": "ignore", "used": False,
                                    "why": "recording.toml says kind = \"ignore\""})
            continue
        for table in read_tables(path, options):
            key = f"{path.name}#{table.sheet}" if table.sheet else path.name
            sheet_options = {**options, **file_options(setup, key)}
            kind = sheet_options.get("kind")
            if kind is not None:
                candidates, reason = [kind], "recording.toml says so"
            else:
                kind, candidates, reason = recognise(
                    table.header, columns, wide_sieve=bool(class_columns(table.header)))
                if kind == "curves" and "bed_curve" in candidates:
                    kind, reason = _curves_or_bed(table, columns, reason)
            pending.append((kind, candidates, reason, table, sheet_options))
    crushing_labels = set()
    for kind, _, _, table, _ in pending:
        if kind == "crushing":
            crushing_labels |= _labels_of(table, "crushing", columns)
    for kind, candidates, reason, table, options in pending:
        entry = {"file": table.where, "kind": kind, "reason": reason}
        if kind is None and set(candidates) >= {"curves", "bed_curve"}:
            labels = _labels_of(table, "curves", columns)
            if labels and labels <= crushing_labels:
                kind = "curves"
                entry.update(kind=kind, reason=reason + "; its labels are particles of the "
                             "crushing table: curves")
        if kind is None:
            what = (f"could be {' or '.join(candidates)}" if candidates else
                    "no recording kind fits its columns")
            entry.update(used=False, candidates=candidates, header=table.header,
                         why=f"{what}: say which in recording.toml as "
                             f"[file.\"{table.path.name}\"] kind = \"...\" (or \"ignore\")")
            report["warnings"].append(f"{table.where}: not used: {what} ({reason})")
            report["files"].append(entry)
            continue
        file_report: dict = {}
        ds = _read(kind, table, options, columns, file_report)
        entry.update(file_report)
        entry.update(kind=kind, used=True, reason=reason, candidates=candidates)
        entry.update(_summary(kind, ds))
        for note in entry.get("notes", []):
            if "guess" in note or "not stated" in note or "weighing" in note:
                report["warnings"].append(f"{table.where}: {note}")
        report["files"].append(entry)
        parts.setdefault(kind, []).append((ds, table.where))
    out: dict = {}
    for kind, items in parts.items():
        out[kind] = _merge(kind, [d for d, _ in items], [w for _, w in items])
        if len(items) > 1:
            report["joins"].append(f"{kind}: {len(items)} tables joined "
                                   f"({', '.join(Path(w).name for _, w in items)})")
    if "curves" in out and "crushing" in out and not np.all(
            np.isfinite(out["curves"]["diameter"].values)):
        out["curves"], text = _join_diameters(out["curves"], out["crushing"])
        report["joins"].append(text)
    elif "curves" in out and not np.all(np.isfinite(out["curves"]["diameter"].values)):
        report["joins"].append("curves without a diameter and no crushing table to join "
                               "from: shape-only analysis, no modulus")
    report["kinds"] = {k: [w for _, w in items] for k, items in parts.items()}
    out["setup"] = setup
    out["report"] = report
    return out


def _labels_of(table, kind: str, columns: dict) -> set[str]:
    from multiscale.columns import map_columns

    for m in map_columns(table.header, kind, columns):
        if m.quantity is not None and m.quantity.kind == "label":
            return {" ".join(r[m.index].split()) for r in table.rows}
    return set()


def _curves_or_bed(table, columns: dict, reason: str) -> tuple[str | None, str]:
    """time + displacement + force with a label: single-particle curves when the label
    column names particles (``particle``, ``specimen``, ``sample``) or there is none; a tie
    with bed curves when it names tests (``test``, ``bed``, ``run``)."""
    from multiscale.columns import map_columns

    for m in map_columns(table.header, "curves", columns):
        if m.quantity is not None and m.quantity.kind == "label":
            if m.words in _PARTICLE_WORDS or m.via == "[columns]":
                return "curves", reason + f"; {m.file_column!r} names particles"
            return None, (f"time, displacement and force with {m.file_column!r}: single-"
                          "particle curves or bed curves")
    return "curves", reason


def format_report(report: dict) -> str:
    """The report of :func:`read_folder` as text for a terminal."""
    lines = [f"recordings in {report['folder']}"]
    for f in report["files"]:
        head = f"  {f['file']}"
        if not f.get("used", False):
            lines.append(f"{head}: NOT USED - {f.get('why', '')}")
            continue
        extra = []
        if f.get("delimiter"):
            extra.append(f"{f['delimiter']}-separated" if f["delimiter"] != "xlsx" else
                         "workbook sheet")
        if f.get("decimal") == "comma":
            extra.append("decimal comma")
        if f.get("shape"):
            extra.append(f"{f['shape']} table of {f.get('values')}")
        lines.append(f"{head}: {f['kind']} ({'; '.join(extra)}) - {f['reason']}")
        labels = f.get("labels", {})
        counts = ", ".join(f"{k[2:]} {v}" for k, v in f.items() if k.startswith("n_") and
                           k != "n_rows")
        more = ", ..." if labels.get("n", 0) > 4 else ""
        lines.append(f"      {f.get('n_rows', '?')} rows from line {f.get('header_line')}; "
                     f"{labels.get('n', 0)} labels ({', '.join(labels.get('examples', []))}"
                     f"{more}){'; ' + counts if counts else ''}")
        for c in f.get("columns", []):
            unit = f" [{c['unit']}]" if c.get("unit") else ""
            conv = f", {c['conversion']}" if c.get("conversion") else ""
            if c["role"] == "size class":
                upper = c.get("upper_m")
                span = f"retained on {c['aperture_m']:g} m" + (
                    f" (< {upper:g} m)" if upper not in (None, float("inf")) else "")
                lines.append(f"      {c['column']!r:>28} -> size class, {span}")
                continue
            lines.append(f"      {c['column']!r:>28} -> {c['role']} {c['quantity']}{unit}{conv}"
                         + (f" ({c['matched']})" if c.get("matched") not in (None, "name")
                            else ""))
        for u in f.get("unused", []):
            lines.append(f"      {u['column']!r:>28} -> not used: {u['why']}")
        for note in f.get("notes", []):
            lines.append(f"      note: {note}")
    for j in report.get("joins", []):
        lines.append(f"  join: {j}")
    unused = report.get("setup", {}).get("unused_keys", {})
    if unused:
        lines.append(f"  recording.toml keys kept as metadata, not used: {', '.join(unused)}")
    for w in report.get("warnings", []):
        lines.append(f"  warning: {w}")
    return "\n".join(lines)
