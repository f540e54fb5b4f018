"""A run's budget: ``--minutes`` of wall time, ``--steps`` training steps, or both.

A ``minutes`` budget bounds the whole run, the final checkpoint and its arena included: the loop
stops early enough to leave them the time they are expected to take (``Budget.spent``), and an
arena that would not fit is skipped (``Budget.seconds_left`` against ``Budget.arena_seconds``).
Before a run has timed an arena of its own, a probe times one arena search
(``time_arena_search``) and the estimate multiplies it by the searches a match makes.
"""

from __future__ import annotations

import copy
import time
from typing import Callable

import numpy as np

from selfplay.arena.matches import random_openings
from selfplay.training.gating import ARENA_OPENING_PLIES

__all__ = ["CLOSE_RESERVE_SECONDS", "Budget", "time_arena_search"]

CLOSE_RESERVE_SECONDS = {"local": 0.0, "process": 2.0, "ray": 5.0}  # stopping the source (joining its process, or the actors and a local Ray)


class Budget:
    """The budget of one run, and the timings it is spent by.

    Args:
      backend: ``run.backend``, for the time closing its source takes.
      probe: times one arena search (seconds); called once, the first time an arena must be
        estimated before this run has played one.

    The budget is open-ended until ``start``.
    """

    def __init__(self, backend: str, probe: Callable[[], float]):
        self.close_seconds = CLOSE_RESERVE_SECONDS[backend]
        self.probe = probe
        self.start_time = time.monotonic()
        self.deadline: float | None = None  # time.monotonic() at which the minutes run out
        self.max_steps: int | None = None  # training steps of this invocation
        self.start_step = 0  # the learner's step when this invocation started
        self.elapsed_before = 0.0  # wall time of the earlier runs this one resumes
        self.last_save_seconds = 1.0  # the last checkpoint's save (buffer included)
        self.seconds_per_match: float | None = None  # measured by this run's arenas
        self.seconds_per_arena_move: float | None = None  # the probe's, timed once

    def start(self, *, minutes: float | None, steps: int | None, step: int,
              elapsed_before: float) -> None:
        """Starts the clock: ``minutes`` from now and/or ``steps`` from the learner's ``step``;
        ``elapsed_before`` is the wall time of the earlier runs a resumed run continues."""
        self.start_time = time.monotonic()
        self.deadline = None if minutes is None else self.start_time + minutes * 60
        self.max_steps = steps
        self.start_step = step
        self.elapsed_before = elapsed_before

    @property
    def total_seconds(self) -> float | None:
        """The seconds this invocation was given, or None with only a step budget."""
        return None if self.deadline is None else self.deadline - self.start_time

    def seconds(self) -> float:
        """Wall seconds since ``start``."""
        return time.monotonic() - self.start_time

    def elapsed(self) -> float:
        """Wall seconds of the whole run, the earlier runs it resumes included."""
        return self.elapsed_before + self.seconds()

    def seconds_left(self) -> float | None:
        return None if self.deadline is None else self.deadline - time.monotonic()

    def spent_share(self, step: int) -> float | None:
        """How much of the run's budget is gone, 0 to 1 (the further of wall time and steps),
        counting a resumed run's earlier time and steps; None without a budget."""
        shares = []
        if self.deadline is not None:
            total = self.elapsed_before + (self.deadline - self.start_time)
            shares.append((self.elapsed_before + time.monotonic() - self.start_time) / total)
        if self.max_steps is not None:
            shares.append(step / max(self.start_step + self.max_steps, 1))
        return min(max(shares), 1.0) if shares else None

    def spent(self, step: int, final_arena_matches: Callable[[], int],
              game_length: float | None) -> bool:
        """Whether the loop must stop at the learner's ``step``: the steps are done, or no more
        time is left than what follows the loop takes (closing the source, the final save and
        the ``final_arena_matches()`` of its arena)."""
        if self.max_steps is not None and step - self.start_step >= self.max_steps:
            return True
        left = self.seconds_left()
        return left is not None and left <= self._final_reserve(final_arena_matches(), game_length)

    def _final_reserve(self, arena_matches: int, game_length: float | None) -> float:
        reserve = self.close_seconds + 2 * self.last_save_seconds
        if arena_matches:
            reserve += self.arena_seconds(arena_matches, game_length) or 0.0
        return reserve

    def arena_seconds(self, matches: int, game_length: float | None) -> float | None:
        """Expected seconds of ``matches`` arena matches: as long as this run's last ones took,
        or, before any, the probe's arena search times the searches a match makes; None before
        any self-play game (``game_length``, positions per game) to go by."""
        if self.seconds_per_match is not None:
            return matches * self.seconds_per_match
        if game_length is None:
            return None
        if self.seconds_per_arena_move is None:
            self.seconds_per_arena_move = self.probe()
        # A match plays its games in lockstep: one search per side per ply of its games (an
        # overestimate, as finished games drop out of the searches).
        return matches * 2 * game_length * self.seconds_per_arena_move

    def arena_took(self, matches: int, seconds: float) -> None:
        """An arena of ``matches`` matches took ``seconds``: the next estimates go by it."""
        self.seconds_per_match = seconds / matches

    def save_took(self, seconds: float) -> None:
        self.last_save_seconds = seconds


def time_arena_search(game, algorithm, net, config, step: int) -> float:
    """Seconds of one arena search: half the arena's games (one side's) at its simulations,
    with ``net`` (best of two, the first may warm up). Each is a new player on new openings: a
    second search of the same positions would be answered from the first one's evaluation
    cache, and time a fraction of what a match's searches take."""
    run = config.run
    rng = np.random.default_rng([run.seed, 4, step])  # not the arena's stream
    times = []
    for _ in range(2):
        player = algorithm.player(game, copy.deepcopy(net), run.arena_simulations, name="probe",
                                  backend=config.search.inference_backend)
        states = random_openings(game, max(run.arena_games // 2, 1), ARENA_OPENING_PLIES, rng)
        started = time.monotonic()
        player.choose(states, rng)
        times.append(time.monotonic() - started)
    return min(times)
