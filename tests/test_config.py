"""Study configurations: the shipped TOML equals the built-in defaults; bad files are refused;
archives and configurations are data (nothing read from them is unpickled or executed)."""

import os
import tomllib
from pathlib import Path

import pytest

from multiscale.config import BUILTIN, load_config
from multiscale.errors import MultiscaleError

STUDIES = Path(__file__).resolve().parents[1] / "studies"


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_shipped_toml_equals_builtin(name):
    data = tomllib.loads((STUDIES / f"{name}.toml").read_text(encoding="utf-8"))
    assert data == BUILTIN[name]
    assert load_config(STUDIES / f"{name}.toml") == load_config(name)


def test_quick_overrides_apply():
    quick = load_config("peppercorn", quick=True)
    assert quick["bed"]["n_particles"] == BUILTIN["peppercorn"]["quick"]["bed.n_particles"]
    assert quick["study"]["quick"] is True
    assert load_config("peppercorn")["study"]["quick"] is False


def test_unknown_keys_and_files_are_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[bed]\nn_partikles = 10\n')
    with pytest.raises(MultiscaleError, match="n_partikles"):
        load_config(bad)
    bad.write_text('[bed\n')
    with pytest.raises(MultiscaleError, match="invalid TOML"):
        load_config(bad)
    with pytest.raises(MultiscaleError, match="neither a built-in"):
        load_config(tmp_path / "missing.toml")


# -- archives and configurations are data: nothing in them is ever executed ---------------

PACKAGES = [Path(__file__).resolve().parents[1] / name for name in ("multiscale", "dem", "pbm")]
_UNSAFE_MODULES = {"pickle", "_pickle", "cPickle", "cloudpickle", "dill", "marshal", "shelve",
                   "joblib"}
_UNSAFE_CALLS = {"eval", "exec", "compile", "__import__"}


def _unsafe(source: str) -> list[str]:
    """Lines of ``source`` that deserialise or execute code: unsafe imports and calls."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.Import):
            found += [f"{line}: import {a.name}" for a in node.names
                      if a.name.split(".")[0] in _UNSAFE_MODULES]
        elif isinstance(node, ast.ImportFrom):
            root = (node.module or "").split(".")[0]
            if root in _UNSAFE_MODULES or (
                    root == "yaml" and {a.name for a in node.names} & {"load", "unsafe_load"}):
                found.append(f"{line}: from {node.module} import ...")
        elif isinstance(node, ast.Call):
            func = node.func
            if isinstance(func, ast.Name) and func.id in _UNSAFE_CALLS:
                found.append(f"{line}: {func.id}()")
            elif isinstance(func, ast.Attribute):
                owner = func.value.id if isinstance(func.value, ast.Name) else None
                if owner == "builtins" and func.attr in _UNSAFE_CALLS:
                    found.append(f"{line}: builtins.{func.attr}()")
                elif owner == "yaml" and func.attr in ("load", "unsafe_load", "full_load"):
                    found.append(f"{line}: yaml.{func.attr}()")
                elif func.attr == "read_pickle":
                    found.append(f"{line}: {func.attr}()")
                elif owner in ("np", "numpy") and func.attr == "load" and any(
                        k.arg == "allow_pickle" and not (isinstance(k.value, ast.Constant)
                                                         and k.value.value is False)
                        for k in node.keywords):
                    found.append(f"{line}: {owner}.load(allow_pickle=...)")
    return found


def test_the_scanner_finds_every_unsafe_pattern():
    snippets = ["import pickle", "import cloudpickle as cp", "from marshal import loads",
                "import shelve", "eval('1')", "exec('x = 1')", "compile('1', 'f', 'eval')",
                "__import__('os')", "np.load('a.npy', allow_pickle=True)",
                "numpy.load(f, allow_pickle=flag)", "yaml.load(text)",
                "from yaml import load", "builtins.exec('1')", "pd.read_pickle('x')"]
    for snippet in snippets:
        assert len(_unsafe(snippet)) == 1, snippet
    safe = ["import json", "re.compile('x')", "np.load('a.npy')",
            "np.load('a.npy', allow_pickle=False)", "yaml.safe_load(text)", "tomllib.loads(s)"]
    for snippet in safe:
        assert _unsafe(snippet) == [], snippet


def test_package_sources_never_unpickle_nor_execute():
    """No pickle/marshal/shelve, eval/exec/compile/__import__, np.load(allow_pickle) or
    yaml.load anywhere in multiscale/, dem/ and pbm/: archives and configurations are data.

    dask.distributed pickles tasks and results between the processes of an ensemble: that is
    its transport between our own processes, not a reading of the user's files.
    """
    sources = [p for package in PACKAGES for p in sorted(package.rglob("*.py"))]
    assert len(sources) > 30
    faults = {os.fspath(p): _unsafe(p.read_text(encoding="utf-8")) for p in sources}
    assert {k: v for k, v in faults.items() if v} == {}


def test_archive_attributes_holding_code_come_back_as_plain_strings(tmp_path, monkeypatch):
    import numpy as np
    import xarray as xr

    from multiscale.archive import provenance, read_archive, write_archive

    monkeypatch.chdir(tmp_path)
    code = {
        "import": "__import__('os').system('touch pwned')",
        "lambda": "(lambda: open('pwned', 'w'))()",
        "pickle": "cos\nsystem\n(S'touch pwned'\ntR.",
        "json": '{"__class__": "os.system", "args": ["touch pwned"]}',
    }
    ds = xr.Dataset({"force": ("test", np.arange(3.0), dict(code))}, attrs=dict(code))
    path = write_archive({"fits/strength": ds}, tmp_path / "run.nc",
                         {**code, **provenance({"study": {"name": "x"}}, seed=1)})
    groups, attrs = read_archive(path)
    for got in (attrs, groups["fits/strength"].attrs, groups["fits/strength"]["force"].attrs):
        for key, text in code.items():
            assert type(got[key]) is str and got[key] == text
    assert type(attrs["configuration"]) is str  # JSON text, parsed only by whoever wants it
    assert not (tmp_path / "pwned").exists()
