"""`zeroplay eval`: Pons-style mistake rates on solver-labelled Connect Four positions, and the
returns of single-player episodes.

A benchmark file has one JSON object per line: ``moves`` (1-indexed columns, Pons' notation) and
``move_scores`` (the solver's score of each column for the side to move, null where full). A
move is a mistake when another legal move has a strictly better outcome sign (win > draw > loss).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from games import play_actions
from selfplay.commands.analyze import split_lines

EVAL_BATCH = 500  # positions searched at once (large batches make bf16 inference pay)


@dataclass(frozen=True)
class LabelledPosition:
    actions: list[int]  # zeroplay connect4 actions (column - 1)
    move_scores: list[int | None]  # [7] solver score per column, None where illegal

    def mistake(self, action: int) -> bool:
        signs = [np.sign(s) for s in self.move_scores if s is not None]
        chosen = self.move_scores[action]
        return chosen is None or bool(np.sign(chosen) < max(signs))


def read_benchmark(path: str | Path) -> list[LabelledPosition]:
    """Reads a labelled file; a malformed line is an error naming the file and line number."""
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
