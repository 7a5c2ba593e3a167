"""Sieve tables in the shapes labs keep them, turned into the long canonical rows.

A sieve analysis may come

* **long** (``test, stage, aperture, mass``: the canonical ``sieve.csv``), or **wide**: one
  row per test, one column per size class, headed ``6.3 < s < 16 (mm)``, ``s > 16``,
  ``+16``, ``Pan``/``Residue``/``< 0.125``, ``16-31.5 mm`` or a bare aperture ``4.75``;
* as **mass retained** (g), **percent retained** (with or without a recovered-mass column)
  or **cumulative percent passing**;
* with before/after as a stage column, or as two tables (a feed and a product).

Every class is stored as the mass retained on its lower bound (the sieve it stayed on; the
pan is aperture 0). Cumulative passing P is turned into retained fractions exactly:
retained on the largest sieve ``a_0`` is ``1 - P(a_0)``, on ``a_j`` it is
``P(a_{j-1}) - P(a_j)``, and the pan holds ``P(a_k)`` of the smallest sieve. Percent-retained
classes are checked to sum to at most 100 %; a shortfall (material not reported, e.g. below
the finest sieve) is carried as ``mass_unreported``, never spread over the classes.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import xarray as xr

from multiscale.columns import KINDS
from multiscale.tables import (
    _attrs,
    _check,
    _Column,
    _covariate_vars,
    _floats,
    _labels,
    _need_rows,
    _parse_float,
)
from multiscale.units import parse_unit, split_header

__all__ = ["SizeClass", "class_columns", "parse_class", "read_sieve", "values_kind"]

_NUM = r"([0-9]+(?:[.,][0-9]+)?)"
_PAN_WORDS = {"pan", "residue", "bottom", "receiver", "fines", "pan_mass", "rest", "base"}
_SIZE_UNITS = ("mm", "um", "µm", "μm", "m", "cm", "in")


@dataclass(frozen=True)
class SizeClass:
    """A size class of a wide sieve table: retained between ``lower`` and ``upper`` (m).

    ``lower`` is the aperture the material stayed on (0: the pan); ``upper`` is inf for the
    top class, None when the header names only the sieve (a bare aperture).
    """

    column: int
    header: str
    lower: float
    upper: float | None
    unit_stated: bool


def _number(text: str) -> float:
    return float(text.replace(",", "."))


def parse_class(header: str, default_unit: str = "mm") -> tuple[float, float | None, bool] | None:
    """``(lower_m, upper_m, unit_stated)`` of a class header, or None when it is no class.

    ``"6.3 < s < 16 (mm)"`` -> (0.0063, 0.016); ``"s >16 (mm)"`` -> (0.016, inf);
    ``"Pan"``, ``"< 0.125"`` -> (0, 0.000125 or None); ``"4.75"`` -> (0.00475, None);
    ``"16-31.5 mm"`` -> (0.016, 0.0315); ``"+16"`` -> (0.016, inf); ``"-0.125"`` -> pan.
    """
    text = header.strip()
    unit_text = None
    bracket = re.fullmatch(r"(.*?)\s*[\(\[]\s*([^()\[\]]+?)\s*[\)\]]\s*", text)
    if bracket:
        text, unit_text = bracket.group(1).strip(), bracket.group(2)
    else:
        trailing = re.fullmatch(r"(.*?[0-9.])\s*(mm|um|µm|μm|cm|m|in)", text)
        if trailing:
            text, unit_text = trailing.group(1).strip(), trailing.group(2)
    if unit_text is not None:
        unit = parse_unit(unit_text)
        if unit is None or unit.dimension != "length":
            return None
        scale = unit.scale
    else:
        scale = parse_unit(default_unit).scale
    stated = unit_text is not None
    low = text.lower().replace("–", "-").replace("—", "-").replace("≤", "<").replace("≥", ">")
    low = " ".join(low.split())
    if "_".join(low.split()) in _PAN_WORDS:
        return 0.0, None, stated
    patterns = (
        (rf"{_NUM}\s*<\s*[a-z]*\s*<=?\s*{_NUM}", "between"),
        (rf"{_NUM}\s*<=?\s*[a-z]+\s*<\s*{_NUM}", "between"),
        (rf"{_NUM}\s*(?:-|to|\.\.|/)\s*{_NUM}", "between"),
        (rf"(?:[a-z]+\s*)?>=?\s*{_NUM}", "above"),
        (rf"\+\s*{_NUM}", "above"),
        (rf"{_NUM}\s*\+", "above"),
        (rf"(?:over|above)\s+{_NUM}", "above"),
        (rf"(?:[a-z]+\s*)?<=?\s*{_NUM}", "below"),
        (rf"-\s*{_NUM}", "below"),
        (rf"(?:under|below)\s+{_NUM}", "below"),
        (_NUM, "sieve"),
    )
    for pattern, what in patterns:
        m = re.fullmatch(pattern, low)
        if m is None:
            continue
        a = _number(m.group(1)) * scale
        if what == "between":
            b = _number(m.group(2)) * scale
            return (min(a, b), max(a, b), stated) if a != b else None
        if what == "above":
            return a, math.inf, stated
        if what == "below":
            return 0.0, a, stated
        return a, None, stated
    return None


def class_columns(header: list[str], default_unit: str = "mm") -> list[SizeClass]:
    """The size-class columns of a header (two or more make a wide sieve table)."""
    out = []
    for i, h in enumerate(header):
        parsed = parse_class(h, default_unit)
        if parsed is not None:
            out.append(SizeClass(i, h, parsed[0], parsed[1], parsed[2]))
    return out if len(out) >= 2 else []


_STATEMENTS = (
    ("cumulative_passing", re.compile(r"passing|undersize|cumulative", re.I)),
    ("percent_retained", re.compile(r"(percent|%)\s*(of\s+\w+\s+\w+\s+)?retained|retained\s*"
                                    r"(in\s*)?(\(?%|percent)|percent of the", re.I)),
    ("mass_retained", re.compile(r"mass(es)?\s+retained|retained\s+mass|in\s+grams|\(g\)",
                                 re.I)),
)


def values_kind(texts: list[str]) -> str | None:
    """What a file says its class values are, from its metadata/comment texts, or None."""
    said = {kind for kind, pattern in _STATEMENTS for t in texts if pattern.search(t)}
    if len(said) == 1:
        return said.pop()
    if "cumulative_passing" in said and len(said) > 1:
        return None
    if said == {"percent_retained", "mass_retained"}:
        return "percent_retained"
    return None


# --------------------------------------------------------------------------- reading

_RECOVERED = {"mass_recovered", "recovered_mass", "total_mass", "sample_mass", "mass_total",
              "recovered", "total", "mass_sieved", "initial_mass", "dry_mass"}
_PASSING = {"passing", "cumulative_passing", "percent_passing", "cum_passing",
            "cumulative_percent_passing", "undersize"}
_STAGES = {"before": ("before", -math.inf), "feed": ("before", -math.inf),
           "initial": ("before", -math.inf), "original": ("before", -math.inf),
           "after": ("after", math.inf), "product": ("after", math.inf),
           "final": ("after", math.inf)}
#: the fraction a percent table's classes may exceed 100 % by, and the share a mass table
#: may exceed its recovered mass by: weighing and rounding (real SHPB sieve tables reach
#: 101.5 %); any excess over 0.5 % is a warning in the report, kept as given
_SUM_TOLERANCE = 0.02
_SUM_WARNING = 0.005


def _stage_label(cell: str) -> tuple[str, float]:
    """``"Before"``/``"feed"`` -> ("before", -inf); ``"2.50"`` -> ("2.5", 2.5); else
    ValueError."""
    word = cell.strip().lower()
    if word in _STAGES:
        return _STAGES[word]
    value = _parse_float(word)
    if value is None or not math.isfinite(value):
        raise ValueError(word)
    value += 0.0  # -0.0 -> 0.0
    return repr(value).removesuffix(".0") if value == int(value) else repr(value), value


def _stage_of_file(table, stated: str | None, notes: list[str]) -> str:
    """Stage of a table without a stage column: stated in recording.toml, else a word of the
    file name (feed/before/initial, product/after/final), else "after" (said in the report)."""
    if stated is not None:
        try:
            label, _ = _stage_label(str(stated))
        except ValueError:
            raise table.error(None, f"recording.toml stage {stated!r}: use before, after or "
                              "a number") from None
        notes.append(f"stage {label!r} from recording.toml")
        return label
    said = table.metadata.get("stage")
    if said:
        try:
            label, _ = _stage_label(said)
        except ValueError:
            raise table.error(None, f"metadata stage {said!r}: use before, after or a "
                              "number") from None
        notes.append(f"stage {label!r} from the file's metadata")
        return label
    words = set(re.split(r"[^a-z]+", table.path.stem.lower()))
    for word, (label, _) in _STAGES.items():
        if word in words:
            notes.append(f"no stage column: stage {label!r} read from the file name "
                         f"({table.path.name}) - a guess; state it in recording.toml")
            return label
    notes.append("no stage column: read as the product ('after'); state stage = \"before\" "
                 f"in recording.toml [file.\"{table.path.name}\"] if it is the feed")
    return "after"


def _values_of(table, stated: str | None, names: list[str], notes: list[str]) -> str | None:
    """mass_retained / percent_retained / cumulative_passing as stated, or said by the file."""
    if stated is not None:
        if stated not in ("mass_retained", "percent_retained", "cumulative_passing"):
            raise table.error(None, f"recording.toml values = {stated!r}: use mass_retained, "
                              "percent_retained or cumulative_passing")
        notes.append(f"class values: {stated} (recording.toml)")
        return stated
    said = values_kind(list(table.metadata.values()) + names)
    if said is not None:
        notes.append(f"class values: {said} (the file says so)")
    return said


def _long_rows(table, classes, label_col, stage_col, recovered_col, stage, values, notes):
    """Wide table -> canonical long rows ``(line, test, stage, aperture_m, value, unreported,
    basis)``; ``basis`` is "kg" (mass known) or "fraction"."""
    order = sorted(classes, key=lambda c: -c.lower)
    lowers = [c.lower for c in order]
    if len(set(lowers)) != len(lowers):
        dup = next(c for c in order if lowers.count(c.lower) > 1)
        raise table.error(table.header_line, f"two class columns retain on {dup.lower:g} m "
                          f"({dup.header!r})")
    for upper_class, lower_class in zip(order[:-1], order[1:], strict=True):
        if lower_class.upper not in (None, math.inf) and upper_class.lower > 0 and \
                not math.isclose(lower_class.upper, upper_class.lower, rel_tol=1e-6):
            notes.append(f"classes do not tile: {lower_class.header!r} ends at "
                         f"{lower_class.upper:g} m, {upper_class.header!r} starts at "
                         f"{upper_class.lower:g} m")
    if not all(c.unit_stated for c in order if c.lower > 0):
        notes.append("class headers without a unit read in mm (sieve report convention)")
    cells = np.full((len(table.rows), len(order)), np.nan)
    for i, row in enumerate(table.rows):
        for j, c in enumerate(order):
            text = row[c.column]
            value = _parse_float(text) if text else math.nan
            if value is None or math.isinf(value) or (value is not None and value < 0):
                raise table.error(table.lines[i], f"{c.header}: {text[:40]!r} is not a "
                                  "number >= 0")
            cells[i, j] = value
    recovered = None
    if recovered_col is not None:
        recovered = _floats(table, recovered_col, allow_empty=True)
    if values is None:
        values = _infer_values(table, order, cells, recovered, notes)
    rows = []
    for i, row in enumerate(table.rows):
        test = " ".join(row[label_col.index].split()) if label_col is not None else str(i + 1)
        if not test:
            raise table.error(table.lines[i], f"{label_col.file_column}: empty label")
        st = row[stage_col.index] if stage_col is not None else stage
        v = cells[i]
        if values == "cumulative_passing":
            if any(c.lower == 0 for c in order):
                raise table.error(table.header_line, "a pan column in a cumulative-passing "
                                  "table")
            retained = _retained_from_passing(v / 100.0)
            if retained is None:
                raise table.error(table.lines[i], "cumulative passing must fall from the "
                                  "largest sieve to the smallest and stay within 100 %")
            apertures = [c.lower for c in order] + [0.0]
            fractions, unreported = retained, 0.0
        else:
            apertures = [c.lower for c in order]
            if values == "percent_retained":
                fractions = v / 100.0
                total = float(np.nansum(fractions))
                if total > 1 + _SUM_TOLERANCE:
                    raise table.error(table.lines[i], f"classes sum to {100 * total:.4g} %: "
                                      "more than 100 %")
                unreported = max(0.0, 1.0 - total)
                if total > 1 + _SUM_WARNING:
                    notes.append(f"line {table.lines[i]}: classes of {test!r} sum to "
                                 f"{100 * total:.4g} % (weighing or rounding; kept as given)")
            else:
                fractions = v * 1e-3  # grams (the file unit of a mass-retained sieve table)
                total = float(np.nansum(fractions))
                unreported = 0.0
                if recovered is not None and math.isfinite(recovered[i]):
                    if total > recovered[i] * (1 + _SUM_TOLERANCE):
                        raise table.error(table.lines[i], f"classes hold {total * 1e3:.6g} g: "
                                          f"more than the recovered {recovered[i] * 1e3:.6g} g")
                    unreported = recovered[i] - total
        scale, basis = 1.0, "fraction"
        if values == "mass_retained":
            basis = "kg"
        elif recovered is not None and math.isfinite(recovered[i]):
            scale, basis = float(recovered[i]), "kg"
        for a, f in zip(apertures, fractions, strict=True):
            if math.isfinite(f):
                rows.append((table.lines[i], test, st, a, f * scale, unreported * scale, basis,
                             i))
    return rows, values


def _infer_values(table, order, cells, recovered, notes) -> str:
    """Guess the class values from the numbers (a warning in the report)."""
    sums = np.nansum(cells, axis=1)
    falling = all(np.all(np.diff(r[np.isfinite(r)]) <= 1e-9) for r in cells)
    if recovered is not None and np.all(np.isfinite(recovered)) and np.all(
            np.abs(sums * 1e-3 - recovered) <= 0.01 * recovered):
        guess = "mass_retained"
    elif np.all(np.abs(sums - 100.0) <= 0.5):
        guess = "percent_retained"
    elif falling and np.all(np.nanmax(cells, axis=1) <= 100.5) and \
            not any(c.lower == 0 for c in order):
        guess = "cumulative_passing"
    elif np.all(sums <= 100.5) and np.all(sums >= 50.0 * (1.0 - 1e-9)):  # 50 as printed:
        guess = "percent_retained"  # 0.01 + 49.98 + 0.01 sums to 49.99999999999999
    elif np.any(sums > 100.5 * (1 + _SUM_TOLERANCE)):
        guess = "mass_retained"  # classes summing far above 100 are no percentages
        notes.append("class values summing above 100 read as masses in g")
    else:
        raise table.error(None, "cannot tell whether the class values are masses, percent "
                          "retained or cumulative percent passing: state values = "
                          "\"mass_retained\" (or percent_retained, cumulative_passing) in "
                          f"recording.toml [file.\"{table.path.name}\"]")
    notes.append(f"class values read as {guess} (guessed from the numbers; state values in "
                 "recording.toml to be sure)")
    return guess


def _wide_table(table, classes, stage, values, columns, notes):
    """A wide sieve table as a long canonical :class:`_Table` (lines kept)."""
    from multiscale.columns import map_columns

    class_index = {c.column for c in classes}
    matches = map_columns(table.header, "sieve", columns)
    label_col = stage_col = recovered_col = None
    other = []
    for m in matches:
        if m.index in class_index:
            continue
        name = m.quantity.name if m.quantity is not None else m.words
        if name == "test_id" and label_col is None:
            label_col = _Column(m.index, "test_id", 1.0, "1", m.file_column)
        elif name == "stage" and stage_col is None:
            stage_col = _Column(m.index, "stage", 1.0, "1", m.file_column)
        elif m.words in _RECOVERED and m.unit is not None and m.unit.dimension == "mass":
            recovered_col = _Column(m.index, "mass_recovered", m.unit.scale, "kg",
                                    m.file_column)
        else:
            other.append(m)
    roles = [{"column": c.file_column, "role": "quantity", "quantity": q, "unit": u,
              "si_unit": si, "matched": "synonym"}
             for c, q, u, si in ((label_col, "test_id", None, "1"), (stage_col, "stage", None,
                                                                      "1"),
                                 (recovered_col, "mass_recovered", "g", "kg")) if c is not None]
    if label_col is None:
        notes.append("no test label column: tests labelled by their row (1, 2, ...)")
    if stage_col is None:
        stage = _stage_of_file(table, stage, notes)
    values = _values_of(table, values, [], notes)
    rows, values = _long_rows(table, classes, label_col, stage_col, recovered_col, stage,
                              values, notes)
    basis = {r[6] for r in rows}
    unit, scale = ("kg", 1.0) if basis == {"kg"} else ("(%)", 100.0)
    if len(basis) > 1:
        raise table.error(None, "some rows have a recovered mass and some not: give it for "
                          "every test or for none")
    header = ["test_id", "stage", "aperture_m", f"mass {unit}", f"mass_unreported {unit}"]
    header += [m.file_column for m in other]
    long_rows, lines = [], []
    for line, test, st, a, mass, unreported, _, i in rows:
        long_rows.append([test, st, repr(float(a)), repr(float(mass * scale)),
                          repr(float(unreported * scale))] +
                         [table.rows[i][m.index] for m in other])
        lines.append(line)
    from multiscale.tables import _Table

    out = _Table(table.path, dict(table.metadata), header, table.header_line, long_rows,
                 lines, table.sheet, table.delimiter, table.decimal, table.units_row,
                 list(table.notes))
    out.roles = roles
    return out, values


def read_sieve(path, *, stage: str | None = None, values: str | None = None,
               columns: dict | None = None, report: dict | None = None) -> xr.Dataset:
    """Read a sieve analysis (``sieve.csv``, or a wide/percent/passing table as labs keep them).

    Parameters
    ----------
    path : path-like or table
        Long: ``test_id, stage, aperture_<length>, mass_<mass>`` (``stage`` before, after
        or a number; aperture 0 the pan; within a (test, stage) apertures strictly monotonic,
        in one direction throughout the file); the mass column may instead be percent
        retained (``retained (%)``) or cumulative percent passing (``passing (%)``). Wide:
        one row per test, one column per size class (module docstring).
    stage : str, optional
        Stage of a table without a stage column (``recording.toml`` ``[file."NAME"]``).
    values : str, optional
        ``mass_retained``, ``percent_retained`` or ``cumulative_passing`` of a wide table
        when the file does not say.
    columns : dict, optional
        ``[columns]`` of ``recording.toml``.
    report : dict, optional
        Filled with what was understood.

    Returns
    -------
    xarray.Dataset
        Dimensions ``test`` (t,), ``stage`` (s,), ``aperture`` (a,): ``mass_retained`` (kg;
        or the fraction of the test's mass, units "1", when the file gives percentages and
        no recovered mass; NaN where a stack lacks that sieve or a test lacks that stage),
        ``mass_unreported`` (test, stage) when the file gives a shortfall; coordinates
        ``test`` (text labels, in order of appearance), ``stage`` (str: "before", numbers
        ascending, "after"), ``stage_value`` (float, -inf/+inf for before/after) and
        ``aperture`` (m, descending, pan 0 last). Covariates (``layer``, ``depth``,
        ``compression``, ``strain_rate``, ...) must be constant within a (test, stage) and
        become variables on (test, stage).
    """
    from multiscale.columns import locate
    from multiscale.tables import _read_table, _Table

    table = path if isinstance(path, _Table) else _read_table(path)
    notes: list[str] = []
    shape = "long"
    classes = class_columns(table.header)
    original = table
    if classes:
        shape = "wide"
        table, values = _wide_table(table, classes, stage, values, columns, notes)
        columns = None
    located = locate(table, "sieve", columns)
    found, covariates = located.found, located.covariates
    _need_rows(table, 1, "sieve rows")
    tests = _labels(table, found["test_id"])
    if "stage" in found:
        stage_cells = [row[found["stage"].index] for row in table.rows]
    else:
        stage_cells = [_stage_of_file(table, stage, notes)] * len(table.rows)
    labels, stage_values = [], []
    for i, cell in enumerate(stage_cells):
        try:
            label, value = _stage_label(cell)
        except ValueError:
            raise table.error(table.lines[i], f"stage {cell[:40]!r}: use before, after or a "
                              "number") from None
        labels.append(label)
        stage_values.append(value)
    mass_col = found["mass"]
    for row in table.rows:  # "Pan", "Residue" in an aperture column: the pan
        cell = row[found["aperture"].index]
        if "_".join(cell.lower().split()) in _PAN_WORDS:
            row[found["aperture"].index] = "0"
    aperture = _floats(table, found["aperture"])
    _check(table, aperture < 0, found["aperture"], "negative aperture")
    mass = _floats(table, mass_col)
    _check(table, mass < 0, mass_col, "negative mass")
    fraction = mass_col.units == "1"
    if shape == "long":
        words = split_header(mass_col.file_column)[0]
        values = values or ("cumulative_passing" if words in _PASSING else
                            "percent_retained" if fraction else "mass_retained")
    unreported_col = next((c for c in covariates if c.name == "mass_unreported"), None)
    covariates = [c for c in covariates if c is not unreported_col]

    tests = _split_samples(table, tests, labels, aperture, covariates, notes)
    blocks: dict[tuple[str, str], list[int]] = {}
    for i, key in enumerate(zip(tests.tolist(), labels, strict=True)):
        blocks.setdefault(key, []).append(i)
    direction = _check_apertures(table, blocks, aperture)

    test_coord = np.array(list(dict.fromkeys(tests.tolist())), dtype=str)
    t_index = {t: k for k, t in enumerate(test_coord.tolist())}
    stage_pairs = sorted(set(zip(stage_values, labels, strict=True)))
    stage_coord = np.array([label for _, label in stage_pairs], dtype=str)
    s_index = {s: k for k, s in enumerate(stage_coord.tolist())}
    stage_value = np.array([v for v, _ in stage_pairs])
    aperture_coord = np.unique(aperture)[::-1]
    if shape == "long" and values == "cumulative_passing" and aperture_coord[-1] != 0:
        aperture_coord = np.append(aperture_coord, 0.0)
    ti = np.array([t_index[t] for t in tests.tolist()])
    si = np.array([s_index[s] for s in labels])
    ai = np.searchsorted(-aperture_coord, -aperture)
    grid = np.full((test_coord.size, stage_coord.size, aperture_coord.size), np.nan)
    grid[ti, si, ai] = mass
    if shape == "long" and values == "cumulative_passing":
        grid = _passing_to_retained(table, blocks, grid, t_index, s_index, mass_col)
        notes.append("cumulative passing turned into the fraction retained on each sieve "
                     "(pan: passing at the smallest sieve)")
    if shape == "long" and values == "percent_retained":
        _check_percent_sums(table, blocks, grid, t_index, s_index)
    units = "1" if fraction or values == "cumulative_passing" else "kg"
    data = {
        "mass_retained": (("test", "stage", "aperture"), grid,
                          {"units": units, "long_name": "mass retained on the sieve" if
                           units == "kg" else "fraction of the test's mass retained on the "
                           "sieve", "values_in_file": values or "mass_retained"}),
    }
    if unreported_col is not None:
        covariates.append(unreported_col)
    for name, var in _covariate_vars(table, covariates, "row").items():
        data[name] = _per_block(table, blocks, var, test_coord, t_index, s_index)
    if unreported_col is not None:
        attrs = dict(data["mass_unreported"][2])
        attrs.update(units=units, long_name="mass not reported in any class (the shortfall "
                     "of the classes from the recovered mass or 100 %)")
        data["mass_unreported"] = (data["mass_unreported"][0], data["mass_unreported"][1],
                                   attrs)
    q = {q.name: q for q in KINDS["sieve"][2]}
    coords = {
        "test": ("test", test_coord, {"units": "1", "long_name": q["test_id"].long_name}),
        "stage": ("stage", stage_coord, {"units": "1", "long_name": q["stage"].long_name}),
        "stage_value": ("stage", stage_value,
                        {"units": "1", "long_name": "stage as a number (before -inf, after inf)"}),
        "aperture": ("aperture", aperture_coord, {"units": "m", "long_name": "sieve aperture"}),
    }
    attrs = _attrs(table, "sieve")
    attrs["aperture_order_in_file"] = "ascending" if direction > 0 else "descending"
    attrs["sieve_table_shape"] = shape
    if report is not None:
        from multiscale.recordings import _table_report

        report.update(_table_report(table, "sieve", located))
        if shape == "wide":
            report["columns"] = [
                {"column": c.header, "role": "size class", "quantity": "mass_retained",
                 "aperture_m": c.lower, "upper_m": c.upper, "unit": values,
                 "si_unit": units} for c in classes
            ] + table.roles + [c for c in report["columns"] if c["column"] in original.header
                               and c["quantity"] not in ("test_id", "stage")]
            report["n_rows"] = len(original.rows)
        report["shape"] = shape
        report["values"] = values or "mass_retained"
        report["notes"] = report.get("notes", []) + notes
    return xr.Dataset(data, coords=coords, attrs=attrs)


_SAMPLE_WORDS = ("layer", "depth", "position", "sample", "level", "height", "replicate")


def _aperture_repeats(keys: list[str], aperture: np.ndarray) -> bool:
    """Some aperture appears twice under one key (one sieve stack)."""
    seen: dict[str, set] = {}
    for k, a in zip(keys, aperture.tolist(), strict=True):
        if a in seen.setdefault(k, set()):
            return True
        seen[k].add(a)
    return False


def _split_samples(table, tests, stages, aperture, covariates, notes) -> np.ndarray:
    """Samples of one test told apart by a column (a bed sieved by layer or depth): where an
    aperture repeats within a (test, stage), the first covariate column that is constant
    within every stack and tells the stacks apart joins the test's label
    (``"B1-1 depth_mm=4.6"``); the report says so."""
    key = [f"{t}\x00{s}" for t, s in zip(tests.tolist(), stages, strict=True)]
    if not _aperture_repeats(key, aperture):
        return tests
    ranked = sorted(covariates, key=lambda c: (not any(w in c.name for w in _SAMPLE_WORDS)))
    for col in ranked:
        cells = [" ".join(r[col.index].split()) for r in table.rows]
        if not _aperture_repeats([f"{k}\x00{c}" for k, c in zip(key, cells, strict=True)],
                                 aperture):
            notes.append(f"samples of one test told apart by {col.file_column}: each "
                         f"(test, {col.file_column}) is one sieved sample, labelled "
                         f"'<test> {col.file_column}=<value>'")
            return np.array([f"{t} {col.file_column}={c}" for t, c in
                             zip(tests.tolist(), cells, strict=True)], dtype=str)
    return tests


def _check_apertures(table, blocks, aperture) -> int:
    direction = 0  # -1 descending, +1 ascending, 0 not yet known
    for key, rows in blocks.items():
        for a, b in zip(rows[:-1], rows[1:], strict=True):
            if aperture[b] == aperture[a]:
                raise table.error(table.lines[b], f"duplicate aperture {aperture[b]:g} m for "
                                  f"test {key[0]!r}, stage {key[1]} (line {table.lines[a]})")
            step = 1 if aperture[b] > aperture[a] else -1
            if direction == 0:
                direction = step
            elif step != direction:
                order = "descending" if direction < 0 else "ascending"
                raise table.error(table.lines[b], f"apertures not monotonic: test {key[0]!r}, "
                                  f"stage {key[1]} breaks the {order} order of the file "
                                  f"(line {table.lines[a]})")
    return direction


def _passing_to_retained(table, blocks, grid, t_index, s_index, col):
    out = np.full_like(grid, np.nan)
    for (t, s), rows in blocks.items():
        p = grid[t_index[t], s_index[s], :-1]
        have = np.isfinite(p)
        r = _retained_from_passing(p[have])  # a sieve missing from this stack: skipped
        if r is None:
            raise table.error(table.lines[rows[0]], f"{col.file_column}: cumulative passing of "
                              f"test {t!r}, stage {s} must fall from the largest sieve to the "
                              "smallest and stay within 100 %")
        out[t_index[t], s_index[s], np.flatnonzero(have)] = r[:-1]
        out[t_index[t], s_index[s], -1] = r[-1]
    return out


def _retained_from_passing(p: np.ndarray) -> np.ndarray | None:
    """Fractions retained on each sieve and in the pan from cumulative passing ``p``
    (fractions, largest sieve first; NaN where a sieve is missing): ``1 - p_0``,
    ``p_{j-1} - p_j``, and ``p_last`` in the pan (module docstring). None when ``p`` rises
    towards the smaller sieves or exceeds 100 %."""
    finite = p[np.isfinite(p)]
    if np.any(finite > 1 + _SUM_TOLERANCE) or np.any(np.diff(finite) > 1e-9):
        return None
    r = np.empty(p.size + 1)
    r[0] = 1.0 - p[0]
    r[1:-1] = p[:-1] - p[1:]
    r[-1] = p[-1]
    return np.clip(r, 0.0, None)


def _check_percent_sums(table, blocks, grid, t_index, s_index) -> None:
    for (t, s), rows in blocks.items():
        total = float(np.nansum(grid[t_index[t], s_index[s]]))
        if total > 1 + _SUM_TOLERANCE:
            raise table.error(table.lines[rows[-1]], f"classes of test {t!r}, stage {s} sum "
                              f"to {100 * total:.4g} %: more than 100 %")


def _per_block(table, blocks, var, test_coord, t_index, s_index):
    shape = (test_coord.size, len(s_index))
    values = np.full(shape, "", dtype=object) if var.dtype.kind in "US" else np.full(shape,
                                                                                     np.nan)
    for (t, s), rows in blocks.items():
        first = rows[0]
        for r in rows[1:]:
            a, b = var.values[r], var.values[first]
            if not (a == b or (var.dtype.kind == "f" and np.isnan(a) and np.isnan(b))):
                raise table.error(table.lines[r], f"{var.attrs['file_column']} changes within "
                                  f"test {t!r}, stage {s} (line {table.lines[first]})")
        values[t_index[t], s_index[s]] = var.values[first]
    if values.dtype == object:
        values = values.astype(str)
    return (("test", "stage"), values, dict(var.attrs))
