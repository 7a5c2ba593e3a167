"""Error types of the DEM engine.

Every failure the engine can detect is raised as a subclass of :class:`DemError`, with a
message that says what happened and what to change.
"""

from __future__ import annotations


class DemError(Exception):
    """Base class of all errors raised by :mod:`dem`."""


class DemInputError(DemError, ValueError):
    """Invalid user input (a parameter, an array shape, a geometry)."""


class TimeStepError(DemInputError):
    """The time step is too large for a stable integration of the stiffest contact."""


class InstabilityError(DemError):
    """The integration became unstable during a run (energy blow-up or overlap too large)."""


class EscapeError(DemError):
    """A particle left the container (or the neighbour-search box)."""


class EventError(DemError):
    """An event handler of the scheduler failed; the original error is chained."""


class RunInterrupted(DemError):
    """A run stopped on request (SIGINT/SIGTERM or a stop file) after writing a checkpoint.

    Attributes
    ----------
    checkpoint : pathlib.Path
        The checkpoint written when the run stopped (resume from it).
    time : float
        Simulated time of that checkpoint (s).
    """

    def __init__(self, message: str, checkpoint=None, time: float = float("nan")):
        super().__init__(message, checkpoint, time)  # all in args: survives pickling (dask)
        self.checkpoint = checkpoint
        self.time = time

    def __str__(self) -> str:
        return str(self.args[0])


class CheckpointError(DemError):
    """A checkpoint cannot be read, or belongs to a different run."""
