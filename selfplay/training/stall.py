"""The stall watch: a run whose self-play has stopped giving the learner positions stops with
the reason, instead of spinning for ever with nothing to learn from.

The training loop feeds the watch each collect round (the games that finished, the learner's
step) and a clock of self-play seconds: the time the loop spent collecting, so that the arena,
checkpoints and learning between rounds never count as self-play that gave nothing.

Two signs of a stall, each chosen so that a slow but healthy run never shows it:

- Games finish, but none of them records a position (every game resigned before its resigning
  player moved, every episode ended before its first move). A healthy run never finishes an
  empty game, so ``STALL_ROUNDS`` such rounds in a row, or ``STALL_SECONDS`` of self-play
  seconds while only such games arrive, say the cause as soon as it shows.
- No game finishes at all. A big game's first moves on a slow machine, or a process or Ray
  backend still starting, take as long as they take: this sign waits for the first position
  ever, and then for ``QUIET_FACTOR`` times the longest wait for positions seen so far (at least
  ``STALL_SECONDS``) without a position or a training step.
"""

from __future__ import annotations

import collections
from typing import Callable, Sequence

from selfplay.trajectory import Trajectory

STALL_ROUNDS = 50  # consecutive collect rounds whose finished games all recorded no position
STALL_SECONDS = 60.0  # self-play seconds of the same, or the least quiet time that stops a run
QUIET_FACTOR = 10.0  # how many times the longest wait for positions seen counts as a stall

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
      rounds, seconds, quiet_factor: the limits (``STALL_ROUNDS``, ``STALL_SECONDS``,
        ``QUIET_FACTOR``).
    """

    def __init__(self, clock: Callable[[], float], *, rounds: int = STALL_ROUNDS,
                 seconds: float = STALL_SECONDS, quiet_factor: float = QUIET_FACTOR):
        self.clock = clock
        self.rounds, self.seconds, self.quiet_factor = rounds, seconds, quiet_factor
        self.last_position = self.clock()  # self-play seconds when positions last arrived
        self.last_progress = self.last_position  # ... positions or a training step
        self.longest_wait: float | None = None  # between arrivals of positions; None before any
        self.learner_step: int | None = None
        self.empty_rounds = 0  # rounds in a row whose finished games all were empty
        self.empty_since = 0.0
        self.empty_ends: collections.Counter = collections.Counter()

    def observe(self, finished: Sequence[Trajectory], learner_step: int) -> None:
        """One collect round: the games that finished in it and the learner's step after it."""
        now = self.clock()
        if self.learner_step is None:
            self.learner_step = learner_step
        if any(len(trajectory) for trajectory in finished):
            wait = now - self.last_position
            self.longest_wait = wait if self.longest_wait is None else max(self.longest_wait, wait)
            self.last_position = self.last_progress = now
            self.empty_rounds = 0
            self.empty_ends.clear()
            return
        if learner_step != self.learner_step:
            self.learner_step = learner_step
            self.last_progress = now
        if finished:
            self._empty_round(finished, now)
        elif self.longest_wait is not None and self.empty_rounds == 0:
            self._quiet(now)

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

    def _quiet(self, now: float) -> None:
        limit = max(self.seconds, self.quiet_factor * self.longest_wait)
        if now - self.last_progress >= limit:
            raise SelfPlayStalled(
                f"self-play stalled: no game finished in {now - self.last_progress:.0f} s of "
                f"self-play (the longest wait for one before: {self.longest_wait:.0f} s); no "
                f"position to learn from, so training stops")
