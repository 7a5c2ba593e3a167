"""Study configurations: TOML files under ``studies/`` and the built-in defaults.

A configuration is a two-level mapping (``[section] key = value``) in the units its keys name.
``multiscale study NAME`` takes the built-in configuration ``NAME`` (the same values as
``studies/NAME.toml``, checked by the tests); ``multiscale study FILE.toml`` reads a file whose
sections override the built-in defaults of its ``study.material`` (a material without built-in
defaults must give every key). The ``[quick]`` table holds dotted overrides
(``"bed.n_particles" = 120``) applied by ``--quick``.

Every configuration is validated before any work starts, against :data:`SCHEMA` (one entry per
key: its kind and the rules its value obeys). All faults of a file are reported together, one
line each, naming the key as ``[section] key``; the ``[quick]`` overrides are validated the same
way once applied (whether or not ``--quick`` is given, so that a broken quick table is found
early). ``study.name`` is the only part of an output path that comes from a configuration
(``results/<name>/<name>.nc``), so it must be a plain file name.
"""

from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from collections.abc import Callable
from pathlib import Path

from multiscale.comminution.strength import FORMS
from multiscale.errors import MultiscaleError
from multiscale.materials import MATERIALS

__all__ = ["BUILTIN", "SCHEMA", "load_config", "validate"]

#: Built-in study configurations (``studies/<name>.toml`` holds the same values).
BUILTIN: dict[str, dict] = {
    "peppercorn": {
        "study": {"name": "peppercorn", "material": "peppercorn", "seed": 20261212,
                  "recordings": "builtin"},
        "fit": {"strength_form": "logistic", "strength_method": "mle", "n_boot": 200},
        "single": {"n_particles": 12, "platen_speed_m_s": 0.05},
        "bed": {"n_particles": 300, "d_min_mm": 3.34, "d_max_mm": 5.15,
                "die_diameter_mm": 40.0, "compression_mm": 5.0, "platen_speed_m_s": 0.05,
                "compression_reference": "first_contact",
                "time_step_s": 2.0e-6, "smallest_fragment_mm": 1.0, "criterion": "max",
                "secondary_breakage": True, "fragment_strength_exponent": 2.0,
                "speed_limit_m_s": 50.0, "output_interval_s": 2.5e-4,
                "checkpoint_interval_s": 0.1},
        "contact": {"density_kg_m3": 1200.0, "restitution_particle": 0.3,
                    "restitution_wall": 0.5, "friction_particle": 0.5, "friction_wall": 0.5},
        "sieve": {"apertures_mm": [1.18, 1.7, 2.36, 2.8, 3.35, 4.0, 4.75, 5.6]},
        "pbm": {"n_stages": 200},
        "quick": {"single.n_particles": 4, "bed.n_particles": 120, "bed.die_diameter_mm": 25.0,
                  "bed.compression_mm": 4.0, "fit.n_boot": 50},
    },
}



# -- the schema ---------------------------------------------------------------------------
# A rule is ``rule(value, config) -> fault text or None``; it runs only on a value of the
# right kind. A rule naming another key (``rule.needs``, listed earlier in SCHEMA) runs only
# when that key is valid itself.

Rule = Callable[[object, dict], "str | None"]

_KINDS: dict[str, tuple[str, Callable[[object], bool]]] = {
    "int": ("an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    "number": ("a number", lambda v: isinstance(v, int | float) and not isinstance(v, bool)),
    "str": ("a string", lambda v: isinstance(v, str)),
    "bool": ("true or false", lambda v: isinstance(v, bool)),
    "numbers": ("a list of numbers", lambda v: isinstance(v, list) and all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in v)),
}

_SAFE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,99}")


def _get(config: dict, key: str):
    section, _, name = key.partition(".")
    return config[section][name]


def _label(key: str) -> str:
    section, _, name = key.partition(".")
    return f"[{section}] {name}"


def _compare(op: str, bound: float | str) -> Rule:
    """``value op bound``; a string bound names another key (``"bed.d_max_mm"``)."""
    test = {">": float.__gt__, ">=": float.__ge__, "<": float.__lt__, "<=": float.__le__}[op]

    def rule(value, config):
        other = _get(config, bound) if isinstance(bound, str) else bound
        if not test(float(value), float(other)):
            where = f"{_label(bound)} = {other!r}" if isinstance(bound, str) else f"{bound!r}"
            return f"must be {op} {where}"
        return None

    rule.needs = bound if isinstance(bound, str) else None
    return rule


def _one_of(*choices: str) -> Rule:
    def rule(value, config):
        return None if value in choices else f"must be one of {', '.join(choices)}"
    return rule


def _safe_name(value, config):
    if _SAFE_NAME.fullmatch(value) is None:
        return ("must be a plain file name (letters, digits, _ - ., not starting with a dot, "
                "at most 100 characters): it names results/<name>/ and <name>.nc")
    return None


def _not_empty(value, config):
    return None if value.strip() else "must not be empty"


def _increasing_positive(value, config):
    if not value:
        return "must list at least one aperture"
    if any(x <= 0 for x in value):
        return "must be positive"
    if any(b <= a for a, b in zip(value, value[1:], strict=False)):
        return "must be strictly increasing"
    return None


def _restitution(value, config):
    return None if 0.0 < value <= 1.0 else "must be in (0, 1]"


def _below_particles(value, config):
    if value >= config["bed"]["d_min_mm"]:
        return (f"must be below [bed] d_min_mm = {config['bed']['d_min_mm']!r} (a smallest "
                "fragment size above the particle sizes leaves nothing to break into)")
    return None


_below_particles.needs = "bed.d_min_mm"

#: Every key of a study configuration: ``"section.key": (kind, rule, ...)``. Kinds: ``int``
#: (a bool is not an int), ``number`` (int or float, finite), ``str``, ``bool``, ``numbers``
#: (a list of finite numbers). NaN and infinities are refused for every number.
SCHEMA: dict[str, tuple] = {
    "study.name": ("str", _safe_name),
    "study.material": ("str", _one_of(*MATERIALS)),
    "study.seed": ("int", _compare(">=", 0)),
    "study.recordings": ("str", _not_empty),
    "fit.strength_form": ("str", _one_of(*FORMS)),
    "fit.strength_method": ("str", _one_of("mle", "lsq")),
    "fit.n_boot": ("int", _compare(">=", 0)),
    "single.n_particles": ("int", _compare(">=", 1)),
    "single.platen_speed_m_s": ("number", _compare(">", 0)),
    "bed.n_particles": ("int", _compare(">=", 1)),
    "bed.d_min_mm": ("number", _compare(">", 0)),
    "bed.d_max_mm": ("number", _compare(">=", "bed.d_min_mm")),
    "bed.die_diameter_mm": ("number", _compare(">", "bed.d_max_mm")),
    "bed.compression_mm": ("number", _compare(">", 0)),
    "bed.platen_speed_m_s": ("number", _compare(">", 0)),
    "bed.compression_reference": ("str", _one_of("first_contact", "bulk_surface")),
    "bed.time_step_s": ("number", _compare(">", 0)),
    "bed.smallest_fragment_mm": ("number", _compare(">", 0), _below_particles),
    "bed.criterion": ("str", _one_of("max", "mean")),  # dem.breakage.CRITERIA (tested)
    "bed.secondary_breakage": ("bool",),
    "bed.fragment_strength_exponent": ("number", _compare(">=", 0)),
    "bed.speed_limit_m_s": ("number", _compare(">", 0)),
    "bed.output_interval_s": ("number", _compare(">=", "bed.time_step_s")),
    "bed.checkpoint_interval_s": ("number", _compare(">=", 0)),  # 0: at phase changes only
    "contact.density_kg_m3": ("number", _compare(">", 0)),
    "contact.restitution_particle": ("number", _restitution),
    "contact.restitution_wall": ("number", _restitution),
    "contact.friction_particle": ("number", _compare(">=", 0)),
    "contact.friction_wall": ("number", _compare(">=", 0)),
    "sieve.apertures_mm": ("numbers", _increasing_positive),
    "pbm.n_stages": ("int", _compare(">=", 1)),
}


def _finite(value) -> bool:
    values = value if isinstance(value, list) else [value]
    return all(math.isfinite(x) for x in values)


def validate(config: dict) -> list[str]:
    """The faults of a merged configuration, one text per fault (empty when valid).

    Each fault names its key as ``[section] key`` and shows the value found. Numbers given as
    integers are converted to float in ``config`` in place (``40`` -> ``40.0``).
    """
    faults: dict[str, str] = {}
    typed: set[str] = set()  # keys of the right kind; then: keys that obey their rules
    for key, (kind, *_rules) in SCHEMA.items():
        section, _, name = key.partition(".")
        if name not in config.get(section, {}):
            continue  # missing keys are reported by the merge
        value = _get(config, key)
        what, is_kind = _KINDS[kind]
        if not is_kind(value):
            faults[key] = f"{_label(key)}: must be {what}, got {value!r} ({type(value).__name__})"
        elif kind in ("number", "numbers") and not _finite(value):
            faults[key] = f"{_label(key)}: must be finite, got {value!r}"
        else:
            typed.add(key)
            if kind == "number":
                config[section][name] = float(value)
            elif kind == "numbers":
                config[section][name] = [float(x) for x in value]
    for key, (_kind, *rules) in SCHEMA.items():
        if key not in typed:
            continue
        for rule in rules:
            needs = getattr(rule, "needs", None)
            if needs is not None and (needs not in typed or needs in faults):
                continue  # the other key's own fault is reported; no cascade
            fault = rule(_get(config, key), config)
            if fault is not None:
                faults[key] = f"{_label(key)}: {fault}, got {_get(config, key)!r}"
                break
    return [faults[key] for key in SCHEMA if key in faults]


# -- loading --------------------------------------------------------------------------------

class _Missing:
    """The value of a key a configuration must give (the same object after a deep copy)."""

    def __deepcopy__(self, memo):
        return self

    def __repr__(self) -> str:
        return "missing"


_MISSING = _Missing()


def _skeleton() -> dict:
    """Every section and key of :data:`SCHEMA` with no value (a material without defaults)."""
    out: dict[str, dict] = {"quick": {}}
    for key in SCHEMA:
        section, _, name = key.partition(".")
        out.setdefault(section, {})[name] = _MISSING
    return out


def _merge(base: dict, override: dict, faults: list[str]) -> dict:
    out = copy.deepcopy(base)
    for section, values in override.items():
        if section not in out:
            faults.append(f"[{section}]: unknown section; known: {', '.join(sorted(out))}")
            continue
        if not isinstance(values, dict):
            faults.append(f"[{section}]: must be a table, got {values!r}")
            continue
        if section == "quick":
            out[section] = dict(values)
            continue
        for key, value in values.items():
            if key not in out[section]:
                faults.append(f"[{section}] {key}: unknown key; known: "
                              f"{', '.join(sorted(out[section]))}")
            else:
                out[section][key] = value
    return out


def _apply_quick(config: dict, faults: list[str]) -> dict:
    out = copy.deepcopy(config)
    for dotted, value in config.get("quick", {}).items():
        if dotted not in SCHEMA:
            faults.append(f"[quick] {dotted!r}: not a 'section.key' of the configuration")
            continue
        section, _, key = dotted.partition(".")
        out[section][key] = value
    return out


def _checked(config: dict, source: str, quick: bool, faults: list[str]) -> dict:
    """The configuration (quick overrides applied if ``quick``), or one error with every fault
    (``faults``: those found while reading, listed first)."""
    missing = [f"{_label(k)}: missing (no built-in defaults for material "
               f"{config['study']['material']!r}: give every key)"
               for k in SCHEMA if _get(config, k) is _MISSING]
    faults = faults + missing
    if not missing:
        faults += validate(config)
        quick_faults: list[str] = []
        fast = _apply_quick(config, quick_faults)
        faults += quick_faults
        if not quick_faults:
            faults += [f"{f} (with the [quick] overrides)" for f in validate(fast)
                       if f not in faults]
        if quick:
            config = fast
    if faults:
        n = len(faults)
        raise MultiscaleError(f"{source}: {n} fault{'s' if n > 1 else ''} in the configuration:\n"
                              + "\n".join(f"  {f}" for f in faults))
    config["study"]["quick"] = bool(quick)
    return config


def load_config(study: str | os.PathLike, quick: bool = False) -> dict:
    """The validated configuration of a built-in study name or a TOML file.

    Parameters
    ----------
    study : str or path-like
        A built-in name (``peppercorn``) or an existing ``.toml`` file.
    quick : bool
        Apply the ``[quick]`` overrides.

    Returns
    -------
    dict
        ``{section: {key: value}}`` with every key of :data:`SCHEMA` (numbers as float), plus
        ``study.quick``.

    Raises
    ------
    MultiscaleError
        Neither a built-in name nor a ``.toml`` file, invalid TOML, or a configuration with
        faults (all of them listed, one per line, under the file name).
    """
    name = os.fspath(study)
    if name in BUILTIN:
        return _checked(copy.deepcopy(BUILTIN[name]), f"built-in study {name!r}", quick, [])
    path = Path(name)
    if path.suffix.lower() != ".toml" or not path.is_file():
        raise MultiscaleError(f"{name}: neither a built-in study ({', '.join(BUILTIN)}) "
                              "nor an existing .toml file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MultiscaleError(f"{path}: invalid TOML ({exc})") from exc
    study_table = data.get("study")
    material = study_table.get("material", "peppercorn") if isinstance(study_table, dict) else None
    if isinstance(material, str) and material in BUILTIN:
        base = BUILTIN[material]
    elif isinstance(material, str) and material in MATERIALS:
        base = _skeleton()
    else:
        base = BUILTIN["peppercorn"]  # the material's own fault is reported by validate
    faults: list[str] = []
    config = _merge(base, data, faults)
    return _checked(config, os.fspath(path), quick, faults)
