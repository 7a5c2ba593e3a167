"""The package's own error types.

Every fault the package detects in user input is raised as a :class:`MultiscaleError`
(a :class:`ValueError`), so that callers and fuzz tests can tell our diagnostics from
bugs. Faults in recording files are :class:`RecordingError`, which names the file,
the line (1-based, counting the header and ``#`` metadata lines) and the fault.
"""

from __future__ import annotations

import os


class MultiscaleError(ValueError):
    """A fault in the input to the package (bad parameter, bad data, impossible fit)."""


class RecordingError(MultiscaleError):
    """A fault in a recording file.

    Parameters
    ----------
    path : str or os.PathLike
        The file the fault is in.
    line : int or None
        1-based line number in the file, or ``None`` when the fault is not on one line
        (missing column, too few tests, ...).
    fault : str
        What is wrong, in words a user can act on.
    """

    def __init__(self, path: str | os.PathLike, line: int | None, fault: str) -> None:
        self.path = os.fspath(path)
        self.line = line
        self.fault = fault
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {fault}")
