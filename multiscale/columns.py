"""Column names to quantities: the recording kinds, their quantities and the names labs use.

A lab writes ``peak_force_N``, ``Force at break (kN)`` or ``Fmax``; the models use one
quantity, ``crushing_force`` in N. :data:`KINDS` lists each recording kind's quantities with
the synonyms a header may use (matched on the header's words, case and punctuation aside:
``"Force at break (kN)"`` -> words ``force_at_break``, unit kN; :func:`multiscale.units.
split_header`). A ``[columns]`` table in ``recording.toml`` maps any other header
explicitly (``"Fmax" = "crushing_force_N"``).

:func:`recognise` finds a table's kind from its columns: every kind whose required
quantities are all present is a candidate, scored by how many columns it explains; one best
candidate is the kind, a tie is ambiguous (the report names the candidates and
``recording.toml`` settles it with ``[file."NAME"] kind = ...``).
"""

from __future__ import annotations

from dataclasses import dataclass

from multiscale.units import DIMENSIONLESS, Unit, split_header

__all__ = ["KINDS", "Match", "Quantity", "map_columns", "recognise"]

_LABEL_WORDS = (
    "particle_id", "particle", "particle_no", "particle_number", "particle_name",
    "specimen", "specimen_id", "specimen_name", "specimen_no", "sample", "sample_id",
    "sample_name", "sample_no", "test", "test_id", "test_no", "test_name", "name", "id",
    "label", "run", "run_id",
)


@dataclass(frozen=True)
class Quantity:
    """One quantity a recording kind carries.

    ``dimension`` is the unit dimension the column must have (:class:`multiscale.units.
    Unit`), None for labels, flags and stages; ``kind`` is ``float``, ``label`` (text),
    ``flag`` (1/0, Y/N, yes/no, true/false) or ``stage`` (before/after or a number).
    """

    name: str
    dimension: str | None
    long_name: str
    synonyms: tuple[str, ...]
    required: bool = True
    kind: str = "float"


def _label(name: str, long_name: str, required: bool = True, extra=()) -> Quantity:
    return Quantity(name, None, long_name, (name, *extra, *_LABEL_WORDS), required, "label")


#: kind -> (canonical file name, row dimension, quantities); the canonical CSV of DESIGN.md
KINDS: dict[str, tuple[str, str, tuple[Quantity, ...]]] = {
    "crushing": ("crushing.csv", "test", (
        _label("particle_id", "particle identifier"),
        Quantity("diameter", "length", "particle diameter",
                 ("diameter", "particle_diameter", "specimen_diameter", "sample_diameter",
                  "dia", "d", "size", "particle_size")),
        Quantity("crushing_force", "force", "crushing force",
                 ("crushing_force", "peak_force", "max_force", "maximum_force",
                  "force_at_break", "break_force", "breaking_force", "failure_force",
                  "fracture_force", "force_at_failure", "force_at_fracture", "peak_load",
                  "max_load", "maximum_load", "load_at_break", "failure_load",
                  "fracture_load", "breaking_load", "fmax", "f_max", "force", "load")),
        Quantity("broken", None, "particle broke at this force (0: right-censored)",
                 ("broken", "failed", "failure", "fractured", "broke", "did_break",
                  "crushed"), required=False, kind="flag"),
    )),
    "curves": ("curves.csv", "sample", (
        _label("particle_id", "particle identifier", required=False),
        Quantity("time", "time", "time", ("time", "elapsed_time", "test_time", "t")),
        Quantity("displacement", "length", "probe displacement",
                 ("displacement", "distance", "extension", "compressive_extension",
                  "deformation", "deflection", "travel", "position", "probe_displacement")),
        Quantity("force", "force", "probe force",
                 ("force", "load", "compressive_load", "compressive_force", "probe_force")),
        Quantity("diameter", "length", "particle diameter",
                 ("diameter", "particle_diameter", "specimen_diameter", "sample_diameter"),
                 required=False),
    )),
    "fragments": ("fragments.csv", "fragment", (
        _label("particle_id", "parent particle identifier",
               extra=("parent", "parent_id", "parent_particle", "parent_label")),
        Quantity("parent_diameter", "length", "parent particle diameter",
                 ("parent_diameter", "parent_size", "original_diameter",
                  "particle_diameter", "diameter")),
        Quantity("fragment_size", "length", "fragment Feret diameter",
                 ("fragment_size", "fragment_diameter", "fragment", "feret", "feret_diameter",
                  "feret_max", "max_feret", "size")),
    )),
    "sieve": ("sieve.csv", "row", (
        _label("test_id", "sieve test identifier", extra=("bed", "bed_id")),
        Quantity("stage", None, "stage of the test (before/after or a number)",
                 ("stage", "state", "condition", "phase", "before_after"),
                 required=False, kind="stage"),
        Quantity("aperture", "length", "sieve aperture (0: pan)",
                 ("aperture", "sieve", "sieve_size", "sieve_aperture", "mesh", "opening",
                  "sieve_opening")),
        Quantity("mass", "mass", "mass retained",
                 ("mass", "mass_retained", "retained", "weight", "weight_retained",
                  "retained_mass", "percent_retained", "retained_percent", "pct_retained",
                  "fraction_retained", "passing", "cumulative_passing", "percent_passing",
                  "cum_passing", "cumulative_percent_passing", "undersize")),
    )),
    "bed_curve": ("bed_curve.csv", "sample", (
        _label("test_id", "bed test identifier", extra=("bed", "bed_id")),
        Quantity("displacement", "length", "platen displacement",
                 ("displacement", "distance", "extension", "compression", "deformation",
                  "travel", "platen_displacement")),
        Quantity("force", "force", "platen force",
                 ("force", "load", "platen_force", "compressive_load", "top_force")),
        Quantity("base_force", "force", "force on the base",
                 ("base_force", "bottom_force", "base_load"), required=False),
    )),
    "size_distribution": ("size_distribution.csv", "point", (
        _label("test_id", "test identifier", required=False),
        Quantity("stage", None, "stage of the test (before/after or a number)",
                 ("stage", "state", "condition", "phase", "before_after", "population"),
                 required=False, kind="stage"),
        Quantity("size", "length", "particle size",
                 ("size", "particle_size", "diameter", "circular_diameter",
                  "equivalent_diameter", "circle_equivalent_diameter", "x", "x_area",
                  "xc_min", "x_c_min", "x_ma_min", "feret", "size_class", "d")),
        Quantity("cumulative_fraction", "fraction", "cumulative fraction undersize",
                 ("cumulative_fraction", "cumulative", "cum_fraction", "q3", "q0", "q2",
                  "passing", "cumulative_passing", "undersize", "cumulative_undersize",
                  "cum_vol", "cumulative_volume", "cumulative_number", "volume_under",
                  "number_under", "cumulative_volume_fraction", "cumulative_number_fraction")),
    )),
}
#: the words of the quantities that are measured but optional in every kind: a column of
#: these words is a quantity of its kind, never a covariate named like it
ROW_DIMENSIONS = {kind: dim for kind, (_, dim, _) in KINDS.items()}


@dataclass
class Match:
    """One header column mapped to a quantity (or a covariate when ``quantity`` is None)."""

    index: int
    file_column: str
    words: str
    unit: Unit | None
    unit_text: str | None
    quantity: Quantity | None = None
    via: str = "name"  # "name", "synonym", "[columns]"


def _matches(header: list[str], columns: dict[str, str]) -> list[Match]:
    out = []
    for i, column in enumerate(header):
        via = "name"
        target = columns.get(column)
        if target is not None:
            words, unit, text = split_header(target)
            via = "[columns]"
            if unit is None and text is None:  # "Fmax" = "crushing_force": the unit stays
                _, unit, text = split_header(column)
        else:
            words, unit, text = split_header(column)
        out.append(Match(i, column, words, unit, text, via=via))
    return out


def map_columns(header: list[str], kind: str, columns: dict[str, str] | None = None
                ) -> list[Match]:
    """Map every header column onto ``kind``'s quantities (first column of a quantity wins;
    the caller refuses a second one). Unmapped columns have ``quantity`` None."""
    _, _, quantities = KINDS[kind]
    out = _matches(header, columns or {})
    taken: set[str] = set()
    # exact canonical names first, then synonyms in the order the kind lists them
    for exact in (True, False):
        for m in out:
            if m.quantity is not None:
                continue
            for q in quantities:
                if q.name in taken and exact:
                    continue
                if (m.words == q.name) if exact else (m.words in q.synonyms):
                    if q.name in taken:
                        m.quantity = q  # a second column of one quantity: refused later
                        break
                    m.quantity = q
                    if m.words != q.name:
                        m.via = "synonym" if m.via == "name" else m.via
                    taken.add(q.name)
                    break
    return out


def _unit_fits(q: Quantity, unit: Unit) -> bool:
    """A column's unit fits its quantity: the same dimension, or a percentage for the mass
    of a sieve class, or a plain number for a fraction."""
    return (unit.dimension == q.dimension or (q.name == "mass" and unit.dimension == "fraction")
            or (q.dimension == "fraction" and unit.dimension == "dimensionless"))


def recognise(header: list[str], columns: dict[str, str] | None = None,
              wide_sieve: bool = False) -> tuple[str | None, list[str], str]:
    """The kind of a table from its header.

    Parameters
    ----------
    header : list of str
    columns : dict, optional
        ``[columns]`` of ``recording.toml`` (header -> canonical name).
    wide_sieve : bool
        The header has two or more size-class columns (:mod:`multiscale.sieve_tables`).

    Returns
    -------
    kind : str or None
        The recognised kind, None when no kind or several fit.
    candidates : list of str
        Every kind whose required quantities are present, best first.
    reason : str
        In words: which columns decided.
    """
    if wide_sieve:
        return "sieve", ["sieve"], "two or more size-class columns (a wide sieve table)"
    scored = []
    for kind, (_, _, quantities) in KINDS.items():
        matches = map_columns(header, kind, columns)
        found = {m.quantity.name for m in matches if m.quantity is not None}
        if all(q.name in found for q in quantities if q.required):
            dimensional = [m for m in matches if m.quantity is not None and
                           m.quantity.dimension is not None]
            fit = all(m.unit is None or _unit_fits(m.quantity, m.unit) for m in dimensional)
            if fit:
                scored.append((len(found), kind, sorted(found)))
    if not scored:
        return None, [], "no kind's required columns are all present"
    scored.sort(key=lambda s: -s[0])
    candidates = [k for _, k, _ in scored]
    if len(scored) > 1 and scored[0][0] == scored[1][0]:
        tied = [k for n, k, _ in scored if n == scored[0][0]]
        return None, candidates, (f"the columns fit {' and '.join(tied)} equally "
                                  f"({', '.join(scored[0][2])})")
    return candidates[0], candidates, f"columns {', '.join(scored[0][2])}"


# --------------------------------------------------------------------------- locating


@dataclass
class Located:
    """The columns of a table located for one kind (:func:`locate`).

    ``found``: quantity name -> column; ``covariates``: the other columns that hold data;
    ``report``: one dict per header column (file column, role, quantity, unit, conversion,
    how it was matched) and ``unused``: (column, why) of columns that hold nothing.
    """

    found: dict
    covariates: list
    report: list
    unused: list


_RESERVED = {"test", "stage", "stage_value", "aperture", "sample", "fragment", "row", "point",
             "mass_retained", "particle_id", "test_id", "label"}


def _example(q: Quantity) -> str:
    from multiscale.tables import FILE_UNIT

    return q.name + (f"_{FILE_UNIT[q.dimension]}" if q.dimension in FILE_UNIT else "")


def locate(table, kind: str, columns: dict[str, str] | None = None) -> Located:
    """Map a table's header onto ``kind``'s quantities, check units, keep the rest as
    covariates; every fault names the file and the header line.

    Parameters
    ----------
    table : multiscale.tables._Table
    kind : str
        A key of :data:`KINDS`.
    columns : dict, optional
        ``[columns]`` of ``recording.toml``: header -> canonical name (``"crushing_force_N"``).
    """
    from multiscale.tables import COVARIATE_DIMENSION, _Column

    _, dim, quantities = KINDS[kind]
    line = table.header_line
    matches = map_columns(table.header, kind, columns)
    found: dict = {}
    covariates: list = []
    report: list = []
    unused: list = []
    seen: dict[str, str] = {}
    for m in matches:
        column = m.file_column
        if not column:
            if all(not row[m.index] for row in table.rows):
                unused.append((f"column {m.index + 1}", "no name and no values"))
                continue
            raise table.error(line, f"empty column name (column {m.index + 1}) above values")
        if not column.isprintable():
            raise table.error(line, f"column {m.index + 1} name {column[:40]!r} has a control "
                              "character")
        if m.unit_text is not None:
            raise table.error(line, f"column {column!r}: unit {m.unit_text!r} not understood")
        q = m.quantity
        name = q.name if q is not None else (m.words or f"column_{m.index + 1}")
        if name in seen:
            raise table.error(line, f"columns {seen[name]!r} and {column!r} give the same "
                              f"quantity ({name})")
        seen[name] = column
        unit = m.unit
        if q is not None:
            if q.dimension is None:
                if unit is not None and unit.dimension != "dimensionless":
                    raise table.error(line, f"column {column!r}: {q.name} takes no unit")
                col = _Column(m.index, q.name, 1.0, "1", column)
            else:
                if unit is None and q.dimension == "fraction":
                    unit = DIMENSIONLESS  # a fraction 0-1 (a percentage needs its '%')
                if unit is None:
                    raise table.error(line, f"column {column!r}: {q.name} needs a unit "
                                      f"(e.g. {_example(q)} or '{column} (unit)')")
                if not _unit_fits(q, unit):
                    raise table.error(line, f"column {column!r}: unit {unit.text!r} is a "
                                      f"{unit.dimension}, {q.name} is a {q.dimension}")
                col = _Column(m.index, q.name, unit.scale, unit.si, column, unit.offset,
                              unit.describe(), unit.dimension)
            found[q.name] = col
            report.append({"column": column, "role": "quantity", "quantity": q.name,
                           "unit": unit.text if unit else None,
                           "si_unit": col.units, "conversion": col.conversion or None,
                           "matched": m.via})
            continue
        if name in _RESERVED or name == dim or name in {q.name for q in quantities}:
            raise table.error(line, f"column {column!r} clashes with the name {name!r}")
        expected = COVARIATE_DIMENSION.get(name)
        if expected is not None and unit is None:
            raise table.error(line, f"column {column!r}: {name} needs a unit suffix "
                              f"(e.g. {name}_mm)")
        if expected is not None and unit.dimension != expected:
            raise table.error(line, f"column {column!r}: unit {unit.text!r} is a "
                              f"{unit.dimension}, {name} is a {expected}")
        if all(not row[m.index] for row in table.rows) and table.rows:
            unused.append((column, "no values"))
            continue
        if unit is None:
            col = _Column(m.index, name, 1.0, "1", column)
        else:
            col = _Column(m.index, name, unit.scale, unit.si, column, unit.offset,
                          unit.describe(), unit.dimension)
        covariates.append(col)
        report.append({"column": column, "role": "covariate", "quantity": name,
                       "unit": unit.text if unit else None, "si_unit": col.units,
                       "conversion": col.conversion or None, "matched": m.via})
    missing = [q for q in quantities if q.required and q.name not in found]
    if missing:
        names = ", ".join(_example(q) for q in missing)
        words = "; ".join(f"{q.name}: {', '.join(q.synonyms[:6])}, ..." for q in missing)
        raise table.error(line, f"missing column(s): {names} (names read as them: {words}; "
                          "or map a header in recording.toml [columns])")
    return Located(found, covariates, report, unused)
