"""A small discrete-event scheduler (SimPy-style).

The queue is a heap of ``(time, priority, seq, event)`` with ``seq = itertools.count()``, so
events at the same time run by priority and then in the order they were scheduled - always the
same order. :meth:`Scheduler.step` pops and runs one event; a handler that raises stops the run
with :class:`~dem.errors.EventError` chained to the original error (never silently dropped).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from dem.errors import EventError

#: Priorities at equal times (smaller runs first).
BREAK, CONTROL, OUTPUT, STOP = 0, 1, 2, 3


@dataclass(eq=False)
class Event:
    """A scheduled callback ``handler(event)``; ``data`` is free for the handler."""

    time: float
    handler: Callable[[Event], None]
    priority: int = OUTPUT
    name: str = ""
    data: dict = field(default_factory=dict)
    cancelled: bool = False


class Scheduler:
    """Heap of timed events; ``now`` is the time of the last event run."""

    def __init__(self) -> None:
        self._queue: list = []
        self._seq = itertools.count()
        self.now = 0.0

    def schedule(self, time: float, handler: Callable[[Event], None], priority: int = OUTPUT,
                 name: str = "", **data) -> Event:
        """Schedule ``handler`` at ``time`` (>= now). Returns the :class:`Event`."""
        if not time >= self.now or math.isnan(time):
            raise EventError(f"event {name!r} at t={time} is before now={self.now}")
        ev = Event(float(time), handler, priority, name, dict(data))
        heapq.heappush(self._queue, (ev.time, priority, next(self._seq), ev))
        return ev

    def cancel(self, event: Event) -> None:
        """Mark ``event`` so that it is skipped."""
        event.cancelled = True

    def _drop_cancelled(self) -> None:
        while self._queue and self._queue[0][3].cancelled:
            heapq.heappop(self._queue)

    def peek(self) -> float:
        """Time of the next event, ``inf`` if none."""
        self._drop_cancelled()
        return self._queue[0][0] if self._queue else math.inf

    def __len__(self) -> int:
        self._drop_cancelled()
        return sum(1 for item in self._queue if not item[3].cancelled)

    def has_pending(self, priority: int) -> bool:
        """Whether an event of ``priority`` (``BREAK``, ``CONTROL``, ...) waits to run."""
        return any(item[1] == priority and not item[3].cancelled for item in self._queue)

    def step(self) -> Event:
        """Pop and run the next event; a failing handler raises :class:`EventError`."""
        self._drop_cancelled()
        if not self._queue:
            raise EventError("no event scheduled")
        time, _prio, _seq, ev = heapq.heappop(self._queue)
        self.now = time
        try:
            ev.handler(ev)
        except EventError:
            raise
        except Exception as exc:  # noqa: BLE001 - re-raised with context
            raise EventError(f"event {ev.name!r} at t={time:.9g} s failed: {exc}") from exc
        return ev

    def snapshot(self, exclude: tuple[str, ...] = ()) -> tuple[list[tuple], int]:
        """The pending events as data, for a checkpoint: ``([(time, priority, seq, name,
        data), ...], next_seq)`` in queue order, cancelled events and names in ``exclude``
        left out. The handlers are not data; :meth:`restore` takes them by name."""
        entries = [(t, prio, seq, ev.name, dict(ev.data))
                   for t, prio, seq, ev in sorted(self._queue, key=lambda e: e[:3])
                   if not ev.cancelled and ev.name not in exclude]
        next_seq = next(self._seq)
        self._seq = itertools.count(next_seq)  # peeking must not change later numbers
        return entries, next_seq

    def restore(self, now: float, entries: list[tuple], next_seq: int,
                handlers: dict[str, Callable[[Event], None]]) -> None:
        """Replace the queue by ``entries`` of :meth:`snapshot` (same times, priorities and
        sequence numbers, so ties run in the same order), each bound to ``handlers[name]``."""
        missing = sorted({e[3] for e in entries} - set(handlers))
        if missing:
            raise EventError(f"no handler to restore the pending event(s) {missing}")
        self._queue = []
        for t, prio, seq, name, data in entries:
            ev = Event(float(t), handlers[name], int(prio), name, dict(data))
            self._queue.append((ev.time, ev.priority, int(seq), ev))
        heapq.heapify(self._queue)
        self._seq = itertools.count(int(next_seq))
        self.now = float(now)

    def run(self, until: float | None = None) -> None:
        """Run events while the next one is at or before ``until`` (all if None)."""
        limit = math.inf if until is None else until
        while self.peek() <= limit:
            self.step()
