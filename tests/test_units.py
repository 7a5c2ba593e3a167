"""The unit table of :mod:`multiscale.units` equals pint's answers, and spares pint's import."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from multiscale import units

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("text", sorted(units._KNOWN))
def test_known_unit_is_pints_answer(text):
    """Every row of the table: the same dimension, scale, offset (bit for bit) and SI name."""
    by_pint = units._pint_unit(text, text)
    assert by_pint is not None, text
    assert units._KNOWN[text] == (by_pint.dimension, by_pint.scale, by_pint.offset,
                                  by_pint.si)


def test_every_suffix_symbol_is_known():
    """A column-name suffix never needs pint."""
    missing = {s for s in units.SUFFIX_SYMBOLS if units._normalise(s) not in units._KNOWN}
    assert not missing


@pytest.mark.parametrize("text", ["(mm)", " kN ", "[°C]", "µm", "%", "sec", "(/s)"])
def test_written_forms_keep_their_text_and_match_pint(text):
    unit = units.parse_unit(text)
    by_pint = units._pint_unit(units._normalise(text), text)
    assert unit == by_pint
    assert unit.text == text.strip().strip("()[]{}").strip()


def test_unknown_units_still_go_to_pint():
    unit = units.parse_unit("kN/cm")
    assert unit is not None and unit.dimension == "stiffness" and unit.scale == 1e5
    assert units.parse_unit("bananas") is None


def test_reading_a_folder_of_common_units_builds_no_pint_registry():
    """(xarray itself imports pint, to check whether arrays are pint quantities; the registry,
    the larger cost, is built only for a unit outside the table.)"""
    code = ("import sys; from pathlib import Path; "
            "from multiscale.recordings import read_recording_folder; "
            "from multiscale import units; "
            "read_recording_folder(Path(sys.argv[1])); "
            "print(units._registry.cache_info().currsize)")
    folder = REPO / "multiscale" / "data" / "recordings" / "peppercorn"
    out = subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True,
                         text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == "0"
