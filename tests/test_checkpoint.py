"""DEM checkpoints: a run resumed from any checkpoint - after an in-process stop request or a
SIGKILL of the process - ends bit-identical to an uninterrupted run; checkpoints do not change
the run; a checkpoint of another run or a damaged file is refused or skipped."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dem.breakage import BreakageModel
from dem.checkpoint import (
    Checkpointer,
    checkpoint_files,
    checkpoint_number,
    load_checkpoint,
    newest_checkpoint,
)
from dem.contact import ContactModel
from dem.errors import CheckpointError, RunInterrupted
from dem.scenarios import bed
from multiscale.comminution.strength import Logistic
from multiscale.materials import get_material

MAT = get_material("peppercorn")
BED = dict(n_particles=60, cylinder_radius=0.0075, compression=3e-3, seed=3,
           record_contacts=True, speed_limit=50.0, output_interval=2.5e-4)
INTERVAL = 0.02
SCRIPT = f"""
import sys
sys.path.insert(0, {os.fspath(Path(__file__).parent)!r})
from test_checkpoint import run_bed
from dem.checkpoint import Checkpointer
run_bed(Checkpointer(sys.argv[1], interval={INTERVAL}))
"""


#: Peppercorn's strength distribution at half its median: this small bed's platen force peaks
#: at ~25 N, close to peppercorn's weakest spheres, so with the full strengths whether any
#: sphere breaks hung on the last bits of the run (none did on one machine); at half, the
#: break comes at ~16 N
STRENGTH = Logistic(0.5 * MAT.strength().a, MAT.strength().b)


def run_bed(checkpoint=None, resume=None, **over):
    model = BreakageModel(STRENGTH, MAT.breakage(), d_min=1e-3, criterion="max", seed=5,
                          secondary=True, fragment_size_exponent=2.0)
    kw = dict(BED, contact=ContactModel(particle=MAT.elastic()), **over)
    return bed(breakage=model, checkpoint=checkpoint, resume=resume, progress=False, **kw)


def assert_same_run(a, b):
    """Every variable of the result and of the contact statistics identical (bit for bit);
    attrs too, apart from CPU/wall timings."""
    (ds_a, sim_a), (ds_b, sim_b) = a, b
    for x, y in ((ds_a, ds_b), (sim_a.contact_statistics(), sim_b.contact_statistics())):
        assert set(x.variables) == set(y.variables)
        for name in x.variables:
            np.testing.assert_array_equal(x[name].values, y[name].values, err_msg=name)
    timing = {k for k in ds_a.attrs if k.endswith("_kernel_s") or k.endswith("_seconds")}
    assert {k: v for k, v in ds_a.attrs.items() if k not in timing} == \
        {k: v for k, v in ds_b.attrs.items() if k not in timing}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run with checkpoints (and its number of events), the same run
    without any checkpoints."""
    count = {"events": 0}

    def never():
        count["events"] += 1
        return False

    ck = Checkpointer(tmp_path_factory.mktemp("ref"), interval=INTERVAL, stop_requested=never)
    return run_bed(ck), run_bed(), ck, count["events"]


def test_checkpoints_do_not_change_the_run(reference):
    with_ck, without, ck, _ = reference
    assert len(ck.written) >= 5  # periodic + settled + compressed
    assert with_ck[0].attrs["n_broken"] > 0  # break events are part of what is compared
    assert_same_run(with_ck, without)
    assert load_checkpoint(checkpoint_files(ck.directory)[0]).phase == "compressed"


@pytest.mark.parametrize("when", [0.05, 0.7, 1.0])
def test_stop_request_then_resume_is_bit_identical(reference, tmp_path, when):
    """Stop in settling, in compression and after the last event; resume in a fresh
    simulation."""
    count = {"events": 0}
    stop_after = max(1, round(when * reference[3]))

    def stop():
        count["events"] += 1
        return count["events"] == stop_after

    with pytest.raises(RunInterrupted) as info:
        run_bed(Checkpointer(tmp_path, interval=INTERVAL, stop_requested=stop))
    assert Path(info.value.checkpoint).is_file()
    saved = newest_checkpoint(tmp_path)
    assert saved.path == Path(info.value.checkpoint)
    resumed = run_bed(Checkpointer(tmp_path, interval=INTERVAL), resume=saved)
    assert_same_run(reference[0], resumed)


def test_resume_from_the_settled_checkpoint_is_bit_identical(reference, tmp_path):
    """The checkpoint written between settling and compression (phase 'settled', no output
    event pending) resumes: it raised KeyError 'compress' until 2026-12-20, found when a
    machine's timing made it the newest checkpoint of a killed study."""
    run_bed(Checkpointer(tmp_path, interval=INTERVAL, keep=1000))
    settled = [load_checkpoint(f) for f in checkpoint_files(tmp_path)]
    settled = [c for c in settled if c.phase == "settled"]
    assert len(settled) == 1
    resumed = run_bed(Checkpointer(tmp_path / "resumed", interval=INTERVAL), resume=settled[0])
    assert_same_run(reference[0], resumed)


def _kill_when(directory: Path, n_files: int, proc) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        files = checkpoint_files(directory)
        if files and checkpoint_number(files[0]) >= n_files:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return
        if proc.poll() is not None:
            raise AssertionError("the run ended before it could be killed")
        time.sleep(0.005)
    raise AssertionError("no checkpoint appeared")


@pytest.mark.parametrize("kill_after", [2, 9])
def test_sigkill_then_resume_is_bit_identical(reference, tmp_path, kill_after):
    """SIGKILL the process (no chance to clean up) after its n-th checkpoint: the newest
    checkpoint on disk is complete, and the resumed run equals the uninterrupted one."""
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT, os.fspath(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _kill_when(tmp_path, kill_after, proc)
    assert proc.returncode == -signal.SIGKILL
    saved = newest_checkpoint(tmp_path)
    assert saved is not None and saved.number >= kill_after
    resumed = run_bed(Checkpointer(tmp_path, interval=INTERVAL), resume=saved)
    assert_same_run(reference[0], resumed)


def test_damaged_newest_checkpoint_is_skipped(reference, tmp_path):
    files = checkpoint_files(reference[2].directory)
    good = tmp_path / "ckpt_000001.nc"
    good.write_bytes(files[1].read_bytes())
    bad = tmp_path / "ckpt_000002.nc"
    bad.write_bytes(files[0].read_bytes()[:5000])  # a truncated copy (e.g. a broken disk)
    with pytest.warns(UserWarning, match="ckpt_000002"):
        saved = newest_checkpoint(tmp_path)
    assert saved.path == good
    with pytest.raises(CheckpointError, match="ckpt_000002"):
        load_checkpoint(bad)


def test_checkpoint_of_another_run_is_refused(reference):
    saved = load_checkpoint(checkpoint_files(reference[2].directory)[-1])
    with pytest.raises(CheckpointError, match="seed"):
        run_bed(resume=saved, seed=4)


def test_damaged_numbers_are_caught_by_the_checksums(reference, tmp_path):
    """One flipped bit in the stored particle state (the first particle's row of the packed
    float array, found in the file by its bytes) makes the checkpoint unreadable - it is never
    resumed with wrong numbers."""
    source = checkpoint_files(reference[2].directory)[0]
    raw = bytearray(source.read_bytes())
    row = load_checkpoint(source).ds["p_float"].values[0].tobytes()  # x, v, ... of particle 0
    at = raw.find(row)
    assert at > 0  # the data are stored uncompressed, so their bytes are in the file
    raw[at + 6] ^= 0x08  # a bit of its x coordinate
    damaged = tmp_path / "ckpt_000001.nc"
    damaged.write_bytes(raw)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(damaged)


#: A checkpoint of format 1, which also saved the pair list's constants (``s_pair_c``):
#: written at 0490f6e by ``run_bed(Checkpointer(d, interval=INTERVAL))``, the first one
#: (settling, t = 0.02 s).
FORMAT_1 = Path(__file__).parent / "data" / "checkpoints" / "format1_bed60_settling.nc"


def test_format_1_checkpoint_resumes_as_without_the_pair_constants(tmp_path):
    """Format 2 dropped the pair constants: a format-1 file still resumes, to the run of the
    same file with that array removed (what format 2 saves), breaks and all."""
    import xarray as xr

    with xr.open_dataset(FORMAT_1) as ds:
        ds = ds.load()
    assert ds.attrs["checkpoint_format"] == 1 and "s_pair_c" in ds
    stripped = ds.drop_vars("s_pair_c")
    stripped.attrs["checkpoint_format"] = 2
    stripped.to_netcdf(tmp_path / "ckpt_000001.nc")
    old = run_bed(Checkpointer(tmp_path / "a", interval=INTERVAL),
                  resume=load_checkpoint(FORMAT_1))
    new = run_bed(Checkpointer(tmp_path / "b", interval=INTERVAL),
                  resume=load_checkpoint(tmp_path / "ckpt_000001.nc"))
    assert old[0].attrs["n_broken"] > 0
    assert_same_run(old, new)


def test_checkpoints_keep_the_wall_histories_particle_major():
    """The engine keeps wall k's history of particle p at row k cap + p; a checkpoint at row
    p W + k, as formats 1 and 2 were written, and reading puts it back."""
    from dem.checkpoint import _particle_major, _wall_major

    n_walls, cap = 3, 7
    history = np.random.default_rng(4).normal(size=(n_walls, cap, 3))
    disk = _particle_major(history)
    assert disk.shape == (cap * n_walls, 3)
    for p in range(cap):
        for k in range(n_walls):
            assert np.array_equal(disk[p * n_walls + k], history[k, p])
    assert np.array_equal(_wall_major(disk, n_walls), history.reshape(-1, 3))


def test_unknown_checkpoint_format_is_refused(tmp_path):
    import xarray as xr

    with xr.open_dataset(FORMAT_1) as ds:
        ds = ds.load()
    ds.attrs["checkpoint_format"] = 3
    ds.to_netcdf(tmp_path / "ckpt_000001.nc")
    with pytest.raises(CheckpointError, match="checkpoint format 3, this version reads 1 and 2"):
        load_checkpoint(tmp_path / "ckpt_000001.nc")
