"""Study configurations: TOML files under ``studies/`` and the built-in defaults.

A configuration is a two-level mapping (``[section] key = value``) in the units its keys name.
``multiscale study NAME`` takes the built-in configuration ``NAME`` (the same values as
``studies/NAME.toml``, checked by the tests); ``multiscale study FILE.toml`` reads a file whose
sections override the built-in defaults of its ``study.material``. The ``[quick]`` table holds
dotted overrides (``"bed.n_particles" = 120``) applied by ``--quick``.
"""

from __future__ import annotations

import copy
import os
import tomllib
from pathlib import Path

from multiscale.errors import MultiscaleError

__all__ = ["BUILTIN", "load_config"]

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
                "checkpoint_interval_s": 0.02},
        "contact": {"density_kg_m3": 1200.0, "restitution_particle": 0.3,
                    "restitution_wall": 0.5, "friction_particle": 0.5, "friction_wall": 0.5},
        "sieve": {"apertures_mm": [1.18, 1.7, 2.36, 2.8, 3.35, 4.0, 4.75, 5.6]},
        "pbm": {"n_stages": 200},
        "quick": {"single.n_particles": 4, "bed.n_particles": 120, "bed.die_diameter_mm": 25.0,
                  "bed.compression_mm": 4.0, "fit.n_boot": 50},
    },
}


def _merge(base: dict, override: dict, source: str) -> dict:
    out = copy.deepcopy(base)
    for section, values in override.items():
        if not isinstance(values, dict):
            raise MultiscaleError(f"{source}: [{section}] must be a table")
        if section not in out:
            raise MultiscaleError(f"{source}: unknown section [{section}]; known: "
                                  f"{', '.join(sorted(out))}")
        if section == "quick":
            out[section] = dict(values)
            continue
        for key, value in values.items():
            if key not in out[section]:
                raise MultiscaleError(f"{source}: unknown key {section}.{key}; known: "
                                      f"{', '.join(sorted(out[section]))}")
            out[section][key] = value
    return out


def _apply_quick(config: dict) -> dict:
    out = copy.deepcopy(config)
    for dotted, value in config.get("quick", {}).items():
        section, _, key = dotted.partition(".")
        if section not in out or key not in out[section]:
            raise MultiscaleError(f"[quick]: unknown key {dotted!r}")
        out[section][key] = value
    out["study"]["quick"] = True
    return out


def load_config(study: str | os.PathLike, quick: bool = False) -> dict:
    """The configuration of a built-in study name or a TOML file.

    Parameters
    ----------
    study : str or path-like
        A built-in name (``peppercorn``) or a ``.toml`` file.
    quick : bool
        Apply the ``[quick]`` overrides.
    """
    name = os.fspath(study)
    if name in BUILTIN:
        config = copy.deepcopy(BUILTIN[name])
    else:
        path = Path(name)
        if not path.is_file():
            raise MultiscaleError(f"{name}: neither a built-in study ({', '.join(BUILTIN)}) "
                                  "nor a TOML file")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise MultiscaleError(f"{path}: invalid TOML ({exc})") from exc
        material = data.get("study", {}).get("material", "peppercorn")
        if material not in BUILTIN:
            raise MultiscaleError(f"{path}: no built-in defaults for material {material!r}")
        config = _merge(BUILTIN[material], data, os.fspath(path))
    config["study"].setdefault("quick", False)
    return _apply_quick(config) if quick else config
