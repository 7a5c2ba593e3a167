"""Bed ensembles under faults: a dask worker killed (SIGKILL) in the middle of a realisation.

Either the ensemble completes - dask runs the lost realisation again, which continues from
its checkpoint - and every realisation equals the same seed run alone, bit for bit; or, when
dask may not retry, the run stops with a message naming the lost seed. No partial realisation
is ever mixed into the results."""

import os
import signal
import threading
import time

import dask
import numpy as np
import pytest
from dask.distributed import Client, LocalCluster

from dem.checkpoint import checkpoint_files, checkpoint_number
from multiscale.config import load_config
from multiscale.ensemble import run_bed, run_beds
from multiscale.errors import MultiscaleError
from multiscale.materials import get_material

MAT = get_material("peppercorn")
SEEDS = [11, 12]
pytestmark = pytest.mark.slow  # a dask cluster per test: about a minute each on 2 cores


def _config():
    config = load_config("peppercorn", quick=True)
    config["bed"].update(n_particles=60, die_diameter_mm=15.0, compression_mm=3.0,
                         checkpoint_interval_s=0.02)
    return config


def _run_in_thread(cluster, root, outcome):
    def target():
        try:
            outcome["beds"] = run_beds(_config(), MAT, MAT.strength(), MAT.breakage(), SEEDS,
                                       scheduler=cluster.scheduler_address,
                                       checkpoint_root=root)
        except Exception as exc:  # noqa: BLE001 - handed to the test thread
            outcome["error"] = exc

    thread = threading.Thread(target=target)
    thread.start()
    return thread


def _kill_a_busy_worker(cluster, root) -> int:
    """SIGKILL the worker process of the first realisation once it has two checkpoints."""
    where = root / f"bed_{SEEDS[0]}"
    deadline = time.monotonic() + 240
    files = checkpoint_files(where)
    while len(files) < 2 or checkpoint_number(files[0]) < 2:
        if time.monotonic() > deadline:
            raise AssertionError("no checkpoint appeared")
        time.sleep(0.01)
        files = checkpoint_files(where)
    with Client(cluster) as client:
        busy = [w for w, keys in client.processing().items() if keys]
        pids = client.run(os.getpid, workers=busy[:1])
    (pid,) = pids.values()
    os.kill(pid, signal.SIGKILL)
    return pid


def _run_and_kill_a_worker(root) -> dict:
    """The ensemble on a 2-worker LocalCluster, one worker SIGKILLed mid-realisation;
    returns ``{"beds": [...]}`` or ``{"error": exception}``."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster:
        outcome: dict = {}
        thread = _run_in_thread(cluster, root, outcome)
        _kill_a_busy_worker(cluster, root)
        thread.join(timeout=600)
    return outcome


def test_killed_worker_realisation_is_rerun_from_its_checkpoint(tmp_path):
    outcome = _run_and_kill_a_worker(tmp_path)
    assert "error" not in outcome, outcome.get("error")
    beds = outcome["beds"]
    assert [b.seed for b in beds] == SEEDS
    for b in beds:  # each equals the realisation run alone, in this process, uninterrupted
        alone = run_bed(_config(), MAT, MAT.strength(), MAT.breakage(), b.seed)
        for name in alone.dataset.variables:
            np.testing.assert_array_equal(b.dataset[name].values, alone.dataset[name].values,
                                          err_msg=f"seed {b.seed}: {name}")
        np.testing.assert_array_equal(b.sieve["mass_retained"].values,
                                      alone.sieve["mass_retained"].values)
        assert b.n_broken == alone.n_broken


def test_lost_realisation_stops_with_a_clear_message(tmp_path):
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        outcome = _run_and_kill_a_worker(tmp_path)
    assert "beds" not in outcome  # nothing partial is returned
    err = outcome["error"]
    assert isinstance(err, MultiscaleError)
    assert "was lost" in str(err) and "--resume" in str(err)
    assert any(f"seed {s}" in str(err) for s in SEEDS)
