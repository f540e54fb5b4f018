"""The stall watch: a run whose self-play has stopped giving the learner positions stops with
the reason, instead of spinning for ever with nothing to learn from.

The training loop feeds the watch each collect round (the games that finished in it) and
gives it a clock of self-play seconds: the time the loop spent collecting, so that the arena,
checkpoints and learning between rounds never count as self-play that gave nothing.

The sign of a stall: games finish, but none of them records a position (every game resigned
before its resigning player moved, every episode ended before its first move). A healthy run
never finishes an empty game, so ``STALL_ROUNDS`` such rounds in a row, or ``STALL_SECONDS``
self-play seconds while only such games arrive (a remote backend's rounds can be few), say the
cause as soon as it shows. Rounds with no finished game keep a stretch going but never start
one: a game that takes long to finish (a big game's first moves on a slow machine, a process or
Ray backend still starting, an episode that grows as the agent learns) is not a stall the loop
can tell from a slow healthy run, and a self-play process or Ray actor that dies is the
source's to report (``SelfPlaySource.collect`` raises).
"""

from __future__ import annotations

import collections
from typing import Callable, Sequence

from selfplay.trajectory import Trajectory

STALL_ROUNDS = 50  # consecutive collect rounds whose finished games all recorded no position
STALL_SECONDS = 60.0  # self-play seconds of the same

_WHY_EMPTY = {"resigned": "resigned before recording a position",
              "terminated": "ended at once, before their first move",
              "truncated": "were cut off at once, before their first move"}


class SelfPlayStalled(RuntimeError):
    """Self-play gave no position for a stretch; the message says why, on one line. A run-time
    failure (the CLI's exit code 1), not a usage error."""


class StallWatch:
    """Raises :class:`SelfPlayStalled` from :meth:`observe` once self-play has stalled.

    Args:
      clock: seconds of self-play so far (the loop's phase clock; a fake one in tests).
      rounds, seconds: the limits (``STALL_ROUNDS``, ``STALL_SECONDS``).
    """

    def __init__(self, clock: Callable[[], float], *, rounds: int = STALL_ROUNDS,
                 seconds: float = STALL_SECONDS):
        self.clock = clock
        self.rounds, self.seconds = rounds, seconds
        self.empty_rounds = 0  # rounds in a row whose finished games all were empty
        self.empty_since = 0.0
        self.empty_ends: collections.Counter = collections.Counter()

    def observe(self, finished: Sequence[Trajectory]) -> None:
        """One collect round: the games that finished in it."""
        if any(len(trajectory) for trajectory in finished):
            self.empty_rounds = 0
            self.empty_ends.clear()
        elif finished:
            self._empty_round(finished, self.clock())

    def _empty_round(self, finished: Sequence[Trajectory], now: float) -> None:
        if self.empty_rounds == 0:
            self.empty_since = now
        self.empty_rounds += 1
        self.empty_ends.update(trajectory.end for trajectory in finished)
        if self.empty_rounds >= self.rounds or now - self.empty_since >= self.seconds:
            games = sum(self.empty_ends.values())
            why = (_WHY_EMPTY[next(iter(self.empty_ends))] if len(self.empty_ends) == 1 else
                   "ended before recording a position (" + ", ".join(
                       f"{count} {end}" for end, count in sorted(self.empty_ends.items())) + ")")
            raise SelfPlayStalled(
                f"self-play stalled: the last {games} games, over {self.empty_rounds} rounds "
                f"({now - self.empty_since:.0f} s of self-play), all {why}; no position to learn "
                f"from, so training stops")
