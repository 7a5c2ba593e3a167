"""Progress of long runs: a tqdm bar on a terminal, a plain line every few seconds in a log.

Where standard error is not a terminal (a log file, CI, ``nohup``), a carriage-return bar
turns into one unreadable line of thousands of updates; :func:`progress_bar` then prints
``desc: 45 % (12000/26000 step, 3.2 s)`` at most every ``interval`` seconds, and a last line
when it closes.
"""

from __future__ import annotations

import sys
import time

__all__ = ["progress_bar"]


class _LineProgress:
    """The tqdm methods the package uses (``update``, ``close``, context manager)."""

    def __init__(self, total: int | None, desc: str, unit: str, interval: float, stream):
        self.total, self.desc, self.unit = total, desc, unit
        self.n = 0
        self.interval = interval
        self.stream = stream
        self.start = self.last = time.monotonic()

    def _line(self) -> str:
        elapsed = time.monotonic() - self.start
        if self.total:
            return (f"{self.desc}: {100.0 * self.n / self.total:.0f} % ({self.n}/{self.total} "
                    f"{self.unit}, {elapsed:.1f} s)")
        return f"{self.desc}: {self.n} {self.unit} ({elapsed:.1f} s)"

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self.last >= self.interval:
            self.last = now
            print(self._line(), file=self.stream, flush=True)

    def close(self) -> None:
        if time.monotonic() - self.start >= self.interval:
            print(self._line() + " done", file=self.stream, flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self):  # pragma: no cover - the package iterates through tqdm_iter
        raise TypeError("use progress_iter for iterables")


def progress_bar(total: int | None, desc: str, unit: str = "it", interval: float = 5.0,
                 stream=None, **tqdm_options):
    """A tqdm bar when ``stream`` (standard error) is a terminal, else a line printer."""
    stream = sys.stderr if stream is None else stream
    if getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=stream, **tqdm_options)
    return _LineProgress(total, desc, unit, interval, stream)


def progress_iter(iterable, total: int | None, desc: str, unit: str = "it",
                  interval: float = 5.0, stream=None, **tqdm_options):
    """Iterate with progress: tqdm on a terminal, a line every ``interval`` s otherwise."""
    bar = progress_bar(total, desc, unit, interval, stream, **tqdm_options)
    try:
        for item in iterable:
            yield item
            bar.update(1)
    finally:
        bar.close()
