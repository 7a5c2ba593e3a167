"""The stop request: the first SIGINT/SIGTERM sets the flag and writes the stop file (for
dask workers), a second one interrupts at once; handlers and the file are gone afterwards."""

import os
import signal

import pytest

from multiscale.interrupt import StopRequest, stop_file_exists


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_first_signal_requests_a_stop_second_interrupts(tmp_path, sig):
    stop_file = tmp_path / "checkpoints" / "STOP"
    stop_file.parent.mkdir()
    stop_file.touch()  # stale, from a killed run: must not stop the next one
    before = signal.getsignal(sig)
    with StopRequest(stop_file) as stop:
        assert not stop() and not stop_file.exists()
        os.kill(os.getpid(), sig)
        assert stop() and stop_file.exists()
        assert stop_file_exists(stop_file)()  # what a worker process sees
        assert stop.exit_code == 128 + sig
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), sig)
    assert signal.getsignal(sig) is before
    assert not stop_file.exists()


def test_another_process_can_request_the_stop(tmp_path):
    stop_file = tmp_path / "STOP"
    with StopRequest(stop_file) as stop:
        assert not stop()
        stop_file.touch()
        assert stop()
