"""Property-based fuzz tests of the recording readers, written from the readers' public contract
only.

What is checked:

1. valid files built from random delimiters, decimal marks, unit spellings, synonym headers,
   column orders, labels and numbers are read to the written values in SI (rel 1e-9), with the
   written labels and the delimiter/decimal mark that was used (crushing, curves, wide sieve
   tables, size distributions; crushing also as an .xlsx workbook);
2. the same data written comma/point, semicolon/decimal comma and tab give equal Datasets;
3. random corruptions of valid files give a Dataset or a RecordingError naming the file with a
   line that exists in it (or None) -- never another exception and never a hang;
4. folders of random bytes, random text, random workbooks and a random recording.toml give a
   dict or a RecordingError naming a file of the folder (or the folder); format_report works on
   any report;
5. a wide percent-retained sieve table whose rows sum to less than 100 % keeps its fractions (no
   rescaling).
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import math
import re
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, assume, given, note, settings
from hypothesis import strategies as st

from multiscale.errors import RecordingError
from multiscale.folders import format_report
from multiscale.recordings import (
    read_bed_curve,
    read_crushing,
    read_curves,
    read_fragments,
    read_recording_folder,
    read_sieve,
    read_size_distribution,
)

READERS = {
    "crushing": read_crushing,
    "curves": read_curves,
    "fragments": read_fragments,
    "sieve": read_sieve,
    "bed_curve": read_bed_curve,
    "size_distribution": read_size_distribution,
}
FOLDER_KEYS = {"crushing", "curves", "fragments", "sieve", "bed_curve", "size_distribution"}


def fuzz_settings(n):
    return settings(
        max_examples=n,
        deadline=None,
        database=None,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.function_scoped_fixture,
            HealthCheck.data_too_large,
            HealthCheck.filter_too_much,
        ],
    )


# -------------------------------------------------------------------------------------------------
# guards: hangs and the error contract
# -------------------------------------------------------------------------------------------------


class Hang(BaseException):
    """Raised by the alarm; a BaseException, so a reader's `except Exception` cannot swallow it."""


@contextlib.contextmanager
def time_limit(seconds=20):
    def _alarm(signum, frame):
        raise Hang(f"reader did not return within {seconds} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def count_lines(path: Path) -> int:
    """A generous count of the lines of a file (rows of the largest sheet for a workbook)."""
    path = Path(path)
    if not path.is_file():
        return 0
    data = path.read_bytes()
    if not data:
        return 0
    counts = [data.count(b"\n") + 1, data.count(b"\r") + 1]
    for enc in ("utf-8", "latin-1", "utf-16"):
        try:
            text = data.decode(enc, errors="replace")
        except Exception:  # noqa: BLE001 - counting only
            continue
        counts.append(len(text.splitlines()) + 1)
    if data[:2] == b"PK":
        try:
            import openpyxl

            with contextlib.redirect_stderr(io.StringIO()):
                wb = openpyxl.load_workbook(path, read_only=False, data_only=True)
            counts.extend(ws.max_row or 0 for ws in wb.worksheets)
        except Exception:  # noqa: BLE001 - counting only
            pass
    return max(counts)


def check_error(e: RecordingError, allowed_paths, folder=None):
    """The RecordingError contract: .path names an allowed file (or the folder), .line exists."""
    assert isinstance(e, ValueError)
    assert isinstance(e.fault, str) and e.fault, repr(e.fault)
    assert isinstance(e.path, str), repr(e.path)
    assert e.line is None or (isinstance(e.line, int) and not isinstance(e.line, bool)), repr(
        e.line
    )
    if e.line is None:
        assert str(e) == f"{e.path}: {e.fault}"
    else:
        assert str(e) == f"{e.path}, line {e.line}: {e.fault}"
    named = None
    for p in sorted((str(p) for p in allowed_paths), key=len, reverse=True):
        if e.path == p or (p.lower().endswith((".xlsx", ".xlsm")) and e.path.startswith(p)):
            named = p
            break
    if named is None and folder is not None and e.path.rstrip("/\\") == str(folder).rstrip("/\\"):
        assert e.line is None, f"a line number {e.line} given for the folder {e.path}"
        return
    assert named is not None, (
        f"error names {e.path!r}, not one of {[str(p) for p in allowed_paths]}: {e}"
    )
    if e.line is not None:
        n = count_lines(Path(named))
        assert 1 <= e.line <= n, f"line {e.line} does not exist in {named} ({n} lines): {e}"


def call_reader(fn, path, **kw):
    """Dataset, or None after checking a RecordingError; any other exception propagates (a bug)."""
    try:
        with time_limit():
            ds = fn(path, **kw)
    except RecordingError as e:
        note(f"RecordingError: {e}")
        check_error(e, [path])
        return None
    assert isinstance(ds, xr.Dataset), type(ds)
    return ds


# -------------------------------------------------------------------------------------------------
# building tables
# -------------------------------------------------------------------------------------------------


class Num(str):
    """A number cell written with '.'; the writer swaps in the decimal comma."""


def fixed(k: int, d: int) -> Num:
    """The integer k / 10**d written with exactly d decimals (exact, no float rounding)."""
    s = str(abs(k)).rjust(d + 1, "0")
    body = s if d == 0 else s[:-d] + "." + s[-d:]
    return Num(("-" if k < 0 else "") + body)


@st.composite
def number_in(draw, lo, hi, dmin=1, dmax=4):
    """A number text in [lo, hi] (file units), > 0, with dmin..dmax decimals (at least one)."""
    d = draw(st.integers(dmin, dmax))
    while True:
        a, b = math.ceil(lo * 10**d), math.floor(hi * 10**d)
        a = max(a, 1)
        if a <= b:
            break
        d += 1
    return fixed(draw(st.integers(a, b)), d)


BAD_LABELS = {
    "nan",
    "na",
    "n/a",
    "null",
    "none",
    "inf",
    "infinity",
    "yes",
    "no",
    "y",
    "n",
    "true",
    "false",
    "before",
    "after",
    "pan",
    "total",
    "sum",
    "mean",
    "average",
    "avg",
    "std",
    "sd",
    "min",
    "max",
    "median",
    "missing",
    "void",
    "unit",
    "units",
    "feed",
    "product",
}
_LETTERS = st.characters(categories=("Lu", "Ll")) | st.sampled_from(
    "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
)
_LABEL_BODY = _LETTERS | st.sampled_from("0123456789") | st.sampled_from(list("  --_."))


def norm(s) -> str:
    return " ".join(str(s).split())


@st.composite
def label(draw):
    first = draw(_LETTERS)
    rest = draw(st.text(_LABEL_BODY, max_size=12))
    lab = first + rest
    n = norm(lab)
    assume(len(n) >= 2 and n.lower() not in BAD_LABELS)
    return lab


@st.composite
def labels(draw, n):
    out, seen = [], set()
    while len(out) < n:
        lab = draw(label())
        key = norm(lab).casefold()
        if key in seen:
            continue
        seen.add(key)
        out.append(lab)
    return out


@dataclass
class Col:
    quantity: str
    snake: str
    display: str
    values: list
    unit: str | None = None


LEN_UNITS = [("mm", 1e-3), ("um", 1e-6), ("µm", 1e-6), ("m", 1.0)]
FORCE_UNITS = [("N", 1.0), ("kN", 1e3), ("mN", 1e-3)]
TIME_UNITS = [("s", 1.0), ("sec", 1.0), ("ms", 1e-3), ("min", 60.0)]
SUFFIX_OK = {"mm", "um", "m", "N", "kN", "mN", "s", "ms", "min"}

ID_NAMES = [
    ("particle", "Particle"),
    ("specimen", "Specimen"),
    ("sample", "Sample"),
    ("test", "Test"),
    ("name", "Name"),
    ("particle_id", "Test ID"),
]
FORCE_NAMES = [
    ("crushing_force", "Crushing force"),
    ("peak_force", "Peak Force"),
    ("max_force", "Max force"),
    ("peak_force", "Force at break"),
    ("crushing_force", "Peak force"),
]
BROKEN_NAMES = [("broken", "Broken"), ("failed", "Failed")]
BROKEN_WORDS = [
    ("1", "0"),
    ("Y", "N"),
    ("y", "n"),
    ("yes", "no"),
    ("Yes", "No"),
    ("true", "false"),
    ("True", "False"),
    ("TRUE", "FALSE"),
]


@dataclass
class Table:
    kind: str
    cols: list
    expect: dict = field(default_factory=dict)
    meta_lines: list = field(default_factory=list)  # extra '# key: value' lines


def unit_choice(units, unit_style):
    if unit_style == "suffix":
        return [u for u in units if u[0] in SUFFIX_OK]
    return units


@st.composite
def crushing_table(draw, unit_style):
    n = draw(st.integers(3, 9))
    labs = draw(labels(n))
    du, df = draw(st.sampled_from(unit_choice(LEN_UNITS, unit_style)))
    fu, ff = draw(st.sampled_from(unit_choice(FORCE_UNITS, unit_style)))
    diam = [draw(number_in(2e-4 / df, 0.1 / df)) for _ in range(n)]
    force = [draw(number_in(0.05 / ff, 5e4 / ff)) for _ in range(n)]
    with_broken = draw(st.booleans())
    flags = [1] * n
    if with_broken:
        flags = draw(
            st.lists(st.sampled_from([0, 1]), min_size=n, max_size=n).filter(lambda f: sum(f) >= 3)
        )
    cols = [
        Col("id", *draw(st.sampled_from(ID_NAMES)), labs),
        Col("diameter", "diameter", draw(st.sampled_from(["Diameter", "diameter"])), diam, du),
        Col("crushing_force", *draw(st.sampled_from(FORCE_NAMES)), force, fu),
    ]
    if with_broken:
        yes, no = draw(st.sampled_from(BROKEN_WORDS))
        cols.append(
            Col("broken", *draw(st.sampled_from(BROKEN_NAMES)), [yes if f else no for f in flags])
        )
    expect = {
        "labels": labs,
        "diameter": [float(v) * df for v in diam],
        "crushing_force": [float(v) * ff for v in force],
        "broken": flags if with_broken else None,
    }
    return Table("crushing", cols, expect)


@st.composite
def curves_table(draw, unit_style):
    ncurves = draw(st.integers(1, 3))
    labs = draw(labels(ncurves))
    tu, tf = draw(st.sampled_from(unit_choice(TIME_UNITS, unit_style)))
    xu, xf = draw(st.sampled_from(unit_choice(LEN_UNITS, unit_style)))
    fu, ff = draw(st.sampled_from(unit_choice(FORCE_UNITS, unit_style)))
    td = draw(st.integers(1, 3))
    ids, times, disp, force = [], [], [], []
    step_max = max(1, int(round(2.0 / tf * 10**td)))
    for lab in labs:
        m = draw(st.integers(3, 12))
        steps = draw(st.lists(st.integers(1, step_max), min_size=m, max_size=m))
        t0 = draw(st.integers(0, step_max))
        k = t0
        for s in steps:
            ids.append(lab)
            times.append(fixed(k, td))
            k += s
            disp.append(draw(number_in(1e-6 / xf, 0.02 / xf)))
            force.append(draw(number_in(0.01 / ff, 1e4 / ff)))
    cols = [
        Col("id", *draw(st.sampled_from(ID_NAMES)), ids),
        Col("time", "time", draw(st.sampled_from(["Time", "time"])), times, tu),
        Col(
            "displacement",
            *draw(
                st.sampled_from(
                    [
                        ("displacement", "Displacement"),
                        ("distance", "Distance"),
                        ("extension", "Extension"),
                    ]
                )
            ),
            disp,
            xu,
        ),
        Col("force", *draw(st.sampled_from([("force", "Force"), ("load", "Load")])), force, fu),
    ]
    expect = {
        "labels": ids,
        "time": [float(v) * tf for v in times],
        "displacement": [float(v) * xf for v in disp],
        "force": [float(v) * ff for v in force],
    }
    return Table("curves", cols, expect)


@st.composite
def fragments_table(draw, unit_style):
    nparts = draw(st.integers(1, 3))
    labs = draw(labels(nparts))
    pu, pf = draw(st.sampled_from(unit_choice(LEN_UNITS, unit_style)))
    su, sf = draw(st.sampled_from(unit_choice(LEN_UNITS, unit_style)))
    ids, parent, frag = [], [], []
    for lab in labs:
        p = draw(number_in(1e-3 / pf, 0.05 / pf))
        psi = float(p) * pf
        for _ in range(draw(st.integers(2, 6))):
            ids.append(lab)
            parent.append(p)
            frag.append(draw(number_in(psi * 0.01 / sf, psi * 0.99 / sf)))
    cols = [
        Col(
            "id",
            *draw(
                st.sampled_from(
                    [("particle", "Particle"), ("parent", "Parent"), ("particle_id", "Specimen")]
                )
            ),
            ids,
        ),
        Col("parent_diameter", "parent_diameter", "Parent diameter", parent, pu),
        Col("fragment_size", "fragment_size", "Fragment size", frag, su),
    ]
    return Table("fragments", cols, {"labels": ids})


APERTURES_MM = [
    31.5,
    22.4,
    16,
    11.2,
    8,
    6.3,
    5.6,
    4.75,
    4,
    2.36,
    2,
    1.18,
    1,
    0.63,
    0.6,
    0.5,
    0.4,
    0.3,
    0.25,
    0.2,
    0.15,
    0.125,
    0.075,
    0.063,
]


def _partition(draw, parts, total):
    cuts = sorted(draw(st.lists(st.integers(0, total), min_size=parts - 1, max_size=parts - 1)))
    edges = [0] + cuts + [total]
    return [b - a for a, b in zip(edges, edges[1:], strict=False)]


@st.composite
def sieve_table(draw, shortfall=False):
    naps = draw(st.integers(2, 6))
    aps = sorted(
        draw(st.lists(st.sampled_from(APERTURES_MM), min_size=naps, max_size=naps, unique=True)),
        reverse=True,
    )
    header_style = (
        "interval" if shortfall else draw(st.sampled_from(["interval", "bare", "bare_mm"]))
    )
    with_pan = (not shortfall) and draw(st.booleans())
    heads, ap_m = [], []
    for i, a in enumerate(aps):
        if header_style == "interval":
            heads.append(f"s >{a:g} (mm)" if i == 0 else f"{a:g} < s < {aps[i - 1]:g} (mm)")
        elif header_style == "bare":
            heads.append(f"{a:g}")
        else:
            heads.append(f"{a:g} mm")
        ap_m.append(float(f"{a:g}") * 1e-3)
    if with_pan:
        heads.append("Pan")
        ap_m.append(0.0)
    ncls = len(heads)
    nlab = draw(st.integers(1, 4))
    labs = draw(labels(nlab))
    stage_mode = draw(st.sampled_from(["none", "one", "both"]))
    rows = []  # (label, stage, hundredths per class)
    for lab in labs:
        stages = {
            "none": [None],
            "one": [draw(st.sampled_from(["before", "after"]))],
            "both": ["before", "after"],
        }[stage_mode]
        for stg in stages:
            total = draw(st.integers(5000, 9990)) if shortfall else 10000
            rows.append([lab, stg, _partition(draw, ncls, total)])
    # a row that rises somewhere cannot be cumulative percent passing: make the reading unambiguous
    if all(all(a >= b for a, b in zip(r[2], r[2][1:], strict=False)) for r in rows):
        h = sorted(rows[0][2])
        if h[0] == h[-1]:
            h[0] -= 1
            h[-1] += 1
        rows[0][2] = h
    cols = [
        Col(
            "id",
            *draw(
                st.sampled_from([("test", "Test"), ("specimen", "Specimen"), ("sample", "Sample")])
            ),
            [r[0] for r in rows],
        )
    ]
    if stage_mode != "none":
        cols.append(
            Col("stage", "stage", draw(st.sampled_from(["stage", "Stage"])), [r[1] for r in rows])
        )
    recovered = (not shortfall) and draw(st.booleans())
    if recovered:
        cols.append(
            Col(
                "mass_recovered",
                "mass_recovered_g",
                "mass_recovered_g",
                [draw(number_in(10, 5000, 1, 2)) for _ in rows],
            )
        )
    class_cols = [
        Col("class", h, h, [fixed(r[2][j], 2) for r in rows]) for j, h in enumerate(heads)
    ]
    if header_style != "interval" and draw(st.booleans()):
        class_cols.reverse()
    cols.extend(class_cols)
    expect = {
        "rows": [(r[0], r[1] or "after", [h / 10000 for h in r[2]]) for r in rows],
        "apertures": ap_m,
        "stage_mode": stage_mode,
    }
    meta = []
    if shortfall and draw(st.booleans()):
        meta.append("# values: percent retained")
    return Table("sieve", cols, expect, meta)


@st.composite
def size_distribution_table(draw, unit_style):
    ntests = draw(st.integers(1, 3))
    labs = draw(labels(ntests))
    su, sf = draw(st.sampled_from(LEN_UNITS))
    size_form = draw(st.sampled_from(["suffix", "paren", "bracket", "circ"]))
    if su == "µm" and size_form in ("suffix", "circ"):
        su = "um"
    size_head = {
        "suffix": f"size_{su}",
        "paren": f"Size ({su})",
        "bracket": f"Size [{su}]",
        "circ": f"circular_diameter_{su}",
    }[size_form]
    cum_head = draw(
        st.sampled_from(
            ["cumulative_fraction", "cumulative_fraction (%)", "Undersize (%)", "Q3 [%]"]
        )
    )
    percent = "%" in cum_head
    stage_mode = draw(st.sampled_from(["none", "column"]))
    ids, stages, sizes, cums, exp_size, exp_cum = [], [], [], [], [], []
    sd = draw(st.integers(1, 3))
    lo = max(1, math.ceil(1e-7 / sf * 10**sd))
    hi = max(lo + 20, math.floor(0.05 / sf * 10**sd))
    for lab in labs:
        m = draw(st.integers(3, 10))
        ks = sorted(draw(st.lists(st.integers(lo, hi), min_size=m, max_size=m, unique=True)))
        cs = sorted(draw(st.lists(st.integers(0, 10000), min_size=m, max_size=m)))
        if percent or draw(st.booleans()):
            cs[-1] = 10000
        stg = draw(st.sampled_from(["before", "after"]))
        for k, c in zip(ks, cs, strict=False):
            ids.append(lab)
            stages.append(stg)
            sizes.append(fixed(k, sd))
            cums.append(fixed(c, 2) if percent else fixed(c, 4))
            exp_size.append(float(fixed(k, sd)) * sf)
            exp_cum.append(c / 10000)
    cols = [
        Col(
            "id",
            *draw(
                st.sampled_from([("test", "test"), ("sample", "Sample"), ("test", "Sample Name")])
            ),
            ids,
        )
    ]
    if stage_mode == "column":
        cols.append(Col("stage", "stage", "stage", stages))
    cols.append(Col("size", size_head, size_head, sizes))
    cols.append(Col("cumulative_fraction", cum_head, cum_head, cums))
    expect = {
        "labels": ids,
        "stages": stages if stage_mode == "column" else None,
        "size": exp_size,
        "cumulative_fraction": exp_cum,
    }
    return Table("size_distribution", cols, expect)


TABLES = {
    "crushing": crushing_table,
    "curves": curves_table,
    "fragments": fragments_table,
    "sieve": lambda unit_style: sieve_table(),
    "size_distribution": lambda unit_style: size_distribution_table(unit_style),
}


# -------------------------------------------------------------------------------------------------
# writing tables
# -------------------------------------------------------------------------------------------------


@dataclass
class Style:
    delimiter: str
    decimal: str
    unit_style: str
    quoting: int
    newline: str
    encoding: str
    preamble: str


PREAMBLES = {
    "none": [],
    "hash": [
        ["# operator: A. Lindqvist"],
        ["# instrument: servo-hydraulic press"],
        ["# material: marble"],
    ],
    "instrument": [
        ["Sample ID:", "B3-2"],
        ["Operator:", "M. Krüger"],
        ["Method:", "Rock_UCS.im"],
        [""],
    ],
    "text": [["Stable Micro Systems - Exponent Connect"], ["Project: peppercorn compression"], []],
}


@st.composite
def style(draw, delimiter=None, decimal=None, unit_style=None):
    d = delimiter or draw(st.sampled_from([",", ";", "\t"]))
    if decimal is None:
        decimal = "." if d == "," else draw(st.sampled_from([".", ","]))
    return Style(
        delimiter=d,
        decimal=decimal,
        unit_style=unit_style or draw(st.sampled_from(["suffix", "paren", "bracket", "row"])),
        quoting=draw(st.sampled_from([csv.QUOTE_MINIMAL, csv.QUOTE_ALL])),
        newline=draw(st.sampled_from(["\n", "\r\n"])),
        encoding=draw(st.sampled_from(["utf-8", "utf-8-sig"])),
        preamble=draw(st.sampled_from(list(PREAMBLES))),
    )


def header_of(col: Col, unit_style: str) -> str:
    if col.unit is None:
        return col.snake if unit_style == "suffix" else col.display
    if unit_style == "suffix":
        return f"{col.snake}_{col.unit}"
    if unit_style == "paren":
        return f"{col.display} ({col.unit})"
    if unit_style == "bracket":
        return f"{col.display} [{col.unit}]"
    return col.display


def render(table: Table, sty: Style, order=None):
    """The file's bytes and the 0-based index of its header line."""
    cols = [table.cols[i] for i in order] if order is not None else table.cols
    buf = io.StringIO()
    w = csv.writer(buf, delimiter=sty.delimiter, quoting=sty.quoting, lineterminator=sty.newline)
    n_pre = 0
    for line in table.meta_lines:
        buf.write(line + sty.newline)
        n_pre += 1
    for row in PREAMBLES[sty.preamble]:
        if row and row[0].startswith("#"):
            buf.write(row[0] + sty.newline)
        else:
            w.writerow(row)
        n_pre += 1
    units_row = sty.unit_style == "row" and any(c.unit for c in cols)
    heads = [header_of(c, sty.unit_style) for c in cols]
    if (
        sty.decimal == ","
    ):  # class headers carry numbers: a decimal-comma file writes them with a comma
        heads = [
            h.replace(".", ",") if c.quantity == "class" else h
            for c, h in zip(cols, heads, strict=False)
        ]
    w.writerow(heads)
    if units_row:
        w.writerow([f"({c.unit})" if c.unit else "" for c in cols])
    for i in range(len(cols[0].values)):
        cells = []
        for c in cols:
            v = c.values[i]
            if isinstance(v, Num) and sty.decimal == ",":
                v = v.replace(".", ",")
            cells.append(v)
        w.writerow(cells)
    return buf.getvalue().encode(sty.encoding), n_pre


def write(dirpath: Path, name: str, data: bytes) -> Path:
    p = dirpath / name
    p.write_bytes(data)
    return p


def close(a, b):
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-15)


def assert_values(actual, expected, what):
    actual = np.asarray(actual, dtype=float)
    assert actual.shape == (len(expected),), (
        f"{what}: shape {actual.shape}, expected {len(expected)} values"
    )
    for i, (a, b) in enumerate(zip(actual, expected, strict=False)):
        assert close(a, b), f"{what}[{i}]: read {a!r}, written {b!r} (SI)"


def assert_labels(actual, expected, what):
    got = [norm(x) for x in np.asarray(actual).tolist()]
    assert got == [norm(x) for x in expected], (
        f"{what}: read {got}, written {[norm(x) for x in expected]}"
    )


def check_report(report, kind, sty: Style | None, n_rows):
    assert report.get("kind") == kind, report.get("kind")
    if sty is not None:
        assert (
            report.get("delimiter") == {",": "comma", ";": "semicolon", "\t": "tab"}[sty.delimiter]
        )
        assert report.get("decimal") == {".": "point", ",": "comma"}[sty.decimal]
    if n_rows is not None:
        assert report.get("n_rows") == n_rows, (report.get("n_rows"), n_rows)
    assert isinstance(report.get("columns"), list)
    for c in report["columns"]:
        assert {"column", "role", "quantity"} <= set(c), c
    assert isinstance(report.get("notes"), list) and all(
        isinstance(s, str) for s in report["notes"]
    )


def check_crushing(ds, exp):
    assert_labels(ds["particle_id"].values, exp["labels"], "particle_id")
    assert ds["particle_id"].dims == ("test",)
    assert_values(ds["diameter"].values, exp["diameter"], "diameter")
    assert_values(ds["crushing_force"].values, exp["crushing_force"], "crushing_force")
    broken = np.asarray(ds["broken"].values).astype(int).tolist()
    if exp["broken"] is not None:
        assert broken == exp["broken"], (broken, exp["broken"])
    else:
        assert set(broken) <= {0, 1}


def check_curves(ds, exp):
    assert_labels(ds["particle_id"].values, exp["labels"], "particle_id")
    assert ds["time"].dims == ("sample",)
    for q in ("time", "displacement", "force"):
        assert_values(ds[q].values, exp[q], q)
    assert "diameter" in ds and np.all(np.isnan(np.asarray(ds["diameter"].values, dtype=float)))


def check_sieve(ds, exp):
    ap = np.asarray(ds["aperture"].values, dtype=float)
    want_ap = sorted(exp["apertures"], reverse=True)
    assert len(ap) == len(want_ap) and all(
        close(a, b) for a, b in zip(ap, want_ap, strict=False)
    ), (ap, want_ap)
    assert ap[-1] >= 0 and np.all(np.diff(ap) < 0)
    m = ds["mass_retained"]
    assert set(m.dims) == {"test", "stage", "aperture"}, m.dims
    tests = [norm(t) for t in np.asarray(ds["test"].values).tolist()]
    assert sorted(tests) == sorted({norm(r[0]) for r in exp["rows"]}), (tests, exp["rows"])
    stages = np.asarray(ds["stage"].values).tolist()
    assert sorted(stages) == sorted({r[1] for r in exp["rows"]}), stages
    unit_one = m.attrs.get("units") == "1"
    unrep = ds["mass_unreported"] if "mass_unreported" in ds else None
    for lab, stg, fracs in exp["rows"]:
        sel = dict(test=tests.index(norm(lab)), stage=stages.index(stg))
        row = np.asarray(m.isel(**sel).transpose("aperture").values, dtype=float)
        if unit_one:
            got = row
        else:
            total = np.nansum(row) + (float(unrep.isel(**sel)) if unrep is not None else 0.0)
            got = row / total
        by_ap = dict(zip(exp["apertures"], fracs, strict=False))
        for a, g in zip(ap, got, strict=False):
            w = by_ap[min(by_ap, key=lambda x: abs(x - a))]
            assert math.isclose(g, w, rel_tol=1e-9, abs_tol=1e-12), (
                f"{lab!r}/{stg} aperture {a}: fraction {g!r}, written {w!r} "
                f"(units {m.attrs.get('units')!r})"
            )


def check_size_distribution(ds, exp):
    assert ds["size"].dims == ("point",)
    assert_labels(ds["test_id"].values, exp["labels"], "test_id")
    if exp["stages"] is not None:
        assert np.asarray(ds["stage"].values).tolist() == exp["stages"]
    assert_values(ds["size"].values, exp["size"], "size")
    assert_values(
        ds["cumulative_fraction"].values, exp["cumulative_fraction"], "cumulative_fraction"
    )


CHECKS = {
    "crushing": check_crushing,
    "curves": check_curves,
    "sieve": check_sieve,
    "size_distribution": check_size_distribution,
}


# -------------------------------------------------------------------------------------------------
# 1. valid files are read to the written values
# -------------------------------------------------------------------------------------------------


@st.composite
def valid_case(draw, kind):
    sty = draw(style())
    if kind in ("sieve", "size_distribution") and sty.unit_style == "row":
        sty.unit_style = "suffix"
    table = draw(TABLES[kind](sty.unit_style))
    order = draw(st.permutations(range(len(table.cols))))
    return table, sty, order


@pytest.mark.parametrize("kind", ["crushing", "curves", "sieve", "size_distribution"])
@fuzz_settings(35)
@given(data=st.data())
def test_valid_files_read_to_written_values(kind, data, tmp_path_factory):
    table, sty, order = data.draw(valid_case(kind))
    raw, _ = render(table, sty, order)
    ext = ".tsv" if sty.delimiter == "\t" and data.draw(st.booleans()) else ".csv"
    path = write(tmp_path_factory.mktemp("valid"), f"{kind} file{ext}", raw)
    note(raw.decode(sty.encoding))
    report = {}
    with time_limit():
        ds = READERS[kind](path if data.draw(st.booleans()) else str(path), report=report)
    assert isinstance(ds, xr.Dataset)
    note(str(report))
    n_rows = len(table.cols[0].values)
    check_report(report, kind, sty, n_rows)
    CHECKS[kind](ds, table.expect)


@fuzz_settings(15)
@given(data=st.data())
def test_valid_crushing_workbook(data, tmp_path_factory):
    import openpyxl

    unit_style = data.draw(st.sampled_from(["suffix", "paren", "bracket", "row"]))
    table = data.draw(crushing_table(unit_style))
    order = data.draw(st.permutations(range(len(table.cols))))
    cols = [table.cols[i] for i in order]
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = data.draw(st.sampled_from(["Sheet1", "Results", "data"]))
    ws.append([header_of(c, unit_style) for c in cols])
    if unit_style == "row":
        ws.append([f"({c.unit})" if c.unit else None for c in cols])
    for i in range(len(cols[0].values)):
        ws.append(
            [float(c.values[i]) if isinstance(c.values[i], Num) else c.values[i] for c in cols]
        )
    path = tmp_path_factory.mktemp("xlsx") / "crushing.xlsx"
    wb.save(path)
    report = {}
    with time_limit():
        ds = read_crushing(path, report=report)
    check_report(report, "crushing", None, len(cols[0].values))
    assert report.get("delimiter") == "xlsx"
    check_crushing(ds, table.expect)


# -------------------------------------------------------------------------------------------------
# 2. the delimiter and decimal mark do not change what is read
# -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["crushing", "curves", "sieve", "size_distribution"])
@fuzz_settings(15)
@given(data=st.data())
def test_delimiter_and_decimal_mark_are_invariant(kind, data, tmp_path_factory):
    base = data.draw(style())
    if kind in ("sieve", "size_distribution") and base.unit_style == "row":
        base.unit_style = "suffix"
    table = data.draw(TABLES[kind](base.unit_style))
    order = data.draw(st.permutations(range(len(table.cols))))
    folder = tmp_path_factory.mktemp("invariant")
    tab_decimal = data.draw(st.sampled_from([".", ","]))
    results = []
    for i, (d, dec) in enumerate([(",", "."), (";", ","), ("\t", tab_decimal)]):
        sty = Style(
            d, dec, base.unit_style, base.quoting, base.newline, base.encoding, base.preamble
        )
        raw, _ = render(table, sty, order)
        path = write(folder, f"{kind}_{i}.csv", raw)
        report = {}
        with time_limit():
            ds = READERS[kind](path, report=report)
        check_report(report, kind, sty, None)
        results.append(ds)
    for other in results[1:]:
        xr.testing.assert_equal(results[0], other)
    CHECKS[kind](results[0], table.expect)


# -------------------------------------------------------------------------------------------------
# 3. corrupted files: a Dataset or a RecordingError naming the file, never another exception
# -------------------------------------------------------------------------------------------------

UNIT_RE = re.compile(r"(?<=[_(\[ ])(mm|um|µm|m|kN|mN|N|sec|s|ms|min|g|%)(?=[)\]]|$|\"|;|,|\t)")
GARBAGE = [
    "abc",
    "n/a",
    "--",
    "1.2.3",
    "1,2,3",
    "12e",
    "e5",
    "1e999",
    "-1e999",
    "nan",
    "inf",
    "-0",
    "0x1F",
    "١٢٣",
    "½",
    "∞",
    "#",
    '"',
    "'",
    " ",
    "12 mm",
    "1 234,5",
    "−3",
    "+-1",
    "1e-400",
    "999999999999999999999999",
    "-5",
    "0",
    "0,0,0",
    "TRUE",
    "(mm)",
    "Pan",
    "\\N",
    "NULL",
    "\x00",
    "\ufeff",
    "é",
]
UNIT_GARBAGE = ["furlong", "parsec", "kgf", "", "??", "mm/mm", "%%", "N m", "1/0", "lbf", "K", "°C"]


def _lines(text):
    return text.split("\n")


def mutate(data, raw: bytes, delim: str, header_idx: int, mutation: str) -> bytes:
    text = raw.decode("utf-8", errors="surrogateescape")
    lines = _lines(text)

    def pick_line(first=0):
        return data.draw(st.integers(min(first, len(lines) - 1), len(lines) - 1))

    def pick_pos(n):
        return data.draw(st.integers(0, max(0, n)))

    if mutation == "delete_bytes":
        a = pick_pos(len(raw))
        return raw[:a] + raw[a + data.draw(st.integers(1, 40)) :]
    if mutation == "duplicate_bytes":
        a = pick_pos(len(raw))
        b = a + data.draw(st.integers(1, 80))
        return raw[:b] + raw[a:b] + raw[b:]
    if mutation == "insert_bytes":
        a = pick_pos(len(raw))
        return raw[:a] + data.draw(st.binary(min_size=1, max_size=12)) + raw[a:]
    if mutation == "truncate":
        return raw[: pick_pos(len(raw))]
    if mutation == "swap_lines":
        i, j = pick_line(), pick_line()
        lines[i], lines[j] = lines[j], lines[i]
    elif mutation == "duplicate_line":
        i = pick_line()
        lines.insert(pick_line(), lines[i])
    elif mutation == "delete_line":
        if len(lines) > 1:
            del lines[pick_line()]
    elif mutation == "garbage_cell":
        i = pick_line(header_idx + 1)
        cells = lines[i].split(delim)
        j = data.draw(st.integers(0, len(cells) - 1))
        g = data.draw(st.sampled_from(GARBAGE) | st.text(max_size=6))
        cells[j] = g.replace("\n", "") if data.draw(st.booleans()) else g
        lines[i] = delim.join(cells)
    elif mutation == "insert_quote":
        i = pick_line()
        p = pick_pos(len(lines[i]))
        lines[i] = (
            lines[i][:p] + data.draw(st.sampled_from(['"', "'", '""', '"' + delim])) + lines[i][p:]
        )
    elif mutation == "add_field":
        i = pick_line()
        lines[i] = (
            lines[i].rstrip("\r")
            + delim
            + data.draw(st.sampled_from(["1", "x", "", "2,5", "9.9"]))
            + ("\r" if lines[i].endswith("\r") else "")
        )
    elif mutation == "blank_cell":
        i = pick_line(header_idx)
        cells = lines[i].split(delim)
        j = data.draw(st.integers(0, len(cells) - 1))
        cells[j] = data.draw(
            st.sampled_from(["", '""', " ", "\r" if cells[j].endswith("\r") else ""])
        )
        lines[i] = delim.join(cells)
    elif mutation == "blank_column":
        cells = lines[min(header_idx, len(lines) - 1)].split(delim)
        j = data.draw(st.integers(0, len(cells) - 1))
        for i in range(header_idx + 1, len(lines)):
            c = lines[i].split(delim)
            if j < len(c):
                c[j] = "\r" if c[j].endswith("\r") else ""
                lines[i] = delim.join(c)
    elif mutation == "garbage_unit":
        hits = []
        for i in range(min(header_idx, len(lines) - 1), min(header_idx + 2, len(lines))):
            hits.extend((i, m) for m in UNIT_RE.finditer(lines[i]))
        if hits:
            i, m = data.draw(st.sampled_from(hits))
            lines[i] = (
                lines[i][: m.start()]
                + data.draw(st.sampled_from(UNIT_GARBAGE))
                + lines[i][m.end() :]
            )
    elif mutation == "duplicate_column":
        hdr = lines[min(header_idx, len(lines) - 1)].rstrip("\r").split(delim)
        j = data.draw(st.integers(0, len(hdr) - 1))
        rename = data.draw(st.sampled_from([None, "kN", "um", "min"]))
        for i in range(header_idx, len(lines)):
            cr = lines[i].endswith("\r")
            c = lines[i].rstrip("\r").split(delim)
            if j < len(c):
                extra = c[j]
                if i == header_idx and rename:
                    extra = UNIT_RE.sub(rename, extra, count=1)
                c.append(extra)
                lines[i] = delim.join(c) + ("\r" if cr else "")
    elif mutation == "negate_number":
        i = pick_line(header_idx + 1)
        lines[i] = re.sub(r"(?<![\w.,])(\d)", r"-\1", lines[i], count=data.draw(st.integers(1, 3)))
    elif mutation == "huge_number":
        i = pick_line(header_idx + 1)
        lines[i] = re.sub(
            r"\d+([.,]\d+)?",
            data.draw(st.sampled_from(["1e308", "9" * 400, "0", "1e-320"])),
            lines[i],
            count=1,
        )
    elif mutation == "reencode":
        enc = data.draw(st.sampled_from(["latin-1", "utf-16", "cp1252", "utf-16-le"]))
        return text.encode(enc, errors="replace")
    elif mutation == "cr_only":
        return raw.replace(b"\r\n", b"\n").replace(b"\n", b"\r")
    elif mutation == "nul":
        a = pick_pos(len(raw))
        return raw[:a] + b"\x00" * data.draw(st.integers(1, 4)) + raw[a:]
    return "\n".join(lines).encode("utf-8", errors="surrogateescape")


MUTATIONS = [
    "delete_bytes",
    "duplicate_bytes",
    "insert_bytes",
    "truncate",
    "swap_lines",
    "duplicate_line",
    "delete_line",
    "garbage_cell",
    "insert_quote",
    "add_field",
    "blank_cell",
    "blank_column",
    "garbage_unit",
    "duplicate_column",
    "negate_number",
    "huge_number",
    "reencode",
    "cr_only",
    "nul",
]


@pytest.mark.parametrize("kind", ["crushing", "curves", "fragments", "sieve", "size_distribution"])
@fuzz_settings(100)
@given(data=st.data())
def test_corrupted_files_fail_cleanly(kind, data, tmp_path_factory):
    sty = data.draw(style())
    if kind in ("sieve", "size_distribution") and sty.unit_style == "row":
        sty.unit_style = "suffix"
    table = data.draw(TABLES[kind](sty.unit_style))
    order = data.draw(st.permutations(range(len(table.cols))))
    raw, header_idx = render(table, sty, order)
    for m in data.draw(
        st.lists(st.sampled_from(MUTATIONS), min_size=1, max_size=3), label="mutations"
    ):
        raw = mutate(data, raw, sty.delimiter, header_idx, m)
    note(repr(raw))
    path = write(tmp_path_factory.mktemp("corrupt"), f"{kind}.csv", raw)
    report = {}
    call_reader(READERS[kind], path, report=report)
    other = data.draw(st.sampled_from(sorted(READERS)), label="other reader")
    call_reader(READERS[other], str(path))


# -------------------------------------------------------------------------------------------------
# 4. folders of random files and a random recording.toml
# -------------------------------------------------------------------------------------------------

_ILLEGAL_XML = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")
KNOWN_HEADERS = [
    "particle",
    "diameter_mm",
    "crushing_force_N",
    "broken",
    "time_s",
    "displacement_mm",
    "force_N",
    "parent_diameter_mm",
    "fragment_size_mm",
    "test",
    "stage",
    "aperture_mm",
    "mass_g",
    "size_um",
    "cumulative_fraction",
    "s >16 (mm)",
    "6.3 < s < 16 (mm)",
    "Pan",
    "4.75",
    "Force (N)",
    "Time (sec)",
    "Distance [mm]",
    "Specimen",
    "Peak Force (kN)",
    "Failed",
]

cell_value = st.one_of(
    st.none(),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
    st.text(max_size=15).map(lambda s: _ILLEGAL_XML.sub("", s)),
    st.sampled_from(KNOWN_HEADERS),
    st.booleans(),
    st.datetimes(min_value=_dt.datetime(1901, 1, 1), max_value=_dt.datetime(2099, 12, 31)),
    st.dates(min_value=_dt.date(1901, 1, 1), max_value=_dt.date(2099, 12, 31)),
    st.sampled_from(
        ["(mm)", "(N)", "(s)", "before", "after", "Y", "N", "12,5", "1e3", "#", "# key: value"]
    ),
)


@st.composite
def workbook_bytes(draw):
    import openpyxl

    wb = openpyxl.Workbook()
    for s in range(draw(st.integers(1, 2))):
        ws = wb.active if s == 0 else wb.create_sheet()
        ncols = draw(st.integers(0, 6))
        if ncols and draw(st.booleans()):
            ws.append(
                draw(st.lists(st.sampled_from(KNOWN_HEADERS), min_size=ncols, max_size=ncols))
            )
        for _ in range(draw(st.integers(0, 8))):
            ws.append(draw(st.lists(cell_value, min_size=0, max_size=ncols)))
    buf = io.BytesIO()
    wb.save(buf)
    return buf.getvalue()


TOML_VALUES = st.sampled_from(
    [
        '"x"',
        '""',
        "1",
        "-3",
        "2.5",
        "nan",
        "inf",
        "true",
        "false",
        "[1, 2]",
        '["a", 3]',
        "1979-05-27",
        "1979-05-27T07:32:00Z",
        "{a = 1}",
        '"""\nmulti\n"""',
        "'lit'",
        '"crushing"',
        '"sieve"',
        '"before"',
        '"after"',
        '"volume"',
        '"number"',
    ]
)
TOML_KEYS = st.sampled_from(
    [
        "kind",
        "stage",
        "basis",
        "values",
        "notes",
        "operator",
        "delimiter",
        "decimal",
        "sheet",
        "header_line",
        "skip",
        "units",
        "material",
        "apparatus",
        "x",
    ]
)
KINDS = [
    "crushing",
    "curves",
    "fragments",
    "sieve",
    "bed_curve",
    "size_distribution",
    "ignore",
    "setup",
    "nonsense",
    "",
]


@st.composite
def recording_toml(draw, names):
    if draw(st.integers(0, 3)) == 0:
        return draw(st.text(max_size=120))
    out = []
    for _ in range(draw(st.integers(0, 3))):
        out.append(f"{draw(TOML_KEYS)} = {draw(TOML_VALUES)}")
    if draw(st.booleans()):
        out.append("[columns]")
        for _ in range(draw(st.integers(0, 3))):
            key = draw(st.sampled_from(KNOWN_HEADERS + ["Fmax", "x"]))
            val = draw(
                st.sampled_from(
                    [
                        '"crushing_force_N"',
                        '"displacement_mm"',
                        '"diameter_um"',
                        '"furlong"',
                        "3",
                        '""',
                    ]
                )
            )
            out.append(f'"{key}" = {val}')
    for name in (
        draw(st.lists(st.sampled_from(names + ["missing.csv"]), max_size=3)) if names else []
    ):
        out.append(f'[file."{name}"]')
        if draw(st.booleans()):
            out.append(f'kind = "{draw(st.sampled_from(KINDS))}"')
        for _ in range(draw(st.integers(0, 2))):
            out.append(f"{draw(TOML_KEYS)} = {draw(TOML_VALUES)}")
    text = "\n".join(out) + "\n"
    if draw(st.integers(0, 4)) == 0 and text:  # sometimes broken TOML
        p = draw(st.integers(0, len(text) - 1))
        text = (
            text[:p] + draw(st.sampled_from(["[", "=", '"', "]]", "\n= 1\n", ""])) + text[p + 1 :]
        )
    return text


@st.composite
def folder_file(draw, i):
    what = draw(st.sampled_from(["bytes", "text", "xlsx", "valid", "corrupt"]))
    if what == "bytes":
        ext = draw(st.sampled_from([".csv", ".tsv", ".txt", ".xlsx", ".dat"]))
        return f"f{i}{ext}", draw(st.binary(max_size=300))
    if what == "text":
        ext = draw(st.sampled_from([".csv", ".tsv", ".txt"]))
        t = draw(
            st.text(max_size=300)
            | st.lists(
                st.lists(
                    st.sampled_from(KNOWN_HEADERS + ["1", "2,5", "3.7", "x", "", "before"]),
                    max_size=5,
                ).map(lambda r: draw(st.sampled_from([",", ";", "\t"])).join(r)),
                max_size=8,
            ).map("\n".join)
        )
        return f"f{i}{ext}", t.encode("utf-8", errors="replace")
    if what == "xlsx":
        return f"f{i} book.xlsx", draw(workbook_bytes())
    kind = draw(st.sampled_from(["crushing", "curves", "fragments", "sieve", "size_distribution"]))
    sty = draw(style())
    if kind in ("sieve", "size_distribution") and sty.unit_style == "row":
        sty.unit_style = "suffix"
    table = draw(TABLES[kind](sty.unit_style))
    raw, header_idx = render(table, sty)
    if what == "corrupt":
        raw = mutate(
            draw_proxy(draw), raw, sty.delimiter, header_idx, draw(st.sampled_from(MUTATIONS))
        )
    return f"f{i} {kind}.csv", raw


class draw_proxy:  # lets mutate() use a composite's draw like st.data()
    def __init__(self, draw):
        self.draw = draw


@fuzz_settings(100)
@given(data=st.data())
def test_random_folders(data, tmp_path_factory):
    folder = tmp_path_factory.mktemp("folder")
    files = [
        data.draw(folder_file(i), label=f"file {i}") for i in range(data.draw(st.integers(0, 4)))
    ]
    written = []
    for name, raw in files:
        written.append(write(folder, name, raw))
    if data.draw(st.integers(0, 4)) > 0:
        toml = data.draw(recording_toml([n for n, _ in files]), label="recording.toml")
        written.append(write(folder, "recording.toml", toml.encode("utf-8", errors="replace")))
    arg = folder if data.draw(st.booleans()) else str(folder)
    try:
        with time_limit(30):
            result = read_recording_folder(arg)
    except RecordingError as e:
        note(f"RecordingError: {e}")
        check_error(e, written, folder=folder)
        return
    assert isinstance(result, dict)
    assert set(result) <= FOLDER_KEYS | {"setup", "report"}, set(result)
    for k in FOLDER_KEYS & set(result):
        assert isinstance(result[k], xr.Dataset), (k, type(result[k]))
    assert isinstance(result.get("setup"), dict)
    rep = result["report"]
    assert isinstance(rep, dict) and isinstance(rep.get("files"), list)
    for entry in rep["files"]:
        assert "file" in entry and "used" in entry, entry
    with time_limit():
        text = format_report(rep)
    assert isinstance(text, str)


@fuzz_settings(40)
@given(data=st.data())
def test_random_files_each_reader(data, tmp_path_factory):
    folder = tmp_path_factory.mktemp("random")
    what = data.draw(st.sampled_from(["bytes", "text", "xlsx"]))
    if what == "bytes":
        name, raw = "r.csv", data.draw(st.binary(max_size=400))
    elif what == "text":
        name, raw = "r.txt", data.draw(st.text(max_size=400)).encode("utf-8", errors="replace")
    else:
        name, raw = "r.xlsx", data.draw(workbook_bytes())
    path = write(folder, name, raw)
    for kind in data.draw(
        st.lists(st.sampled_from(sorted(READERS)), min_size=1, max_size=3, unique=True)
    ):
        report = {}
        call_reader(READERS[kind], path, report=report)


# -------------------------------------------------------------------------------------------------
# 5. a percent-retained table that sums to less than 100 % keeps its fractions
# -------------------------------------------------------------------------------------------------


@fuzz_settings(30)
@given(data=st.data())
def test_percent_shortfall_is_not_rescaled(data, tmp_path_factory):
    sty = data.draw(style(unit_style="suffix"))
    table = data.draw(sieve_table(shortfall=True))
    order = data.draw(st.permutations(range(len(table.cols))))
    raw, _ = render(table, sty, order)
    note(raw.decode(sty.encoding))
    path = write(tmp_path_factory.mktemp("shortfall"), "product_sieving.csv", raw)
    report = {}
    with time_limit():
        ds = read_sieve(path, report=report)
    check_report(report, "sieve", sty, len(table.cols[0].values))
    check_sieve(ds, table.expect)
    if "mass_unreported" in ds and ds["mass_retained"].attrs.get("units") == "1":
        tests = [norm(t) for t in np.asarray(ds["test"].values).tolist()]
        stages = np.asarray(ds["stage"].values).tolist()
        for lab, stg, fracs in table.expect["rows"]:
            u = float(
                ds["mass_unreported"].isel(test=tests.index(norm(lab)), stage=stages.index(stg))
            )
            assert math.isclose(u, 1 - sum(fracs), rel_tol=1e-9, abs_tol=1e-12), (
                lab,
                stg,
                u,
                1 - sum(fracs),
            )
