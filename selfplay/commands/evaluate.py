"""`zeroplay eval`: Pons-style mistake rates on solver-labelled Connect Four positions, tic-tac-toe
against exact minimax (every reachable position, and games against a perfect player), and the
returns of single-player episodes.

A benchmark file has one JSON object per line: ``moves`` (1-indexed columns, Pons' notation) and
``move_scores`` (the solver's score of each column for the side to move, null where full). A
move is a mistake when another legal move has a strictly better outcome sign (win > draw > loss).
The six Pons sets ship with zeroplay (data/pons/README.md) and are named by ``BENCHMARKS``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from games import play_actions
from selfplay.commands.analyze import split_lines

EVAL_BATCH = 500  # positions searched at once (large batches make bf16 inference pay)

PONS_DIR = Path(__file__).parent / "data" / "pons"
# Easiest first, as in data/pons/README.md: the end game, the middle game, then the beginning.
PONS_SETS = ("pons_L3_R1_end_easy", "pons_L2_R1_middle_easy", "pons_L2_R2_middle_medium",
             "pons_L1_R1_begin_easy", "pons_L1_R2_begin_medium", "pons_L1_R3_begin_hard")
# Benchmark name -> the shipped files it stands for: "pons" is all six sets, each set its own.
BENCHMARKS = {"pons": tuple(PONS_DIR / f"{name}.jsonl" for name in PONS_SETS),
              **{name: (PONS_DIR / f"{name}.jsonl",) for name in PONS_SETS}}


@dataclass(frozen=True)
class BenchmarkFile:
    label: str  # what a report calls it: the shipped set's name, or the path as the user gave it
    path: str  # the file to read: the shipped set's, or the path as the user gave it


def benchmark_files(specs: list[str]) -> list[BenchmarkFile]:
    """The files that ``--benchmark`` arguments stand for: a name from ``BENCHMARKS``, or a path.

    A bare word (no directory, no suffix) that is neither a known name nor an existing file is
    taken for a mistyped name, so that the error lists the names rather than a missing file.
    """
    files = []
    for spec in specs:
        if spec in BENCHMARKS:
            files += [BenchmarkFile(path.stem, str(path)) for path in BENCHMARKS[spec]]
        elif Path(spec).name == spec and not Path(spec).suffix and not Path(spec).exists():
            raise ValueError(f"unknown benchmark {spec!r}; expected a file of labelled positions "
                             f"or one of: {', '.join(BENCHMARKS)}")
        else:
            files.append(BenchmarkFile(spec, spec))
    return files


@dataclass(frozen=True)
class LabelledPosition:
    actions: list[int]  # zeroplay connect4 actions (column - 1)
    move_scores: list[int | None]  # [7] solver score per column, None where illegal

    def mistake(self, action: int) -> bool:
        signs = [np.sign(s) for s in self.move_scores if s is not None]
        chosen = self.move_scores[action]
        return chosen is None or bool(np.sign(chosen) < max(signs))


def read_benchmark(path: str | Path, limit: int | None = None) -> list[LabelledPosition]:
    """Reads a labelled file (its first ``limit`` positions where given); a malformed line is an
    error naming the file and line number."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ValueError(f"cannot read benchmark file {str(path)!r}: {error.strerror}") from None
    positions = []
    for number, line in enumerate(split_lines(text), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            moves = str(record["moves"])
            actions = [int(c) - 1 for c in moves]
            if any(not 0 <= a < 7 for a in actions):
                raise ValueError(f"moves must be columns 1..7, got {moves!r}")
            scores = record["move_scores"]
            if len(scores) != 7 or any(s is not None and (isinstance(s, bool) or not isinstance(s, int))
                                       for s in scores):
                raise ValueError("move_scores must be 7 integers or nulls")
        except KeyError as error:
            raise ValueError(f"{path.name} line {number}: missing key {error}") from None
        except (ValueError, TypeError) as error:
            raise ValueError(f"{path.name} line {number}: expected {{\"moves\": \"3246\", "
                             f"\"move_scores\": [7 ints or null]}} ({error})") from None
        positions.append(LabelledPosition(actions, list(scores)))
        if len(positions) == limit:
            break
    return positions


def mistake_rate(game, positions: list[LabelledPosition], choose) -> tuple[int, int]:
    """(mistakes, positions) of ``choose(states) -> actions`` over the labelled positions."""
    mistakes = 0
    for start in range(0, len(positions), EVAL_BATCH):
        chunk = positions[start:start + EVAL_BATCH]
        states = [play_actions(game, p.actions) for p in chunk]
        actions = choose(states)
        mistakes += sum(p.mistake(int(a)) for p, a in zip(chunk, actions))
    return mistakes, len(positions)


def episode_returns(game, player, episodes: int, *, seed: int = 0) -> np.ndarray:
    """[episodes] float64: the undiscounted return of each of ``episodes`` episodes played by
    ``player`` (an ``engine.Player``), all in lockstep (one batched search per step). Episode i
    is seeded from ``(seed, i)``; the player's randomness from ``seed`` too."""
    rng = np.random.default_rng([seed, 1])
    seeds = np.random.SeedSequence([seed, 0]).generate_state(episodes)
    states = [game.new_initial_state(seed=int(s) % (2**31 - 1)) for s in seeds]
    while True:
        live = [i for i, state in enumerate(states) if not state.is_terminal()]
        if not live:
            break
        actions = player.choose([states[i] for i in live], rng)
        for i, action in zip(live, actions):
            states[i].apply_action(int(action))
    return np.array([state.returns()[0] for state in states], np.float64)


PERFECT_PLAY_GAMES = 200  # games against the perfect player, half with each colour


@dataclass(frozen=True)
class PerfectPlay:
    """A player measured against exact minimax (tic-tac-toe): its move in every reachable
    non-terminal position, and its games against a perfect player."""

    positions: int  # reachable non-terminal positions (4,520 in tic-tac-toe)
    non_optimal: int  # of them, where the move chosen loses minimax value
    games: int
    losses: int
    draws: int

    @property
    def optimal_share(self) -> float:
        return 1.0 - self.non_optimal / self.positions if self.positions else 0.0

    def as_dict(self) -> dict:
        return {"positions": self.positions, "non_optimal": self.non_optimal,
                "optimal_share": self.optimal_share, "games": self.games,
                "losses": self.losses, "draws": self.draws}


def perfect_play(game, player, rng: np.random.Generator, *,
                 games: int = PERFECT_PLAY_GAMES) -> PerfectPlay:
    """``player`` (an ``engine.Player``) against exact minimax: its move in each reachable
    non-terminal position of ``game`` (small games only: tic-tac-toe) counts as optimal when it
    keeps the position's minimax value; then ``games`` games against a perfect player."""
    from games.minimax import Minimax, MinimaxPlayer, reachable_states
    from selfplay.arena.matches import play_match

    oracle = Minimax()
    positions = reachable_states(game)
    non_optimal = 0
    for start in range(0, len(positions), EVAL_BATCH):
        chunk = positions[start:start + EVAL_BATCH]
        actions = player.choose(chunk, rng)
        non_optimal += sum(int(a) not in oracle.optimal_actions(s) for a, s in zip(actions, chunk))
    result = play_match(game, player, MinimaxPlayer(), games, rng)
    return PerfectPlay(len(positions), non_optimal, games, result.losses, result.draws)
