"""`multiscale study --resume`: a study killed (SIGKILL) or stopped (SIGINT/SIGTERM) and then
resumed leaves the same archive as an uninterrupted run, apart from provenance timestamps and
CPU timings; a stopped run leaves no archive, says how to resume and exits 128 + signal."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from dem.checkpoint import checkpoint_files, checkpoint_number

STUDY = ["-m", "multiscale.cli", "study", "peppercorn", "--quick"]
SEED = 20261212
#: Attributes that are provenance or clock readings, not results: the creation time and CPU
#: timings differ between any two runs, the git revision between runs of different commits.
CLOCK = ("created", "kernel_s", "seconds", "git_revision")


def _study(out: Path, *extra: str) -> subprocess.Popen:
    """The quick study in a process group of its own (as a terminal would start it)."""
    return subprocess.Popen([sys.executable, *STUDY, "--output", os.fspath(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=600)
    return proc.returncode, out, err


def assert_same_archive(a: Path, b: Path) -> None:
    ta, tb = xr.open_datatree(a), xr.open_datatree(b)
    groups = [node.path for node in ta.subtree]
    assert groups == [node.path for node in tb.subtree]
    for g in groups:
        x, y = ta[g].to_dataset(), tb[g].to_dataset()
        assert set(x.variables) == set(y.variables), g
        for name in x.variables:
            np.testing.assert_array_equal(x[name].values, y[name].values, err_msg=f"{g}/{name}")
        keep = [k for k in x.attrs if not any(k.endswith(c) for c in CLOCK)]
        assert {k: x.attrs[k] for k in keep} == {k: y.attrs.get(k) for k in keep}, g


def _wait_for_checkpoint(out: Path, number: int, proc: subprocess.Popen) -> None:
    where = out / "checkpoints" / f"bed_{SEED}"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        files = checkpoint_files(where)
        if files and checkpoint_number(files[0]) >= number:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the study ended before checkpoint {number}: "
                                 f"{proc.stderr.read()}")
        time.sleep(0.01)
    raise AssertionError("no checkpoint appeared")


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference")
    code, _, err = _finish(_study(out))
    assert code == 0, err
    assert not (out / "checkpoints").exists()  # removed once the archive holds everything
    return out / "peppercorn_quick.nc"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_checkpoints_and_resume_gives_the_same_archive(reference, tmp_path, sig):
    proc = _study(tmp_path)
    _wait_for_checkpoint(tmp_path, 1, proc)
    proc.send_signal(sig)
    code, _, err = _finish(proc)
    assert code == 128 + sig, err
    assert "--resume" in err and "Traceback" not in err
    assert not (tmp_path / "peppercorn_quick.nc").exists()
    assert not any(p.name.endswith(".tmp") for p in tmp_path.rglob("*"))
    assert checkpoint_files(tmp_path / "checkpoints" / f"bed_{SEED}")
    code, out, err = _finish(_study(tmp_path, "--resume"))
    assert code == 0, err
    assert "resuming" in out
    assert_same_archive(reference, tmp_path / "peppercorn_quick.nc")


@pytest.mark.slow
@pytest.mark.parametrize("after", [1, 3, 5])
def test_sigkill_at_several_points_then_resume(reference, tmp_path, after):
    """Killed while settling (1), while compressing (3) and after the bed (5: the last
    checkpoint, 'compressed'): the resumed study's archive equals the uninterrupted one."""
    proc = _study(tmp_path)
    _wait_for_checkpoint(tmp_path, after, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    code, _, err = _finish(_study(tmp_path, "--resume"))
    assert code == 0, err
    assert_same_archive(reference, tmp_path / "peppercorn_quick.nc")


def test_without_resume_old_checkpoints_are_discarded(reference, tmp_path):
    stale = tmp_path / "checkpoints" / f"bed_{SEED}" / "ckpt_000007.nc"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"not a checkpoint")
    code, out, err = _finish(_study(tmp_path))
    assert code == 0, err
    assert "removed the checkpoints of an earlier" in out
    assert_same_archive(reference, tmp_path / "peppercorn_quick.nc")


@pytest.mark.slow
def test_sigint_stops_dask_realisations_and_resume_gives_the_same_archive(tmp_path):
    """With --realisations 2 the beds run in dask worker processes. The SIGINT goes to the
    whole process group, as a terminal's Ctrl-C does; the workers ignore it and stop at the
    stop file the main process writes, each after a checkpoint."""
    ref = tmp_path / "reference"
    code, _, err = _finish(_study(ref, "--realisations", "2"))
    assert code == 0, err
    run = tmp_path / "run"
    proc = _study(run, "--realisations", "2")
    _wait_for_checkpoint(run, 1, proc)
    os.killpg(proc.pid, signal.SIGINT)
    code, _, err = _finish(proc)
    assert code == 130, err
    assert "realisation(s) stopped on request" in err and "--resume" in err
    assert "Traceback" not in err  # a stop is not a failed task
    assert not (run / "peppercorn_quick.nc").exists()
    code, _, err = _finish(_study(run, "--realisations", "2", "--resume"))
    assert code == 0, err
    assert_same_archive(ref / "peppercorn_quick.nc", run / "peppercorn_quick.nc")
