"""Stopping a long study cleanly: SIGINT/SIGTERM become a stop request, not a traceback.

Inside :class:`StopRequest` (a context manager, main thread only) the first SIGINT or SIGTERM
sets a flag and creates the stop file. Simulations ask ``stop_request()`` after every event
(:class:`dem.checkpoint.Checkpointer`); on a request they finish the kernel call in progress,
write a checkpoint and raise :class:`dem.errors.RunInterrupted`. Bed realisations on dask
workers - other processes, started with SIGINT ignored (:func:`children_ignore_sigint`) so
that a terminal's Ctrl-C to the whole process group does not kill them - watch the stop file
instead (:func:`stop_file_exists`). A second signal interrupts at once
(``KeyboardInterrupt``), for a user who does not want to wait for the checkpoint.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from multiscale.errors import MultiscaleError

__all__ = ["StopRequest", "StudyInterrupted", "children_ignore_sigint", "stop_file_exists"]


class StudyInterrupted(MultiscaleError):
    """A study stopped on a signal after writing checkpoints; ``exit_code`` is 128 + signal."""

    def __init__(self, message: str, exit_code: int = 130) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class stop_file_exists:  # noqa: N801 - a picklable callable, named for what it asks
    """``stop_file_exists(path)()`` is true once ``path`` exists (a worker's stop request)."""

    def __init__(self, path: os.PathLike | str) -> None:
        self.path = os.fspath(path)

    def __call__(self) -> bool:
        return os.path.exists(self.path)


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Processes started inside the context (dask workers) ignore SIGINT.

    A Ctrl-C in a terminal goes to the whole process group; without this, each dask worker
    would die of a ``KeyboardInterrupt`` in the middle of its realisation. An ignored signal
    stays ignored across ``exec`` (and neither Python nor asyncio install a handler over an
    ignored SIGINT), so the workers keep running until they see the stop file the main
    process writes, then checkpoint and stop.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class StopRequest:
    """SIGINT/SIGTERM -> a stop request (flag and ``stop_file``) while the context is open.

    Parameters
    ----------
    stop_file : path-like, optional
        Created on the first signal, so that other processes see the request; removed on
        entry (a stale one from a killed run must not stop the next).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, stop_file: os.PathLike | str | None = None) -> None:
        self.stop_file = Path(stop_file) if stop_file is not None else None
        self.signum: int | None = None
        self._previous: dict = {}

    def __enter__(self) -> StopRequest:
        if self.stop_file is not None:
            self.stop_file.unlink(missing_ok=True)
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._previous.items():
            signal.signal(sig, old)
        self._previous.clear()
        if self.stop_file is not None:
            self.stop_file.unlink(missing_ok=True)

    def _handle(self, signum, _frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt(f"second {signal.Signals(signum).name}: stopping now")
        self.signum = signum
        if self.stop_file is not None:
            self.stop_file.parent.mkdir(parents=True, exist_ok=True)
            self.stop_file.touch()
        print(f"\n[multiscale] {signal.Signals(signum).name} received: finishing the current "
              "kernel call and writing a checkpoint (signal again to stop at once)", flush=True)

    def __call__(self) -> bool:
        """True once a signal came (or another process created the stop file)."""
        return self.signum is not None or (self.stop_file is not None
                                           and self.stop_file.exists())

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + (self.signum or signal.SIGINT)
