"""Study configurations: the shipped TOML equals the built-in defaults; bad files are refused."""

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
