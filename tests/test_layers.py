"""Layering: the comminution functions know nothing of the engines; the engines know nothing of
the science layer nor of each other. Each import runs in a fresh interpreter, so that modules
imported by other tests cannot hide a dependency."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_LOADED = """
import importlib, json, pkgutil, sys
package = importlib.import_module(sys.argv[1])
for info in pkgutil.walk_packages(package.__path__, sys.argv[1] + "."):
    importlib.import_module(info.name)
print(json.dumps(sorted({m.split(".")[0] for m in sys.modules})))
"""


def _top_level_modules_after_import(package: str) -> set[str]:
    """Top-level module names loaded by importing ``package`` and all its submodules."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    out = subprocess.run([sys.executable, "-c", _LOADED, package], env=env, cwd=ROOT,
                         check=True, capture_output=True, text=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_comminution_does_not_import_the_engines():
    loaded = _top_level_modules_after_import("multiscale.comminution")
    assert "multiscale" in loaded
    assert "dem" not in loaded
    assert "pbm" not in loaded


@pytest.mark.parametrize("package, forbidden", [("dem", {"multiscale", "pbm"}),
                                                ("pbm", {"multiscale", "dem"})])
def test_engines_do_not_import_the_science_layer_nor_each_other(package, forbidden):
    loaded = _top_level_modules_after_import(package)
    assert package in loaded
    assert not loaded & forbidden


def test_numba_options_are_the_same_in_both_layers():
    from dem._jit import JIT_OPTIONS as dem_options
    from multiscale._jit import JIT_OPTIONS as multiscale_options

    assert multiscale_options == dem_options
