"""Which of the server's searches run: at most ``capacity`` at once over all connections, engine
moves before analyses, and analyses taking turns.

Every search runs in its own thread and holds a :class:`Ticket`. A search runs once its ticket
is admitted; waiting tickets are served in order, engine moves (``urgent``: a person waits for
the reply) before analyses, each kind first come, first served. A move is never preempted. An
analysis calls :meth:`Ticket.checkpoint` between simulation steps: when a search waits for a slot
that is full, the analysis gives its slot back (at once for a waiting move; after its time slice
for a waiting analysis) and queues again behind the others, so open-ended analyses share the
slots in turns rather than holding them until they are stopped.
"""

from __future__ import annotations

import itertools
import os
import threading
import time

SLICE_SECONDS = 0.2  # an analysis's turn while other analyses wait for its slot
POLL_SECONDS = 0.05  # how often a waiting search looks at its stop event


def default_capacity() -> int:
    """Searches running at once: one per core."""
    return os.cpu_count() or 1


class SearchStopped(Exception):
    """The page asked the search to stop (or moved on to another request), while it ran or
    while it waited for a slot."""


class Scheduler:
    """The server's search slots (see the module's docstring).

    Args:
      capacity: searches running at once, >= 1.
      slice_seconds: an analysis's turn while another analysis waits.
    """

    def __init__(self, capacity: int | None = None, slice_seconds: float = SLICE_SECONDS):
        capacity = default_capacity() if capacity is None else capacity
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"search capacity: expected an integer >= 1, got {capacity!r}")
        self.capacity = capacity
        self.slice_seconds = slice_seconds
        self._condition = threading.Condition()
        self._running: set[Ticket] = set()
        self._waiting: dict[Ticket, tuple[int, int]] = {}  # ticket -> (analysis?, arrival)
        self._arrivals = itertools.count()

    def ticket(self, *, urgent: bool, stop: threading.Event) -> Ticket:
        """A ticket for one search: ``urgent`` for an engine move; ``stop`` ends its wait."""
        return Ticket(self, urgent, stop)

    @property
    def running(self) -> int:
        return len(self._running)

    @property
    def waiting(self) -> int:
        return len(self._waiting)

    # --- used by Ticket, under the condition -----------------------------------------------

    def _queue(self, ticket: Ticket) -> None:
        self._waiting[ticket] = (0 if ticket.urgent else 1, next(self._arrivals))

    def _first_in_line(self, ticket: Ticket) -> bool:
        return len(self._running) < self.capacity and \
            min(self._waiting, key=self._waiting.__getitem__) is ticket

    def _must_yield(self, ticket: Ticket) -> bool:
        """Whether the running analysis ``ticket`` should give its slot to a waiting search."""
        if not self._waiting or len(self._running) < self.capacity:
            return False
        if any(other.urgent for other in self._waiting):
            return True
        return time.monotonic() - ticket.admitted >= self.slice_seconds


class Ticket:
    """One search's place with the :class:`Scheduler`: :meth:`acquire` before searching,
    :meth:`checkpoint` between simulation steps (analyses), :meth:`release` when done."""

    def __init__(self, scheduler: Scheduler, urgent: bool, stop: threading.Event):
        self.scheduler = scheduler
        self.urgent = urgent
        self.stop = stop
        self.admitted = 0.0  # when its current turn began (time.monotonic)
        self.waited = threading.Event()  # set once it has had to wait for a slot
        self.ahead = 0  # searches in front of it when it last waited

    def acquire(self) -> None:
        """Waits for a slot; raises :class:`SearchStopped` when the stop event is set first."""
        scheduler = self.scheduler
        with scheduler._condition:
            scheduler._queue(self)
            try:
                while not scheduler._first_in_line(self):
                    order = scheduler._waiting[self]
                    self.ahead = scheduler.running + sum(
                        other < order for other in scheduler._waiting.values())
                    self.waited.set()
                    if self.stop.is_set():
                        raise SearchStopped
                    scheduler._condition.wait(POLL_SECONDS)
            finally:
                del scheduler._waiting[self]
                scheduler._condition.notify_all()  # the next in line may now be first
            scheduler._running.add(self)
            self.admitted = time.monotonic()

    def checkpoint(self) -> None:
        """Between simulation steps of an analysis: gives the slot to a waiting search when
        the scheduler says so, and waits for the next turn (:class:`SearchStopped` when stopped)."""
        scheduler = self.scheduler
        if self.urgent or not scheduler._waiting:  # the common case, without the lock
            return
        with scheduler._condition:
            if not scheduler._must_yield(self):
                return
            self._leave()
        self.acquire()

    def release(self) -> None:
        with self.scheduler._condition:
            self._leave()

    def _leave(self) -> None:
        self.scheduler._running.discard(self)
        self.scheduler._condition.notify_all()
