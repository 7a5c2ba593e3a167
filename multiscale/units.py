"""Units in column names, parsed by pint: ``force_N``, ``Force (N)``, ``strain_rate_1_s``.

A recording names the unit of a column in one of three places, and this module reads all
three the same way:

* a suffix after the quantity's words, ``_`` meaning "per" between units:
  ``diameter_um``, ``loading_rate_mm_s`` (mm/s), ``strain_rate_1_s`` and ``rate_per_s``
  (1/s), ``density_kg_m3`` (kg/m³), ``rate_s^-1``;
* brackets after the words: ``Force (N)``, ``Distance [mm]``, ``Time (sec)``,
  ``Strain Rate (/s)``, ``Temperature (°C)``, ``Moisture (%)``;
* a units row under the header (``(s)``, ``mm``, ``[N]``), handled by the table layer.

The unit text is handed to `pint <https://pint.readthedocs.io>`_, which knows prefixes,
products, quotients, powers and offsets (``°C``); a hand-written table would need a row for
every new header (``kN/mm``, ``mm/min``, ``1/s``). pint costs ~0.4 s on first use (import
and registry), paid only by the readers, and only for a unit outside the commonest ones
(:data:`_KNOWN`, pint's answers written down: ``mm``, ``kN``, ``mm/s``, ``°C``, ...).
Only the *suffix* form is restricted to a short list of unit symbols
(:data:`SUFFIX_SYMBOLS`), because a word after an underscore is far more often part of a
name (``preload_cycles``, ``sample_count``) than a unit; in brackets any pint unit is
accepted.

Every value is converted as ``si = scale * value + offset`` (``offset`` is non-zero only
for temperatures); :class:`Unit` carries both and the SI unit's name.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass

__all__ = ["SUFFIX_SYMBOLS", "Unit", "parse_unit", "split_header"]

_PREFIXED = {
    "m": ("k", "c", "m", "u", "µ", "μ", "n", ""),
    "N": ("k", "m", "M", ""),
    "g": ("k", "m", "u", "µ", "μ", ""),
    "s": ("m", "u", "µ", "μ", ""),
    "Pa": ("k", "M", "G", ""),
    "J": ("k", "m", ""),
    "Hz": ("k", ""),
}
#: the unit symbols a column-name suffix may use (``force_kN``); products and quotients of
#: them follow the ``_`` = "per" rule. In brackets any unit pint knows is accepted.
SUFFIX_SYMBOLS: frozenset[str] = frozenset(
    {p + base for base, prefixes in _PREFIXED.items() for p in prefixes}
    | {"min", "h", "sec", "K", "degC", "deg", "rad", "pct", "percent", "lbf", "in", "psi",
       "bar", "mbar", "l", "ml", "mL", "rpm"}
)
#: words written for units that pint spells otherwise
_ALIASES = {
    "sec": "s", "secs": "s", "second": "s", "seconds": "s", "mins": "min", "minute": "min",
    "minutes": "min", "hr": "h", "hrs": "h", "pct": "percent", "%": "percent",
    "°": "degree", "deg": "degree", "degrees": "degree", "°c": "degC", "ºc": "degC",
    "°C": "degC", "ºC": "degC", "c": "degC", "C": "degC", "µ": "u", "μ": "u",
    "-": "", "1": "",
}

#: (pint dimensionality as sorted items) -> (dimension name, SI unit written in CF style)
_DIMENSIONS = {
    (("[length]", 1),): ("length", "m"),
    (("[length]", 1), ("[mass]", 1), ("[time]", -2)): ("force", "N"),
    (("[mass]", 1),): ("mass", "kg"),
    (("[time]", 1),): ("time", "s"),
    (("[length]", 1), ("[time]", -1)): ("speed", "m s-1"),
    (("[time]", -1),): ("rate", "s-1"),
    (("[length]", -1), ("[mass]", 1), ("[time]", -2)): ("stress", "Pa"),
    (("[temperature]", 1),): ("temperature", "K"),
    (("[length]", 2), ("[mass]", 1), ("[time]", -2)): ("energy", "J"),
    (("[length]", -3), ("[mass]", 1)): ("density", "kg m-3"),
    (("[length]", 2),): ("area", "m2"),
    (("[length]", 1), ("[time]", -2)): ("acceleration", "m s-2"),
    (("[mass]", 1), ("[time]", -2)): ("stiffness", "N m-1"),
}


@dataclass(frozen=True)
class Unit:
    """A unit as written in a file and its conversion to SI (``si = scale*value + offset``).

    ``dimension`` is one of ``length force mass time speed rate stress temperature energy
    density area acceleration stiffness angle fraction`` or ``dimensionless``, or pint's
    dimensionality text for anything else.
    """

    text: str
    dimension: str
    scale: float
    offset: float
    si: str

    def to_si(self, value: float) -> float:
        return self.scale * value + self.offset

    def describe(self) -> str:
        """``'kN -> N (x 1000)'``: the conversion, in words for a report."""
        if self.offset:
            return f"{self.text} -> {self.si} (x {self.scale:g} + {self.offset:g})"
        if self.scale == 1.0:
            return f"{self.text} ({self.si})" if self.text != self.si else self.si
        return f"{self.text} -> {self.si} (x {self.scale:g})"


DIMENSIONLESS = Unit("1", "dimensionless", 1.0, 0.0, "1")


#: pint's answers (dimension, scale, offset, SI unit) for the commonest unit texts, keyed by
#: the normalised text (:func:`_normalise`): every suffix symbol and a few quotients. A
#: recording whose units are all here does not import pint (its import and registry cost
#: ~0.5 s, most of reading a small folder). Written down once from pint; ``tests/test_units.py``
#: checks every row against pint, so they cannot drift apart.
_KNOWN: dict[str, tuple[str, float, float, str]] = {
    "1/min": ("rate", 0.016666666666666666, 0.0, "s-1"),
    "1/s": ("rate", 1.0, 0.0, "s-1"),
    "GPa": ("stress", 1000000000.0, 0.0, "Pa"),
    "Hz": ("rate", 1.0, 0.0, "s-1"),
    "J": ("energy", 1.0, 0.0, "J"),
    "K": ("temperature", 1.0, 0.0, "K"),
    "MN": ("force", 1000000.0, 0.0, "N"),
    "MPa": ("stress", 1000000.0, 0.0, "Pa"),
    "N": ("force", 1.0, 0.0, "N"),
    "N/m": ("stiffness", 1.0, 0.0, "N m-1"),
    "N/mm": ("stiffness", 1000.0, 0.0, "N m-1"),
    "Pa": ("stress", 1.0, 0.0, "Pa"),
    "bar": ("stress", 100000.0, 0.0, "Pa"),
    "cm": ("length", 0.01, 0.0, "m"),
    "degC": ("temperature", 1.0, 273.15, "K"),
    "degree": ("angle", 0.017453292519943295, 0.0, "rad"),
    "g": ("mass", 0.001, 0.0, "kg"),
    "g/cm**3": ("density", 999.9999999999999, 0.0, "kg m-3"),
    "h": ("time", 3600.0, 0.0, "s"),
    "in": ("length", 0.0254, 0.0, "m"),
    "kHz": ("rate", 1000.0, 0.0, "s-1"),
    "kJ": ("energy", 1000.0, 0.0, "J"),
    "kN": ("force", 1000.0, 0.0, "N"),
    "kN/mm": ("stiffness", 1000000.0, 0.0, "N m-1"),
    "kPa": ("stress", 1000.0, 0.0, "Pa"),
    "kg": ("mass", 1.0, 0.0, "kg"),
    "kg/m**3": ("density", 1.0, 0.0, "kg m-3"),
    "km": ("length", 1000.0, 0.0, "m"),
    "l": ("[length] ** 3", 0.0010000000000000002, 0.0, "meter ** 3"),
    "lbf": ("force", 4.4482216152605005, 0.0, "N"),
    "m": ("length", 1.0, 0.0, "m"),
    "m**2": ("area", 1.0, 0.0, "m2"),
    "m/s": ("speed", 1.0, 0.0, "m s-1"),
    "m/s**2": ("acceleration", 1.0, 0.0, "m s-2"),
    "mJ": ("energy", 0.001, 0.0, "J"),
    "mL": ("[length] ** 3", 1.0000000000000002e-06, 0.0, "meter ** 3"),
    "mN": ("force", 0.001, 0.0, "N"),
    "mbar": ("stress", 100.0, 0.0, "Pa"),
    "mg": ("mass", 1e-06, 0.0, "kg"),
    "min": ("time", 60.0, 0.0, "s"),
    "ml": ("[length] ** 3", 1.0000000000000002e-06, 0.0, "meter ** 3"),
    "mm": ("length", 0.001, 0.0, "m"),
    "mm**2": ("area", 1e-06, 0.0, "m2"),
    "mm/min": ("speed", 1.6666666666666667e-05, 0.0, "m s-1"),
    "mm/s": ("speed", 0.001, 0.0, "m s-1"),
    "ms": ("time", 0.001, 0.0, "s"),
    "nm": ("length", 1e-09, 0.0, "m"),
    "percent": ("fraction", 0.01, 0.0, "1"),
    "psi": ("stress", 6894.7572931683635, 0.0, "Pa"),
    "rad": ("angle", 1.0, 0.0, "rad"),
    "rpm": ("rate", 0.10471975511965977, 0.0, "s-1"),
    "s": ("time", 1.0, 0.0, "s"),
    "ug": ("mass", 1e-09, 0.0, "kg"),
    "um": ("length", 1e-06, 0.0, "m"),
    "um/s": ("speed", 1e-06, 0.0, "m s-1"),
    "us": ("time", 1e-06, 0.0, "s"),
}


@functools.cache
def _registry():
    import pint

    return pint.UnitRegistry(cache_folder=None, autoconvert_offset_to_baseunit=True)


def _normalise(text: str) -> str:
    """Unit text as written -> text pint parses (``(/s)`` -> ``1/s``, ``°C`` -> ``degC``)."""
    t = text.strip().strip("()[]{}").strip()
    if t in _ALIASES:
        return _ALIASES[t]
    t = t.replace("µ", "u").replace("μ", "u").replace("°C", "degC").replace("ºC", "degC")
    t = t.replace("°", "degree").replace("%", "percent").replace("·", "*")
    t = re.sub(r"\bsec\b", "s", t)
    t = re.sub(r"\^", "**", t)
    t = re.sub(r"(?<=[A-Za-z])(-?\d+)\b", r"**\1", t)  # m3 -> m**3, s-1 -> s**-1
    if t.startswith("/"):
        t = "1" + t
    return t


@functools.lru_cache(maxsize=512)
def parse_unit(text: str) -> Unit | None:
    """The :class:`Unit` of a unit text (``"kN"``, ``"1/s"``, ``"°C"``, ``"%"``), or None.

    Parameters
    ----------
    text : str
        As written in a bracket, a units row or (with ``_`` turned into ``/``) a suffix.

    Returns
    -------
    Unit or None
        None when pint cannot read it; an empty text or ``1`` is :data:`DIMENSIONLESS`.
    """
    t = _normalise(text)
    if not t:
        return DIMENSIONLESS if text.strip().strip("()[]{}").strip() in ("", "1", "-") else None
    known = _KNOWN.get(t)
    if known is not None:
        return Unit(text.strip().strip("()[]{}").strip(), *known)
    return _pint_unit(t, text)


def _pint_unit(t: str, text: str) -> Unit | None:
    """:func:`parse_unit` of the normalised text ``t`` (written ``text``) by pint."""
    ureg = _registry()
    try:
        units = ureg.parse_units(t)
    except Exception:  # pint raises its own errors, AttributeError and others on garbage
        low = t.lower()
        if low == t or low in ("n",):  # "N" is no lower-case word: do not guess "n"
            return None
        try:
            units = ureg.parse_units(low)
        except Exception:
            return None
    try:
        return _unit_of(ureg, units, text)
    except Exception:  # pint overflows or fails on odd powers ("m**999"): not a unit here
        return None


def _unit_of(ureg, units, text: str) -> Unit | None:
    written = text.strip().strip("()[]{}").strip()
    name = str(units)
    if name in ("percent",):
        return Unit(written, "fraction", 0.01, 0.0, "1")
    if name in ("degree", "radian", "arcminute", "arcsecond", "turn"):
        q = ureg.Quantity(1.0, units).to("radian")
        return Unit(written, "angle", float(q.magnitude), 0.0, "rad")
    dims = ureg.Quantity(1.0, units).dimensionality
    key = tuple(sorted((str(k), int(v)) for k, v in dims.items()))
    if not key:
        scale = float(ureg.Quantity(1.0, units).to("dimensionless").magnitude)
        return Unit(written, "dimensionless", scale, 0.0, "1")
    dimension, si = _DIMENSIONS.get(key, (str(dims), None))
    base = ureg.Quantity(1.0, units).to_base_units().units if si is None else None
    target = si if si is not None else base
    pint_target = {"m s-1": "m/s", "s-1": "1/s", "kg m-3": "kg/m**3", "m2": "m**2",
                   "m s-2": "m/s**2", "N m-1": "N/m"}.get(target, target)
    zero = float(ureg.Quantity(0.0, units).to(pint_target).magnitude)
    one = float(ureg.Quantity(1.0, units).to(pint_target).magnitude)
    if not (math.isfinite(zero) and math.isfinite(one)) or one == zero:
        return None
    return Unit(written, dimension, one - zero, zero, str(si if si is not None else base))


def _suffix_text(tokens: list[str]) -> str | None:
    """Suffix tokens (``["mm", "s"]``, ``["1", "s"]``, ``["per", "s"]``) -> ``"mm/s"``."""
    parts: list[str] = []
    for i, token in enumerate(tokens):
        if token == "per":
            if i == len(tokens) - 1:
                return None
            parts.append("/")
            continue
        if token == "1" and i == 0 and len(tokens) > 1:
            parts.append("1")
            continue
        symbol = re.sub(r"(\^?-?\d+)$", "", token)
        if symbol not in SUFFIX_SYMBOLS:
            return None
        if parts and parts[-1] != "/":
            parts.append("/")
        parts.append(token)
    text = "".join(parts)
    return text.replace("//", "/") if text and text != "1" else None


def split_header(header: str) -> tuple[str, Unit | None, str | None]:
    """Split a column name into its quantity's words and its unit.

    Parameters
    ----------
    header : str
        A column name as written: ``"crushing_force_kN"``, ``"Force (N)"``,
        ``"strain_rate_1_s"``, ``"Time (sec)"``, ``"preload_cycles"``.

    Returns
    -------
    words : str
        Lower-case words joined by ``_`` (``"force"``, ``"strain_rate"``,
        ``"preload_cycles"``); non-alphanumeric runs become ``_``.
    unit : Unit or None
        None when the name carries no unit.
    unit_text : str or None
        The unit as written (``"kN"``, ``"(/s)"``, ``"1_s"``) when one was found but pint
        could not read it: the caller reports it (a bracket always means a unit).
    """
    text = header.strip()
    bracket = re.fullmatch(r"(.*?)\s*[\(\[]\s*([^()\[\]]*?)\s*[\)\]]\s*", text)
    if bracket and bracket.group(1):
        words = _words(bracket.group(1))
        unit = parse_unit(bracket.group(2))
        return words, unit, None if unit is not None else bracket.group(2)
    tokens = [t for t in re.split(r"[_\s]+", text) if t]
    for k in (3, 2, 1):
        if len(tokens) <= k:
            continue
        suffix = _suffix_text(tokens[-k:])
        if suffix is None:
            continue
        unit = parse_unit(suffix)
        if unit is not None:
            return _words(" ".join(tokens[:-k])), unit, None
    return _words(text), None, None


def _words(text: str) -> str:
    """``"Force at break"`` -> ``"force_at_break"``; ``"σ"`` stays ``"σ"``."""
    return "_".join(w for w in re.split(r"[^0-9a-zA-Zα-ωΑ-Ω]+", text.lower()) if w)
