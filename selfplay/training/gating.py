"""The arena during training: each rated checkpoint plays the last one rated and the run's first
(the anchor, Elo 0), its Elo is fitted on all the run's results, and under ``run.gating`` the
actors switch to its weights only when it scores at least ``run.gating_threshold`` against the
last rated one.

Which checkpoints are rated: every one, or every ``run.arena_every_steps``, and always the run's
last. An arena the time budget cannot fit is skipped, with a note saying why.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from selfplay.arena.matches import ArenaTimeout, PairResult, play_match, ratings
from selfplay.arena.players import load_player

if TYPE_CHECKING:
    from selfplay.config import TrainConfig
    from selfplay.training.budget import Budget
    from selfplay.training.report import PhaseClock
    from selfplay.training.run_folder import RunFolder

__all__ = ["ARENA_OPENING_PLIES", "CheckpointArena"]

ARENA_OPENING_PLIES = 2  # random opening moves per arena game pair, so deterministic nets differ


class CheckpointArena:
    """Rates a run's checkpoints as they are written.

    Args:
      game: the run's game.
      config: the run's TrainConfig (``run.arena_*``, ``run.gating*``, device and backend).
      folder: the run folder, for its checkpoint history and logs.
      budget: the run's budget, which says whether an arena fits and learns how long one takes.
      clock: the loop's phase clock (arena time is counted as "arena").
      note: shows a message to the person watching.
    """

    def __init__(self, game, config: TrainConfig, folder: RunFolder, budget: Budget,
                 clock: PhaseClock, note: Callable[[str], None]):
        self.game = game
        self.config = config
        self.folder = folder
        self.budget = budget
        self.clock = clock
        self.note = note
        self.rng = np.random.default_rng([config.run.seed, 3, 0])
        self.results: list[PairResult] = []  # every arena match of the run
        self.rated_steps: set[int] = set()  # rated, or skipped, checkpoints' steps
        self.last_elo: float | None = None
        self.notes: list[str] = []  # the arenas skipped, and why

    def resume(self, results: list[PairResult], step: int) -> None:
        """Goes on from a resumed run's results; its checkpoints count as rated."""
        self.results = list(results)
        self.rated_steps = {s for s, _ in self.folder.history}  # rated (or skipped) before
        self.rng = np.random.default_rng([self.config.run.seed, 3, step])

    def due(self, step: int) -> bool:
        """Whether a checkpoint at ``step`` is rated as it is written."""
        every = self.config.run.arena_every_steps
        return not every or step % every == 0

    def rate(self, step: int, game_length: float | None) -> bool:
        """Rates the newest checkpoint (at ``step``) against the last one rated and the first,
        if the budget allows; ``game_length``: self-play positions per game so far, or None.
        Returns whether it passed the gate (always False without ``run.gating``)."""
        config = self.config
        history = self.folder.history
        new_path = history[-1][1]
        self.rated_steps.add(step)
        if config.run.arena_games == 0 or len(history) < 2 or self.game.num_players != 2:
            return False  # matches need two players; single-player runs log their episode returns
        previous = self._last_rated(history[:-1])[1]
        opponents = sorted({previous, history[0][1]})
        needed = self.budget.arena_seconds(len(opponents), game_length)
        left = self.budget.seconds_left()
        if left is not None and needed is not None and needed > left:
            self._skip(step, new_path, f"expected to take {needed:.0f} s, {max(left, 0):.0f} s "
                                       f"of the budget left")
            return False
        with self.clock("arena"):
            started = time.monotonic()
            try:
                played, kept = self._play(new_path, opponents)
            except ArenaTimeout:
                self._skip(step, new_path, "the budget ran out during its games")
                return False
            self.budget.arena_took(len(opponents), time.monotonic() - started)
        for record in kept:
            self.folder.log_game(step, "arena", record)
        new_score = None
        for opponent_path, result in zip(opponents, played):
            self.results.append(result)
            if opponent_path == previous:
                new_score = result.score
        self._log_rating(step, new_path, new_score)
        return bool(config.run.gating and new_score is not None
                    and new_score >= config.run.gating_threshold)

    def _play(self, new_path: Path, opponents: list[Path]) -> tuple[list[PairResult], list[dict]]:
        """A match of the new checkpoint against each opponent; the results, and the games."""
        sims = self.config.run.arena_simulations
        new_player = self._player(new_path, sims)
        played, kept = [], []
        for opponent_path in opponents:
            opponent = self._player(opponent_path, sims)
            played.append(play_match(self.game, new_player, opponent, self.config.run.arena_games,
                                     self.rng, opening_plies=ARENA_OPENING_PLIES,
                                     deadline=self.budget.deadline, games=kept))
        return played, kept

    def _player(self, path: Path, simulations: int):
        """A checkpoint's player for the run's arena, on the run's device and inference backend."""
        return load_player(str(path), self.game, simulations, name=path.name,
                           device=self.config.run.device,
                           backend=self.config.search.inference_backend)

    def _log_rating(self, step: int, new_path: Path, new_score: float | None) -> None:
        """The new checkpoint's score against the previous one and its Elo, fitted on every
        result of the run."""
        history = self.folder.history
        names = [history[0][1].name] + [p.name for _, p in history[1:]]
        logged = {"arena/score_vs_previous": new_score}
        try:
            fitted = ratings(self.results, names)
            index = fitted.names.index(new_path.name)
            elo = float(fitted.ratings[index])
            logged.update({"arena/elo": elo, "arena/elo_lower": float(fitted.lower[index]),
                           "arena/elo_upper": float(fitted.upper[index])})
        except ValueError:
            elo = None
        self.last_elo = elo
        self.folder.log_scalars(step, logged)

    def _skip(self, step: int, path: Path, why: str) -> None:
        note = f"arena for {path.name} skipped: {why}"
        self.notes.append(note)
        self.note(f"zeroplay train: {note}")
        self.folder.log_scalars(step, {"arena/skipped": 1})

    def _last_rated(self, history: list[tuple[int, Path]]) -> tuple[int, Path]:
        """The newest (step, path) of ``history`` that played an arena match, else the first (the
        arena's anchor). From the results, so a resumed run finds it too."""
        played = {r.first for r in self.results} | {r.second for r in self.results}
        return next((entry for entry in reversed(history) if entry[1].name in played),
                    self.folder.history[0])

    def final_matches(self, step: int) -> int:
        """The matches of the arena the run's end will play, 0 if none: nothing trained since
        the last rated checkpoint, or no arena for this run."""
        history = self.folder.history
        new_weights = step not in self.rated_steps
        two_players = self.game.num_players == 2
        if not (self.config.run.arena_games and history and new_weights and two_players):
            return 0
        return len({self._last_rated(history), history[0]})

    def steps_to_keep(self) -> tuple[int, ...]:
        """The checkpoints retention must keep for the arena: the anchor and the one the next
        arena plays (the last one rated)."""
        history = self.folder.history
        return (history[0][0], self._last_rated(history)[0]) if history else ()
