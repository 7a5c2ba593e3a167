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
