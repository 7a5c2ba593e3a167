r"""Independent generator of synthetic laboratory recordings for blind diagnosis tests.

Written from the written "blind world" specification only; it uses numpy, scipy,
openpyxl and the standard library and does not import the project package.

Usage
-----
``python studies/blind_world/generate.py OUT --seed S [--null N0] [--single N1] [--double N2]``

writes ``OUT/case_000 ...`` in a shuffled order.  Each case folder holds
``recordings/`` (everything a diagnosis may read) and ``truth.json`` beside it.
Defaults: 40 null cases, 2 cases per single effect (11 effects -> 22), 12
two-effect cases.  All randomness comes from one ``numpy.random.Generator``
seeded with ``S``; a per-case generator is spawned from it, so a seed fully
determines the output.

The world
---------
One material per case, either seeds/granules (``a`` ~ U(20, 150) N, median
diameter ~ U(3, 5) mm) or rock cylinders (``a`` ~ U(5e4, 4e5) N, median
diameter 40 mm); shape ``b`` ~ U(2.5, 8).

1. Crushing tests (60-150).  Diameter :math:`d \sim \mathrm{LogNormal}(\ln d_{med}, 0.02)`.
   Strength from the log-logistic law

   .. math:: P(F) = \frac{1}{1 + (F/a_i)^{-b_i}}, \qquad F = a_i \left(\frac{u}{1-u}\right)^{1/b_i},\ u \sim U(0,1)

   with :math:`a_i = a`, :math:`b_i = b` unless an effect says otherwise.
   A fraction ~U(0, 0.10) of tests is stopped at :math:`F_{stop} = v F`,
   :math:`v \sim U(0.2, 0.95)` (recorded force :math:`F_{stop}`, broken = 0).
   Load-cell limit :math:`L = \lambda a`, :math:`\lambda \sim U(2, 3)`: tests with
   :math:`F > L` are recorded at :math:`L` with broken = 0.
   :math:`d_{ref}` is the median of the written crushing diameters.
2. Fragments (8-15 broken parents).  Cumulative breakage function (mass fraction finer
   than x) :math:`B(x) = (x/x_{max})^c`, :math:`x_{max} = r d_p`, c ~ U(1.5, 6), r ~ U(0.5, 0.8).
   Tiling: draw :math:`x = x_{max} u^{1/c}` and add its volume :math:`\pi x^3/6`
   until the parent volume :math:`\pi d_p^3/6` is used (the last fragment is shrunk to the
   remaining volume).  Fragments with :math:`x <` detection size (U(0.1, 0.3) mm) are
   dropped; the written Feret diameter is :math:`x \cdot \mathrm{LogNormal}(0, 0.05)`.
3. Force-displacement curves (6-12 broken crushing particles, same labels; the peak is
   the particle's recorded crushing force).  Two steel platens, Hertz at each contact:

   .. math:: F = \tfrac43 E^* \sqrt{R}\, \delta_c^{3/2},\quad R = d/2,\quad \delta_c = \delta/2,
             \quad \frac{1}{E^*} = \frac{1-\nu^2}{E} + \frac{1-0.3^2}{200\,\mathrm{GPa}}

   E ~ U(0.3, 3) GPa, nu = 0.25; 50-200 evenly spaced samples from contact to the break,
   3-15 samples before contact (force ~ 0), 2-8 samples after the break at
   U(0.02, 0.15) of the peak; Gaussian noise sd = 0.5 % of the peak on every sample;
   travel = gap + delta, time = travel / speed, speed ~ LogUniform(0.01, 1) mm/s.
4. Bed tests (3-6 beds, sometimes 2-3 layers each).  Sieve series: 6-9 consecutive
   apertures of the ISO 565 sqrt(2) series plus the pan; class j has bounds
   [A_j, A_{j-1}] and representative size :math:`d_j = \sqrt{A_j A_{j-1}}`; the top
   sieve retains nothing.  The feed occupies the top 1-3 classes (Dirichlet).  Each
   before-sample is Dirichlet(conc * feed).  Single-break selection

   .. math:: S_j = \frac{1}{1 + \left(\sigma_{eff} d_j^2 / (a\, d_{ref}^2)\right)^{-b_{bed}}},\qquad b_{bed} = b \cdot U(0.9, 1.1)

   Per bed :math:`\sigma_{eff}` is log-uniform between the values that break 10 % and
   40 % of the nominal feed.  The written bed stress is :math:`\sigma = \sigma_{eff}/\kappa`
   (MPa; :math:`\kappa` [N/MPa] hidden, chosen so the median written stress is 3-30 MPa),
   or the equivalent die load :math:`\sigma \pi D^2/4`.  Broken mass of class i goes to
   class j by :math:`B_i(A_{j-1}) - B_i(A_j)` with :math:`B_i(x) = \min(1, (x/(r d_i))^c)`,
   to the pan by :math:`B_i(A_{min})`.  After-fractions get Dirichlet noise with
   concentration U(200, 1000).  Sample mass U(100, 2000) g (per sample x U(0.9, 1.1)).

Effects (identifiers as in truth.json)
--------------------------------------
``size_effect``
    :math:`a_i = a (d_i/d_{ref})^k`, k in [-2.5, -0.8] U [0.8, 2.5]; diameter log-sd 0.15.
``fatigue``
    A preload column (N or kN like the force) and optionally a cycles column; half the tests
    are preloaded at P = U(0.3, 0.6) a for n = 1-50 cycles (n per test if the cycles column
    is written, else one n for the case): :math:`F \leftarrow F \exp(-\beta n P / a)`,
    beta ~ U(0.03, 0.1).
``non_breaking_fraction``
    A fraction phi ~ U(0.1, 0.3) of tests never breaks: recorded at L with broken = 0.
``bimodal_breakage``
    Fragments from :math:`B = (1-w) x'^c + w x'^{c_f}`, :math:`x' = x/x_{max}`,
    w ~ U(0.15, 0.35), c_f ~ U(0.5, 1.2); each fragment drawn from the mixture
    (with probability w, :math:`x = x_{max} u^{1/c_f}`).
``elastoplastic_contact``
    Hertz mean pressure :math:`p = F/(\pi a_c^2) = 4E^*\sqrt{\delta_c}/(3\pi\sqrt{R})`,
    :math:`a_c = \sqrt{R \delta_c}`.  Yield at p_y ~ U(20, 100) MPa,
    :math:`\delta_{c,y} = R (3\pi p_y/(4E^*))^2`; beyond it
    :math:`F = F_y + 0.3\, k_y (\delta_c - \delta_{c,y})` with :math:`k_y = 2E^*\sqrt{R\delta_{c,y}}`.
    (E and p_y are redrawn until the yield force is below 0.4 x the smallest curve peak.)
``secondary_breakage``
    A fraction s ~ U(0.3, 0.8) of the fresh fragments of every (non-pan) class j breaks
    once more by :math:`B_j` (relative to the class's own :math:`d_j`).
``wall_friction``
    Beds sieved by layer (column ``layer`` 1..n from the top, or mid depth in mm);
    :math:`\sigma_{eff,l} = \sigma_{eff} \exp(-4 \mu K z_l / D)`, :math:`z_l = (l - 1/2) H / n`,
    muK ~ U(0.2, 0.5), D die diameter, H bed height.
``fines_truncation``
    Mass finer than :math:`d_{cut} = U(1.1, 1.4) A_{min}` is missing from the after-sample
    (pan and the lower part of the finest class; computed with d_cut as an extra internal
    boundary, then merged back).
``covariate_strength_scale``
    :math:`a_i = a f(x_i)` on a crushing covariate x.
``covariate_strength_shape``
    :math:`b_i = b f(x_i)` on a crushing covariate x.
``covariate_bed_stress``
    :math:`\sigma_{eff,i} = \sigma_{eff,i} f(x_i)` on a per-bed covariate (5-6 beds).

Forms of f, with x the value as written and :math:`x_{ref}` its sample median:
``power`` :math:`(x/x_{ref})^k` (x > 0); ``power_log`` :math:`1 + k \log_{10}(x/x_{ref})`
(x > 0 spanning >= 2 decades, min f > 0.2); ``exponential`` :math:`\exp(k (x - x_{ref}))`.
k is set so that :math:`\max(f_{05}, f_{95})/\min(f_{05}, f_{95})` (sample 5 and 95 %
points of x) equals a drawn span: 1.5-3 (scale), 1.8-3 (shape), 1.5-4 (bed stress).

Nuisance covariates: 0-3 per case in the crushing and/or sieve tables, drawn from a
lab vocabulary and made-up names, with no effect.  Two-effect cases never put two
effects on the same covariate.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import io
import json
import math
import os
import re
import shutil
import sys
import time
import zipfile

import numpy as np
import openpyxl
from scipy.optimize import brentq

CATALOGUE = [
    "size_effect",
    "fatigue",
    "non_breaking_fraction",
    "bimodal_breakage",
    "elastoplastic_contact",
    "secondary_breakage",
    "wall_friction",
    "fines_truncation",
]
UNLISTED = ["covariate_strength_scale", "covariate_strength_shape", "covariate_bed_stress"]
EFFECTS = CATALOGUE + UNLISTED
RECORDING = {
    "size_effect": "crushing",
    "fatigue": "crushing",
    "non_breaking_fraction": "crushing",
    "bimodal_breakage": "fragments",
    "elastoplastic_contact": "curves",
    "secondary_breakage": "sieve",
    "wall_friction": "sieve",
    "fines_truncation": "sieve",
    "covariate_strength_scale": "crushing",
    "covariate_strength_shape": "crushing",
    "covariate_bed_stress": "sieve",
}
ISO_SQRT2 = [
    0.045,
    0.063,
    0.09,
    0.125,
    0.18,
    0.25,
    0.355,
    0.5,
    0.71,
    1.0,
    1.4,
    2.0,
    2.8,
    4.0,
    5.6,
    8.0,
    11.2,
    16.0,
    22.4,
    31.5,
    45.0,
    63.0,
]
SEEDS = [
    "black pepper",
    "coriander seed",
    "mustard seed",
    "alumina granules",
    "zeolite beads",
    "urea prills",
    "catalyst pellets",
    "glass-ceramic beads",
    "soy beans (dried)",
]
ROCKS = [
    "Malsburg granite",
    "Maggia gneiss",
    "Lausitz greywacke",
    "Carrara marble",
    "Seeberger sandstone",
    "Eifel basalt",
]
UNIT_SUFFIX = {
    "1/s": "1_s",
    "mm/s": "mm_s",
    "%": "pct",
    "°C": "C",
    "K": "K",
    "days": "days",
    "h": "h",
    "N": "N",
    "kN": "kN",
    "mm": "mm",
    "g": "g",
    "MPa": "MPa",
    "s": "s",
    "kPa": "kPa",
    "cycles": "",
}

# covariate vocabulary: snake name, title name, unit, distribution
VOCAB = [
    ("strain_rate", "Strain Rate", "1/s", "loguniform"),
    ("loading_rate", "Loading rate", "mm/s", "loguniform"),
    ("crosshead_speed", "Crosshead speed", "mm/s", "loguniform"),
    ("moisture", "Moisture", "%", "moisture"),
    ("water_content", "Water content", "%", "moisture"),
    ("temp", "Temperature", "K", "tempK"),
    ("temperature", "Temperature", "°C", "tempC"),
    ("humidity", "Humidity", "%", "humidity"),
    ("batch_age", "Batch age", "days", "uniform_pos"),
    ("storage_time", "Storage time", "h", "uniform_pos"),
    ("kiln_position", "Kiln position", "", "uniform_pos"),
    ("conditioning_pressure", "Conditioning pressure", "kPa", "uniform_pos"),
]
SYLL = ["ze", "ta", "ko", "rix", "lu", "men", "qua", "vor", "phi", "ni", "gal", "sto", "bex", "um"]


# ----------------------------------------------------------------------------------------
# small helpers
def fmt_num(v, spec):
    """Format a number by spec: ('f', n) fixed decimals, ('g', n) significant digits."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    kind, n = spec
    if kind == "f":
        return f"{v:.{n}f}"
    if kind == "g":
        return f"{v:.{n}g}"
    if kind == "i":
        return str(int(round(v)))
    return str(v)


def rnd(values, spec):
    """Round values exactly as they will be written."""
    return np.array([float(fmt_num(float(v), spec)) for v in np.atleast_1d(values)])


def force_spec(values):
    med = float(np.median(np.abs(values)))
    dec = max(0, 4 - int(math.floor(math.log10(max(med, 1e-12)))))
    return ("f", min(dec, 6))


def made_up_name(rng):
    n = int(rng.integers(2, 4))
    s = "".join(rng.choice(SYLL) for _ in range(n))
    if rng.random() < 0.4:
        s += str(int(rng.integers(1, 10)))
    return s


class Col:
    """One column: snake and title base names, unit, values, number format."""

    def __init__(self, snake, title, unit, values, spec=("s", 0), role=None):
        self.snake, self.title, self.unit = snake, title, unit
        self.values, self.spec, self.role = list(values), spec, role
        self.header = None
        self.unit_cell = ""


class Table:
    def __init__(self, kind, name, cols, preamble=None, sheet=None):
        self.kind, self.name, self.cols = kind, name, cols
        self.preamble = preamble or []
        self.sheet = sheet


def make_headers(table, conv, rng):
    style = conv["unit_style"]
    br = conv["bracket"]
    for c in table.cols:
        u = c.unit
        if style == "suffix":
            suf = UNIT_SUFFIX.get(u, u.replace("/", "_")) if u else ""
            c.header = c.snake + ("_" + suf if suf else "")
        elif style == "bracket":
            ud = u
            if u == "1/s" and rng.random() < 0.5:
                ud = "/s"
            c.header = c.title + (f" {br[0]}{ud}{br[1]}" if u else "")
        else:  # units row
            c.header = c.title if conv["case_style"] == "title" else c.snake
            c.unit_cell = f"({u})" if (u and conv["row_paren"]) else (u or "")
    names = [c.header for c in table.cols]
    assert len(set(names)) == len(names), names


def cell_text(v, spec, decimal):
    if isinstance(v, str):
        return v
    s = fmt_num(v, spec)
    if decimal == ",":
        s = s.replace(".", ",")
    return s


def write_csv(path, table, conv):
    d, dec = conv["delimiter"], conv["decimal"]
    buf = io.StringIO()
    w = csv.writer(
        buf,
        delimiter=d,
        lineterminator="\n",
        quoting=csv.QUOTE_ALL if conv.get("quote_all") else csv.QUOTE_MINIMAL,
    )
    for line in table.preamble:
        if isinstance(line, str):
            buf.write(line + "\n")
        else:
            w.writerow(line)
    w.writerow([c.header for c in table.cols])
    if conv["unit_style"] == "row":
        w.writerow([c.unit_cell for c in table.cols])
    n = len(table.cols[0].values)
    for i in range(n):
        w.writerow([cell_text(c.values[i], c.spec, dec) for c in table.cols])
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(buf.getvalue())


def write_xlsx(path, tables, conv):
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    for t in tables:
        ws = wb.create_sheet(t.sheet)
        ws.append([c.header for c in t.cols])
        if conv["unit_style"] == "row":
            ws.append([c.unit_cell for c in t.cols])
        for i in range(len(t.cols[0].values)):
            row = []
            for c in t.cols:
                v = c.values[i]
                if isinstance(v, str):
                    row.append(v)
                elif c.spec[0] == "i":
                    row.append(int(round(v)))
                else:
                    row.append(float(fmt_num(v, c.spec)))
            ws.append(row)
    fixed = datetime.datetime(2024, 1, 1)
    wb.properties.created = fixed
    wb.properties.modified = fixed
    buf = io.BytesIO()
    wb.save(buf)
    # re-pack with fixed zip timestamps so a seed gives byte-identical workbooks
    with (
        zipfile.ZipFile(io.BytesIO(buf.getvalue())) as zin,
        zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout,
    ):
        for item in zin.infolist():
            zi = zipfile.ZipInfo(item.filename, date_time=(2024, 1, 1, 0, 0, 0))
            zi.compress_type = zipfile.ZIP_DEFLATED
            data = zin.read(item.filename)
            if item.filename == "docProps/core.xml":
                data = re.sub(
                    rb"(<dcterms:modified[^>]*>)[^<]*", rb"\g<1>2024-01-01T00:00:00Z", data
                )
            zout.writestr(zi, data)


def toml_str(s):
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'


# ----------------------------------------------------------------------------------------
# covariates
def new_covariate(rng, n, used, allow_vocab=True):
    """Draw one covariate (name, unit, values) for n rows; names distinct from ``used``."""
    for _ in range(50):
        if allow_vocab and rng.random() < 0.65:
            snake, title, unit, dist = VOCAB[int(rng.integers(len(VOCAB)))]
        else:
            nm = made_up_name(rng)
            snake, title, unit, dist = nm, nm, "", "arbitrary"
        if snake not in used and title not in used:
            break
    info = {"distribution": dist}
    if dist == "loguniform":
        dec = rng.uniform(2, 6)
        lo = 10 ** rng.uniform(-5, 0)
        x = lo * 10 ** (dec * rng.random(n))
        spec = ("g", 3)
        info.update(low=lo, decades=dec)
    elif dist == "moisture":
        lo = rng.uniform(0.5, 5)
        hi = rng.uniform(max(lo + 4, 8), 15)
        x, spec = rng.uniform(lo, hi, n), ("f", 2)
        info.update(low=lo, high=hi)
    elif dist in ("tempK", "tempC"):
        lo = rng.uniform(250, 290)
        hi = rng.uniform(lo + 30, 350)
        x, spec = rng.uniform(lo, hi, n), ("f", 1)
        if dist == "tempC":
            x = x - 273.15
        info.update(low_K=lo, high_K=hi)
    elif dist == "humidity":
        lo, hi = rng.uniform(15, 40), rng.uniform(60, 95)
        x, spec = rng.uniform(lo, hi, n), ("f", 1)
        info.update(low=lo, high=hi)
    elif dist == "uniform_pos":
        lo = rng.uniform(1, 20)
        hi = lo * rng.uniform(3, 20)
        x, spec = rng.uniform(lo, hi, n), ("f", 2)
        info.update(low=lo, high=hi)
    else:
        lo = rng.uniform(-20, 20) if rng.random() < 0.4 else rng.uniform(0.1, 10)
        hi = lo + rng.uniform(1, 50)
        x, spec = rng.uniform(lo, hi, n), ("g", 4)
        info.update(low=lo, high=hi)
    x = rnd(x, spec)
    # power forms only for covariates that are positive by nature (not deg C, not signed ones)
    info["positive"] = bool(
        dist not in ("tempC",) and np.all(x > 0) and not (dist == "arbitrary" and info["low"] <= 0)
    )
    return {"snake": snake, "title": title, "unit": unit, "values": x, "spec": spec, "info": info}


def calibrate_form(rng, x, span_range, positive=True):
    """Choose form and k so that f spans a factor drawn from span_range over x's 5-95 %."""
    x = np.asarray(x, float)
    positive = bool(positive and np.all(x > 0))
    allowed = ["exponential"]
    if positive:
        allowed.append("power")
        if np.log10(x.max() / x.min()) >= 2:
            allowed.append("power_log")
    x05, x95 = np.percentile(x, [5, 95])
    xref = float(np.median(x))
    for _ in range(100):
        form = str(rng.choice(allowed))
        F = rng.uniform(*span_range)
        sgn = 1.0 if rng.random() < 0.5 else -1.0
        if form == "exponential":
            k = sgn * math.log(F) / (x95 - x05)
            f = np.exp(k * (x - xref))
        elif form == "power":
            k = sgn * math.log(F) / math.log(x95 / x05)
            f = (x / xref) ** k
        else:
            L05, L95 = math.log10(x05 / xref), math.log10(x95 / xref)
            if sgn > 0:
                k = (F - 1) / (L95 - F * L05)
            else:
                k = (F - 1) / (L05 - F * L95)
            f = 1 + k * np.log10(x / xref)
            if f.min() <= 0.2:
                continue
        return form, float(k), xref, float(F), f
    raise RuntimeError("form calibration failed")


def covariate_truth(form, k, xref, F):
    return {"k": k, "x_ref": xref, "span": F}


# ----------------------------------------------------------------------------------------
# case generation
def pick_labels(rng, n, material):
    style = int(rng.integers(6))
    if style == 0:
        return [f"P-{i + 1:03d}" for i in range(n)]
    if style == 1:
        b = f"B{int(rng.integers(1, 9))}"
        return [f"{b}-{i + 1}" for i in range(n)]
    if style == 2:
        w = material.split()[0].lower()[:8]
        return [f"{w} {i + 1}" for i in range(n)]
    if style == 3:
        return [f"S{i + 1}" for i in range(n)]
    if style == 4:
        ab = "".join(p[0] for p in material.split()).upper()
        return [f"{ab}-QS-{i + 1:03d}" for i in range(n)]
    return [f"G{i + 1:02d}" for i in range(n)]


def broken_encoding(rng):
    enc = int(rng.integers(3))
    return [("1", "0"), ("Y", "N"), ("yes", "no")][enc]


def make_case(rng, effects, case_name):
    """Generate all tables and the truth for one case."""
    E = set(effects)
    truth_eff = []
    world = {}
    rock = rng.random() < 0.3
    material = str(rng.choice(ROCKS if rock else SEEDS))
    a = rng.uniform(5e4, 4e5) if rock else rng.uniform(20, 150)
    b = rng.uniform(2.5, 8)
    world.update(
        material=material, material_class="rock cylinders" if rock else "seeds/granules", a_N=a, b=b
    )

    # ---------------- conventions
    conv = {"delimiter": str(rng.choice([",", ";", "\t"], p=[0.5, 0.3, 0.2]))}
    conv["decimal"] = "," if conv["delimiter"] == ";" and rng.random() < 0.8 else "."
    conv["unit_style"] = str(rng.choice(["suffix", "bracket", "row"], p=[0.45, 0.4, 0.15]))
    conv["bracket"] = ["()", "[]"][int(rng.integers(2))]
    conv["case_style"] = str(rng.choice(["title", "snake"]))
    conv["row_paren"] = bool(rng.random() < 0.6)
    conv["quote_all"] = bool(rng.random() < 0.15)
    conv["xlsx"] = bool(rng.random() < 0.15)
    conv["preamble"] = bool(rng.random() < 0.3)
    force_unit = "kN" if (rock and rng.random() < 0.6) or (not rock and rng.random() < 0.1) else "N"
    fscale = 1000.0 if force_unit == "kN" else 1.0
    conv["force_unit"] = force_unit
    brk_true, brk_false = broken_encoding(rng)
    brk_col = str(rng.choice(["broken", "failed"]))
    conv["broken_column_base"] = brk_col
    conv["broken_values"] = [brk_true, brk_false]

    has_frag = rng.random() < 0.6 or "bimodal_breakage" in E
    has_curves = rng.random() < 0.6 or "elastoplastic_contact" in E
    bed_eff = {"secondary_breakage", "wall_friction", "fines_truncation", "covariate_bed_stress"}
    has_beds = rng.random() < 0.6 or bool(E & bed_eff)

    # ---------------- nuisance covariates (0-3 total)
    n_tests = int(rng.integers(60, 151))
    n_beds = int(rng.integers(5, 7)) if "covariate_bed_stress" in E else int(rng.integers(3, 7))
    n_nuis = int(rng.integers(0, 4))
    crush_covs, bed_covs = [], []
    used = set()
    for _ in range(n_nuis):
        target = "sieve" if (has_beds and rng.random() < 0.4) else "crushing"
        cv = new_covariate(rng, n_tests if target == "crushing" else n_beds, used)
        used |= {cv["snake"], cv["title"]}
        cv["role"] = "nuisance"
        (crush_covs if target == "crushing" else bed_covs).append(cv)

    def effect_covariate(pool, n):
        cands = [c for c in pool if c["role"] == "nuisance"]
        if cands and rng.random() < 0.5:
            cv = cands[int(rng.integers(len(cands)))]
        else:
            cv = new_covariate(rng, n, used)
            used.update({cv["snake"], cv["title"]})
            pool.append(cv)
        cv["role"] = "effect"
        return cv

    # ---------------- crushing
    d_med = 40.0 if rock else rng.uniform(3, 5)
    d_sd = 0.15 if "size_effect" in E else 0.02
    d = rnd(d_med * np.exp(d_sd * rng.standard_normal(n_tests)), ("f", 2))
    d_ref = float(np.median(d))
    world.update(n_tests=n_tests, d_median_mm=d_med, d_sd_log=d_sd, d_ref_mm=d_ref)
    a_i = np.full(n_tests, a)
    b_i = np.full(n_tests, b)
    eff_out = {}
    if "size_effect" in E:
        k = rng.uniform(0.8, 2.5) * (1 if rng.random() < 0.5 else -1)
        a_i = a_i * (d / d_ref) ** k
        eff_out["size_effect"] = {"values": {"k": k, "d_ref_mm": d_ref, "d_sd_log": d_sd}}
    if "covariate_strength_scale" in E:
        cv = effect_covariate(crush_covs, n_tests)
        form, k, xref, F, f = calibrate_form(rng, cv["values"], (1.5, 3.0), cv["info"]["positive"])
        a_i = a_i * f
        eff_out["covariate_strength_scale"] = {
            "cov": cv,
            "form": form,
            "values": covariate_truth(form, k, xref, F),
        }
    if "covariate_strength_shape" in E:
        cv = effect_covariate(crush_covs, n_tests)
        form, k, xref, F, f = calibrate_form(rng, cv["values"], (1.8, 3.0), cv["info"]["positive"])
        b_i = b_i * f
        eff_out["covariate_strength_shape"] = {
            "cov": cv,
            "form": form,
            "values": covariate_truth(form, k, xref, F),
        }
    u = rng.uniform(1e-9, 1 - 1e-9, n_tests)
    F = a_i * (u / (1 - u)) ** (1 / b_i)
    preload = None
    if "fatigue" in E:
        beta = rng.uniform(0.03, 0.1)
        pre = rng.random(n_tests) < 0.5
        P = np.where(pre, rng.uniform(0.3, 0.6, n_tests) * a, 0.0)
        P = rnd(P / fscale, force_spec(P[pre] / fscale)) * fscale
        with_cycles = bool(rng.random() < 0.6)
        if with_cycles:
            ncyc = np.where(pre, rng.integers(1, 51, n_tests), 0)
        else:
            n_case = int(rng.integers(1, 51))
            ncyc = np.where(pre, n_case, 0)
        F = F * np.exp(-beta * ncyc * P / a)
        preload = (P, ncyc, with_cycles)
        eff_out["fatigue"] = {
            "values": {
                "beta": beta,
                "preloaded_fraction": float(pre.mean()),
                "cycles_column": with_cycles,
                "n_cycles_if_no_column": None if with_cycles else n_case,
            }
        }
    L = rng.uniform(2, 3) * a
    broken = np.ones(n_tests, bool)
    rec = F.copy()
    never = np.zeros(n_tests, bool)
    if "non_breaking_fraction" in E:
        phi = rng.uniform(0.1, 0.3)
        never = rng.random(n_tests) < phi
        eff_out["non_breaking_fraction"] = {
            "values": {"phi": phi, "L_N": L, "n_never": int(never.sum())}
        }
    stop_frac = rng.uniform(0, 0.10)
    stopped = (~never) & (rng.random(n_tests) < stop_frac)
    rec[stopped] = np.minimum(rng.uniform(0.2, 0.95, n_tests)[stopped] * F[stopped], L)
    broken[stopped] = False
    over = (~stopped) & ((F > L) | never)
    rec[over] = L
    broken[over] = False
    fspec = force_spec(rec / fscale)
    rec = rnd(rec / fscale, fspec) * fscale
    world.update(
        L_N=L,
        stop_fraction=stop_frac,
        n_stopped=int(stopped.sum()),
        n_censored_at_L=int(over.sum()),
        n_broken=int(broken.sum()),
    )

    labels = pick_labels(rng, n_tests, material)
    id_col = str(rng.choice(["particle", "specimen", "sample", "test", "name"]))
    cols = [
        Col(id_col, id_col.capitalize(), "", labels, role="id"),
        Col("diameter", "Diameter", "mm", d, ("f", 2), role="diameter"),
    ]
    if rock:
        cols.append(
            Col(
                "length",
                "Length",
                "mm",
                rnd(2 * d * rng.uniform(0.95, 1.0, n_tests), ("f", 2)),
                ("f", 2),
            )
        )
    fname_force = str(rng.choice(["peak_force", "force", "fmax", "max_load"]))
    ftitle = {"peak_force": "Peak force", "force": "Force", "fmax": "Fmax", "max_load": "Max load"}
    cols.append(
        Col(fname_force, ftitle[fname_force], force_unit, rec / fscale, fspec, role="force")
    )
    cols.append(
        Col(
            brk_col,
            brk_col.capitalize(),
            "",
            [brk_true if x else brk_false for x in broken],
            role="broken",
        )
    )
    if preload is not None:
        P, ncyc, with_cycles = preload
        cols.append(
            Col(
                "preload",
                "Preload",
                force_unit,
                P / fscale,
                force_spec(P[P > 0] / fscale),
                role="preload",
            )
        )
        if with_cycles:
            cols.append(Col("preload_cycles", "Preload cycles", "", ncyc, ("i", 0), role="cycles"))
    for cv in crush_covs:
        cols.append(
            Col(
                cv["snake"],
                cv["title"],
                cv["unit"],
                cv["values"],
                cv["spec"],
                role="cov:" + cv["snake"],
            )
        )
        cv["table"] = "crushing"
    if rock:
        cols.append(Col("method", "Method", "", ["quasi-static"] * n_tests))
    # shuffle non-id column order a little
    if rng.random() < 0.3:
        rest = cols[1:]
        rng.shuffle(rest)
        cols = [cols[0]] + rest
    crush_name = str(
        rng.choice(
            [
                "strength_tests.csv",
                "UCS results.csv",
                "crush_export.csv",
                "single particle compression.csv",
                "Fmax.csv",
                "data_1.csv",
                "results_table.csv",
            ]
        )
    )
    pre = []
    if conv["preamble"]:
        if rng.random() < 0.5:
            pre = [
                ["Sample ID:", labels[0].split("-")[0]],
                ["Method:", "compression"],
                ["Operator:", "J. Doe"],
                [],
            ]
        else:
            pre = [
                f"# material: {material}",
                f"# exported: 2024-0{int(rng.integers(1, 10))}-1{int(rng.integers(0, 9))}",
            ]
    crush = Table("crushing", crush_name, cols, pre, sheet="Strength")
    tables = [crush]
    diam_by_label = dict(zip(labels, d, strict=False))
    force_by_label = dict(zip(labels, rec, strict=False))
    broken_labels = [lab for lab, x in zip(labels, broken, strict=False) if x]

    # ---------------- fragments
    # fines_truncation: c restricted to 1.5-3.5 and 6 sieves so the lost fines are visible
    c_exp = rng.uniform(1.5, 3.5) if "fines_truncation" in E else rng.uniform(1.5, 6)
    r = rng.uniform(0.5, 0.8)
    world.update(c=c_exp, r=r)
    if has_frag:
        det = rng.uniform(0.1, 0.3)
        n_par = int(rng.integers(8, 16))
        match = bool(rng.random() < 0.7)
        if match:
            par = list(
                rng.choice(broken_labels, size=min(n_par, len(broken_labels)), replace=False)
            )
            pd_ = [diam_by_label[p] for p in par]
        else:
            par = [f"F{i + 1}" for i in range(n_par)]
            pd_ = list(rnd(d_med * np.exp(d_sd * rng.standard_normal(n_par)), ("f", 2)))
        bim = "bimodal_breakage" in E
        if bim:
            w = rng.uniform(0.15, 0.35)
            c_f = rng.uniform(0.5, 1.2)
            eff_out["bimodal_breakage"] = {"values": {"w": w, "c_f": c_f, "c": c_exp}}
        rows_l, rows_d, rows_x = [], [], []
        for lab, dp in zip(par, pd_, strict=False):
            xmax = r * dp
            vol = dp**3
            used_v = 0.0
            while used_v < vol:
                uu = rng.random()
                cc = c_f if (bim and rng.random() < w) else c_exp
                x = xmax * uu ** (1 / cc)
                if used_v + x**3 > vol:
                    x = (vol - used_v) ** (1 / 3)
                used_v += x**3
                if x >= det:
                    rows_l.append(lab)
                    rows_d.append(dp)
                    rows_x.append(x * math.exp(0.05 * rng.standard_normal()))
        world.update(
            detection_mm=det, fragment_labels_match_crushing=match, n_fragment_parents=n_par
        )
        pc = str(rng.choice(["parent", "particle", "sample", "specimen"]))
        fcols = [
            Col(pc, pc.capitalize(), "", rows_l, role="id"),
            Col(
                "parent_diameter", "Parent diameter", "mm", rows_d, ("f", 2), role="parent_diameter"
            ),
            Col(
                str(rng.choice(["fragment_size", "feret_diameter", "feret"])),
                str(rng.choice(["Fragment size", "Feret diameter", "Feret"])),
                "mm",
                rows_x,
                ("f", 3),
                role="fragment_size",
            ),
        ]
        tables.append(
            Table(
                "fragments",
                str(
                    rng.choice(
                        ["fragments_feret.csv", "frag sizes.csv", "fragment sizes.csv", "feret.csv"]
                    )
                ),
                fcols,
                sheet="Fragments",
            )
        )

    # ---------------- curves
    curve_tables = []
    if has_curves:
        n_c = min(int(rng.integers(6, 13)), len(broken_labels))
        clabs = list(rng.choice(broken_labels, size=n_c, replace=False))
        peaks = np.array([force_by_label[x] for x in clabs])
        nu = 0.25
        ep = "elastoplastic_contact" in E
        for _ in range(200):
            E_mod = rng.uniform(0.3e9, 3e9)
            Estar = 1 / ((1 - nu**2) / E_mod + (1 - 0.09) / 200e9)
            if not ep:
                break
            p_y = rng.uniform(20e6, 100e6)
            min(diam_by_label[x] for x in clabs) / 2e3
            Fy_max = max(
                4
                / 3
                * Estar
                * math.sqrt(diam_by_label[x] / 2e3)
                * (diam_by_label[x] / 2e3 * (3 * math.pi * p_y / (4 * Estar)) ** 2) ** 1.5
                for x in clabs
            )
            if Fy_max < 0.4 * peaks.min():
                break
        speed = 10 ** rng.uniform(-2, 0)
        world.update(E_Pa=E_mod, nu=nu, E_star_Pa=Estar, speed_mm_s=speed)
        if ep:
            eff_out["elastoplastic_contact"] = {
                "values": {
                    "p_y_Pa": p_y,
                    "slope_factor": 0.3,
                    "max_yield_force_over_min_peak": float(Fy_max / peaks.min()),
                }
            }
        with_diam = bool(rng.random() < 0.5)
        per_file = bool(rng.random() < 0.5) and not conv["xlsx"]
        conv["curves_layout"] = "per_particle" if per_file else "single_file"
        conv["curves_have_diameter"] = with_diam
        cf_unit = (
            str(rng.choice(["N", "kN"], p=[0.7, 0.3])) if not rock else str(rng.choice(["N", "kN"]))
        )
        cfs = 1000.0 if cf_unit == "kN" else 1.0
        allrows = {"lab": [], "t": [], "s": [], "f": [], "d": []}
        per = []
        for lab, Fp in zip(clabs, peaks, strict=False):
            R = diam_by_label[lab] / 2e3
            K = 4 / 3 * Estar * math.sqrt(R)
            if ep:
                dcy = R * (3 * math.pi * p_y / (4 * Estar)) ** 2
                Fy = K * dcy**1.5
                ky = 2 * Estar * math.sqrt(R * dcy)
            else:
                dcy, Fy, ky = np.inf, np.inf, 0.0

            def force(dc):
                dc = np.asarray(dc, float)
                out = K * dc**1.5
                if ep:
                    out = np.where(dc > dcy, Fy + 0.3 * ky * (dc - dcy), out)
                return out

            if Fp <= Fy:
                dcb = (Fp / K) ** (2 / 3)
            else:
                dcb = dcy + (Fp - Fy) / (0.3 * ky)
            n_load = int(rng.integers(50, 201))
            delta = np.linspace(0, 2 * dcb, n_load + 1)[1:]  # platen displacement after contact, m
            step = delta[0]
            n_pre = int(rng.integers(3, 16))
            gap = n_pre * step + rng.uniform(0, step)
            pre_travel = np.arange(n_pre) * step
            f_load = force(delta / 2)
            f_load[-1] = Fp
            n_post = int(rng.integers(2, 9))
            post_travel = gap + delta[-1] + step * np.arange(1, n_post + 1)
            f_post = Fp * np.sort(rng.uniform(0.02, 0.15, n_post))[::-1]
            travel = np.concatenate([pre_travel, gap + delta, post_travel]) * 1e3  # mm
            force_v = np.concatenate([np.zeros(n_pre), f_load, f_post])
            force_v = force_v + 0.005 * Fp * rng.standard_normal(force_v.size)
            t = travel / speed
            per.append((lab, t, travel, force_v))
        tname = str(rng.choice(["time", "t"]))
        sname = str(rng.choice(["travel", "displacement", "extension", "position"]))
        fname = str(rng.choice(["force", "load"]))
        lab_col = str(rng.choice(["particle", "specimen", "sample", "name"]))
        fsp = force_spec(peaks / cfs)
        fsp = ("f", fsp[1] + 1)
        st_min = min(float(np.min(np.diff(s_))) for _, _, s_, _ in per)
        ssp = ("f", max(4, int(math.ceil(-math.log10(st_min))) + 2))
        tsp = ("f", max(3, int(math.ceil(-math.log10(st_min / speed))) + 2))
        if per_file:
            name_tpl = str(rng.choice(["curve {}.csv", "{}_raw.csv", "fd {}.csv"]))
            lab_in = bool(rng.random() < 0.5)
            conv["curve_label_in_file"] = lab_in
            for lab, t, s, fv in per:
                cc = []
                if lab_in:
                    cc.append(Col(lab_col, lab_col.capitalize(), "", [lab] * len(t), role="id"))
                cc += [
                    Col(tname, tname.capitalize(), "s", t, tsp),
                    Col(sname, sname.capitalize(), "mm", s, ssp),
                    Col(fname, fname.capitalize(), cf_unit, fv / cfs, fsp),
                ]
                if with_diam:
                    cc.append(
                        Col("diameter", "Diameter", "mm", [diam_by_label[lab]] * len(t), ("f", 2))
                    )
                pre = [["Specimen:", lab]] if conv["preamble"] else []
                curve_tables.append(Table("curves", name_tpl.format(lab), cc, pre))
        else:
            for lab, t, s, fv in per:
                allrows["lab"] += [lab] * len(t)
                allrows["t"] += list(t)
                allrows["s"] += list(s)
                allrows["f"] += list(fv / cfs)
                allrows["d"] += [diam_by_label[lab]] * len(t)
            cc = [
                Col(lab_col, lab_col.capitalize(), "", allrows["lab"], role="id"),
                Col(tname, tname.capitalize(), "s", allrows["t"], tsp),
                Col(sname, sname.capitalize(), "mm", allrows["s"], ssp),
                Col(fname, fname.capitalize(), cf_unit, allrows["f"], fsp),
            ]
            if with_diam:
                cc.insert(1, Col("diameter", "Diameter", "mm", allrows["d"], ("f", 2)))
            curve_tables.append(
                Table(
                    "curves",
                    str(rng.choice(["curves.csv", "force_displacement.csv", "raw_data.csv"])),
                    cc,
                    sheet="Curves",
                )
            )
        world["curve_labels"] = clabs
        world["curve_force_unit"] = cf_unit
    tables += curve_tables

    # ---------------- beds
    toml_extra = {}
    if has_beds:
        n_ap = 6 if "fines_truncation" in E else int(rng.integers(6, 10))
        if rock:
            top = float(rng.choice([16.0, 22.4, 31.5]))
            D = rng.uniform(100, 200)
        else:
            top = min(x for x in ISO_SQRT2 if x >= d_ref * 1.05)
            D = rng.uniform(20, 50)
        H = D * rng.uniform(0.3, 1.0)
        it = ISO_SQRT2.index(top)
        ap = np.array([ISO_SQRT2[it - j] for j in range(n_ap)])
        nc = n_ap + 1
        lo = np.concatenate([[ap[0]], ap[1:], [0.0]])
        hi = np.concatenate([[ap[0] * math.sqrt(2)], ap[:-1], [ap[-1]]])
        drep = np.sqrt(np.where(lo > 0, lo, hi / math.sqrt(2)) * hi)
        kf = int(rng.integers(1, 4))
        feed = np.zeros(nc)
        feed[1 : 1 + kf] = rng.dirichlet(np.full(kf, 3.0))
        b_bed = b * rng.uniform(0.9, 1.1)
        conc = rng.uniform(200, 1000)
        s_sec = rng.uniform(0.3, 0.8) if "secondary_breakage" in E else 0.0
        if s_sec:
            eff_out["secondary_breakage"] = {"values": {"s": s_sec}}
        d_cut = None
        if "fines_truncation" in E:
            d_cut = ap[-1] * rng.uniform(1.1, 1.4)
            eff_out["fines_truncation"] = {
                "values": {"d_cut_mm": d_cut, "finest_aperture_mm": ap[-1]}
            }
        # extended classes (d_cut as an extra inner boundary)
        if d_cut is not None:
            kcut = n_ap - 1
            elo = np.concatenate([lo[:kcut], [d_cut, lo[kcut]], lo[kcut + 1 :]])
            ehi = np.concatenate([hi[:kcut], [hi[kcut], d_cut], hi[kcut + 1 :]])
            edrep = np.concatenate([drep[:kcut], [drep[kcut], drep[kcut]], drep[kcut + 1 :]])
            emap = np.concatenate([np.arange(kcut), [kcut, kcut], np.arange(kcut + 1, nc)])
        else:
            elo, ehi, edrep, emap = lo, hi, drep, np.arange(nc)
        ne = len(elo)

        def Bfrac(dpar, i):
            """Mass fractions of a class-i particle (size dpar) broken by B, over classes >= i."""
            def Bf(x):
                return np.minimum(1.0, (np.asarray(x) / (r * dpar)) ** c_exp)
            out = np.zeros(ne)
            out[i + 1 :] = Bf(ehi[i + 1 :]) - Bf(elo[i + 1 :])
            out[i] = 1.0 - Bf(elo[i])
            return out

        def sel(sig):
            return 1.0 / (1.0 + (sig * drep**2 / (a * d_ref**2)) ** (-b_bed))

        def product(before_e, sig):
            Sx = 1.0 / (1.0 + (sig * edrep**2 / (a * d_ref**2)) ** (-b_bed))
            Sx[-1] = 0.0
            out = before_e * (1 - Sx)
            fresh = np.zeros(ne)
            for i in range(ne - 1):
                m = before_e[i] * Sx[i]
                if m > 0:
                    fresh += m * Bfrac(edrep[i], i)
            if s_sec > 0:
                sec = fresh.copy()
                sec[-1] = 0.0
                out += fresh - s_sec * sec
                for j in range(ne - 1):
                    if sec[j] > 0:
                        out += s_sec * sec[j] * Bfrac(edrep[j], j)
            else:
                out += fresh
            return out, float(np.sum(before_e * Sx))

        def phi(logsig):
            s_ = sel(math.exp(logsig))
            s_[-1] = 0
            return float(np.sum(feed * s_))

        ref = math.log(a)
        s10 = math.exp(brentq(lambda z: phi(z) - 0.10, ref - 40, ref + 40))
        s40 = math.exp(brentq(lambda z: phi(z) - 0.40, ref - 40, ref + 40))
        sig_eff_nom = np.exp(rng.uniform(math.log(s10), math.log(s40), n_beds))
        kappa = float(np.median(sig_eff_nom)) / rng.uniform(3, 30)
        stress_style = str(rng.choice(["stress", "load"], p=[0.75, 0.25]))
        area = math.pi * D**2 / 4
        if stress_style == "stress":
            sig_w = rnd(sig_eff_nom / kappa, ("g", 3))
            sig_col_vals = sig_w
            sig_mpa = sig_w
        else:
            load_kN = rnd(sig_eff_nom / kappa * area / 1000, ("g", 4))
            sig_col_vals = load_kN
            sig_mpa = load_kN * 1000 / area
        sig_eff = kappa * sig_mpa
        fbed = np.ones(n_beds)
        if "covariate_bed_stress" in E:
            cv = effect_covariate(bed_covs, n_beds)
            form, k, xref, Fs, fbed = calibrate_form(
                rng, cv["values"], (1.5, 4.0), cv["info"]["positive"]
            )
            eff_out["covariate_bed_stress"] = {
                "cov": cv,
                "form": form,
                "values": covariate_truth(form, k, xref, Fs),
            }
        wall = "wall_friction" in E
        layered = wall or rng.random() < 0.3
        n_lay = int(rng.integers(2, 4)) if layered else 1
        depth_style = layered and rng.random() < 0.4
        muK = rng.uniform(0.2, 0.5) if wall else 0.0
        if wall:
            eff_out["wall_friction"] = {
                "values": {"muK": muK, "die_diameter_mm": D, "bed_height_mm": H, "n_layers": n_lay}
            }
        M = rng.uniform(100, 2000)
        layout = str(rng.choice(["long", "wide"]))
        values_kind = str(rng.choice(["g", "percent"], p=[0.65, 0.35]))
        header_style = str(rng.choice(["aperture", "range"]))
        bed_labels = [
            str(x)
            for x in {
                0: [f"T{i + 1}" for i in range(n_beds)],
                1: [f"bed {i + 1}" for i in range(n_beds)],
                2: [f"B{int(rng.integers(1, 9))}-{i + 1}" for i in range(n_beds)],
                3: [f"run {i + 1}" for i in range(n_beds)],
            }[int(rng.integers(4))]
        ]
        stage_words = ("before", "after") if rng.random() < 0.7 else ("Before", "After")
        rows = []  # (bed index, layer, stage, masses over sieve classes, sample mass)
        bed_world = []
        for bi in range(n_beds):
            for l in range(1, n_lay + 1):
                z = (l - 0.5) * H / n_lay
                sig_l = sig_eff[bi] * fbed[bi] * math.exp(-4 * muK * z / D)
                Ms = M * rng.uniform(0.9, 1.1)
                bef = np.zeros(nc)
                nz = feed > 0
                bef[nz] = rng.dirichlet(conc * feed[nz])
                bef_e = bef[emap] * 0
                # put before mass in extended classes (feed classes are never split)
                for j in range(ne):
                    if j == 0 or emap[j] != emap[j - 1]:
                        bef_e[j] = bef[emap[j]]
                aft_e, brk = product(bef_e, sig_l)
                noisy = np.zeros(ne)
                nz = aft_e > 1e-12
                noisy[nz] = rng.dirichlet(conc * aft_e[nz] / aft_e[nz].sum())
                keep = np.ones(ne, bool)
                if d_cut is not None:
                    keep = elo >= d_cut - 1e-12
                    keep[-1] = False
                aft = np.zeros(nc)
                np.add.at(aft, emap[keep], noisy[keep])
                rows.append((bi, l, z, 0, bef * Ms, Ms))
                rows.append((bi, l, z, 1, aft * Ms, Ms))
                bed_world.append(
                    {
                        "bed": bed_labels[bi],
                        "layer": l if layered else None,
                        "z_mm": z if layered else None,
                        "sigma_eff_N": sig_l,
                        "broken_fraction": brk,
                        "lost_fraction": float(1 - aft.sum()) if d_cut is not None else 0.0,
                    }
                )
        world.update(
            die_diameter_mm=D,
            bed_height_mm=H,
            apertures_mm=list(map(float, ap)),
            b_bed=b_bed,
            kappa_N_per_MPa=kappa,
            dirichlet_conc=conc,
            sample_mass_g=M,
            feed_fractions=list(feed),
            bed_samples=bed_world,
            sigma_eff_nominal_N=list(map(float, sig_eff)),
        )
        conv.update(
            sieve_layout=layout,
            sieve_values=values_kind,
            sieve_percent_basis="before-sample mass (percent of the sample)"
            if values_kind == "percent"
            else None,
            sieve_header_style=header_style if layout == "wide" else None,
            bed_stress_column=stress_style,
            layered=layered,
            layer_column="depth" if depth_style else ("layer" if layered else None),
        )
        # columns
        tcol = str(rng.choice(["test", "sample", "name", "bed"]))
        split_stage = (not conv["xlsx"]) and rng.random() < 0.2
        conv["sieve_split_by_stage"] = split_stage

        def ap_txt(x):
            return f"{x:g}".replace(".", ",") if conv["decimal"] == "," else f"{x:g}"

        stress_name = str(rng.choice(["stress", "bed_stress", "pressure"]))
        with_sample_mass = values_kind == "percent" or rng.random() < 0.5
        pan_word = "pan" if rng.random() < 0.5 else None

        def build(rows_sel, with_stage):
            rws = rows_sel
            base = [Col(tcol, tcol.capitalize(), "", [bed_labels[r_[0]] for r_ in rws], role="id")]
            if with_stage:
                base.append(
                    Col("stage", "Stage", "", [stage_words[r_[3]] for r_ in rws], role="stage")
                )
            if layered:
                if depth_style:
                    base.append(
                        Col("depth", "Depth", "mm", [r_[2] for r_ in rws], ("f", 1), role="depth")
                    )
                else:
                    base.append(
                        Col("layer", "Layer", "", [r_[1] for r_ in rws], ("i", 0), role="layer")
                    )
            if stress_style == "stress":
                sn = stress_name
                base.append(
                    Col(
                        sn,
                        sn.replace("_", " ").capitalize(),
                        "MPa",
                        [sig_col_vals[r_[0]] for r_ in rws],
                        ("g", 3),
                        role="bed_stress",
                    )
                )
            else:
                base.append(
                    Col(
                        "load",
                        "Load",
                        "kN",
                        [sig_col_vals[r_[0]] for r_ in rws],
                        ("g", 4),
                        role="bed_load",
                    )
                )
            for cv in bed_covs:
                base.append(
                    Col(
                        cv["snake"],
                        cv["title"],
                        cv["unit"],
                        [cv["values"][r_[0]] for r_ in rws],
                        cv["spec"],
                        role="cov:" + cv["snake"],
                    )
                )
                cv["table"] = "sieve"
            if with_sample_mass:
                base.append(Col("sample_mass", "Sample mass", "g", [r_[5] for r_ in rws], ("f", 1)))
            def conv_vals(m, Ms):
                return m / Ms * 100 if values_kind == "percent" else m
            vspec = ("f", 3) if values_kind == "percent" else ("f", 2)
            if layout == "wide":
                for j in range(nc):
                    if header_style == "aperture":
                        h = "Pan" if j == nc - 1 else ap_txt(ap[j])
                    else:
                        if j == 0:
                            h = f"s > {ap_txt(ap[0])} (mm)"
                        elif j == nc - 1:
                            h = f"s < {ap_txt(ap[-1])} (mm)"
                        else:
                            h = f"{ap_txt(ap[j])} < s < {ap_txt(ap[j - 1])} (mm)"
                    cc = Col(
                        h, h, "", [conv_vals(r_[4][j], r_[5]) for r_ in rws], vspec, role="class"
                    )
                    cc.fixed = True
                    base.append(cc)
                return base
            # long
            out = []
            for c_ in base:
                vals = []
                for v in c_.values:
                    vals += [v] * nc
                c2 = Col(c_.snake, c_.title, c_.unit, vals, c_.spec, role=c_.role)
                out.append(c2)
            apv = []
            mv = []
            for r_ in rws:
                for j in range(nc):
                    apv.append((pan_word if pan_word else 0.0) if j == nc - 1 else float(ap[j]))
                    mv.append(conv_vals(r_[4][j], r_[5]))
            out.append(Col("aperture", "Aperture", "mm", apv, ("g", 4), role="aperture"))
            if values_kind == "percent":
                out.append(Col("retained", "Retained", "%", mv, vspec, role="percent_retained"))
            else:
                out.append(Col("mass", "Mass retained", "g", mv, vspec, role="mass"))
            return out

        sname_ = str(
            rng.choice(
                [
                    "Sieving B3.csv",
                    "sieve_analysis.csv",
                    "bed_tests.csv",
                    "PSD before-after.csv",
                    "run 4.csv",
                    "sieve_wide.csv",
                ]
            )
        )
        spre = []
        if conv["preamble"]:
            spre = [
                "# sieves: ISO 565, apertures in mm",
                f"# values: {'percent of sample mass retained' if values_kind == 'percent' else 'mass retained (g)'}",
            ]
        if split_stage:
            for st, nm in (
                (0, str(rng.choice(["feed.csv", "before.csv"]))),
                (1, str(rng.choice(["product.csv", "after.csv"]))),
            ):
                tables.append(
                    Table("sieve", nm, build([r_ for r_ in rows if r_[3] == st], False), spre)
                )
                toml_extra[nm] = {"kind": "sieve", "stage": ["before", "after"][st]}
        else:
            tables.append(Table("sieve", sname_, build(rows, True), spre, sheet="Sieve"))

    # ---------------- headers, covariate names, truth effects
    for t in tables:
        make_headers(t, conv, rng)
        for c in t.cols:
            if getattr(c, "fixed", False):
                c.header = c.snake
                c.unit_cell = ""
    header_of_role = {}
    for t in tables:
        for c in t.cols:
            if c.role:
                header_of_role.setdefault((t.kind, c.role), c.header)
    for e in effects:
        info = eff_out[e]
        cov = None
        param, form = None, None
        if e == "size_effect":
            cov, param, form = header_of_role[("crushing", "diameter")], "a", "power"
        elif e == "fatigue":
            cov, param = header_of_role[("crushing", "preload")], "a"
        elif e in ("covariate_strength_scale", "covariate_strength_shape", "covariate_bed_stress"):
            cov = header_of_role[(info["cov"]["table"], "cov:" + info["cov"]["snake"])]
            param = {
                "covariate_strength_scale": "a",
                "covariate_strength_shape": "b",
                "covariate_bed_stress": "bed_stress",
            }[e]
            form = info["form"]
        elif e == "wall_friction":
            role = "depth" if conv.get("layer_column") == "depth" else "layer"
            cov, param, form = header_of_role[("sieve", role)], "bed_stress", "exponential"
        truth_eff.append(
            {
                "effect": e,
                "recording": RECORDING[e],
                "covariate": cov,
                "parameter": param,
                "form": form,
                "values": info["values"],
            }
        )
    nuis = []
    for cv in crush_covs + bed_covs:
        if cv["role"] == "nuisance":
            nuis.append(
                {
                    "column": header_of_role[(cv["table"], "cov:" + cv["snake"])],
                    "table": cv["table"],
                    "unit": cv["unit"],
                    **cv["info"],
                }
            )
    conv["nuisance_covariates"] = nuis
    return tables, truth_eff, world, conv, toml_extra


def write_case(root, rng, effects, case_name):
    tables, truth_eff, world, conv, toml_extra = make_case(rng, effects, case_name)
    recdir = os.path.join(root, "recordings")
    os.makedirs(recdir, exist_ok=True)
    files = {}
    columns = {}
    if conv["xlsx"]:
        wname = str(rng.choice(["UCS results.xlsx", "lab_data.xlsx", "recording.xlsx"]))
        seen = set()
        for t in tables:
            base = t.sheet or t.kind
            s = base
            k = 2
            while s in seen:
                s = f"{base}{k}"
                k += 1
            t.sheet = s
            seen.add(s)
            files[f"{wname}#{s}"] = t.kind
            columns[f"{wname}#{s}"] = [c.header for c in t.cols]
        write_xlsx(os.path.join(recdir, wname), tables, conv)
        files[wname] = "workbook"
    else:
        names = set()
        for t in tables:
            assert t.name not in names
            names.add(t.name)
            write_csv(os.path.join(recdir, t.name), t, conv)
            files[t.name] = t.kind
            columns[t.name] = [c.header for c in t.cols]
    # recording.toml
    generic = {"data_1.csv", "run 4.csv", "results_table.csv", "raw_data.csv"}
    lines = [f"material = {toml_str(world['material'])}"]
    if "die_diameter_mm" in world:
        lines.append(f"die_diameter_mm = {world['die_diameter_mm']:.1f}")
        lines.append(f"bed_height_mm = {world['bed_height_mm']:.1f}")
    lines.append(
        f"apparatus = {toml_str(rng.choice(['Zwick Z010 universal tester', 'Instron 5967', 'TA XTPlus texture analyser', 'servo-hydraulic press MTS 815']))}"
    )
    lines.append(
        f"operator = {toml_str(rng.choice(['M. Krüger', 'L. Brandt', 'S. Oyelaran', 'A. N. Other']))}"
    )
    if rng.random() < 0.5:
        lines.append(
            f"notes = {toml_str('Tests in the order of the labels. Platens wiped between tests.')}"
        )
    instr = dict(toml_extra)
    for t in tables:
        if not conv["xlsx"] and t.name in generic and t.name not in instr:
            instr[t.name] = {"kind": t.kind}
    for nm, kv in instr.items():
        lines.append("")
        lines.append(f"[file.{toml_str(nm)}]")
        for k, v in kv.items():
            lines.append(f"{k} = {toml_str(v)}")
    with open(os.path.join(recdir, "recording.toml"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    files["recording.toml"] = "metadata"
    conv_out = {k: v for k, v in conv.items() if k not in ("bracket", "row_paren", "case_style")}
    conv_out["units_style"] = conv["unit_style"]
    conv_out["columns"] = columns
    conv_out["toml_file_instructions"] = instr
    truth = {
        "case": case_name,
        "effects": truth_eff,
        "files": files,
        "conventions": conv_out,
        "world": world,
    }
    with open(os.path.join(root, "truth.json"), "w", encoding="utf-8") as f:
        json.dump(truth, f, indent=1, default=_json_default, ensure_ascii=False)


def _json_default(o):
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def plan(rng, n_null, n_single, n_double):
    specs = [[] for _ in range(n_null)]
    for e in EFFECTS:
        specs += [[e] for _ in range(n_single)]
    for _ in range(n_double):
        pair = rng.choice(len(EFFECTS), size=2, replace=False)
        specs.append([EFFECTS[int(i)] for i in pair])
    order = rng.permutation(len(specs))
    return [specs[i] for i in order]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--null", type=int, default=40)
    ap.add_argument("--single", type=int, default=2)
    ap.add_argument("--double", type=int, default=12)
    args = ap.parse_args(argv)
    t0 = time.time()
    rng = np.random.default_rng(args.seed)
    specs = plan(rng, args.null, args.single, args.double)
    seeds = rng.integers(0, 2**63 - 1, size=len(specs))
    os.makedirs(args.out, exist_ok=True)
    for i, (eff, s) in enumerate(zip(specs, seeds, strict=False)):
        name = f"case_{i:03d}"
        root = os.path.join(args.out, name)
        if os.path.exists(root):
            shutil.rmtree(root)
        write_case(root, np.random.default_rng(int(s)), eff, name)
    print(f"wrote {len(specs)} cases to {args.out} in {time.time() - t0:.1f} s")


if __name__ == "__main__":
    sys.exit(main())
