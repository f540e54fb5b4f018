"""`zeroplay analyze`: search positions given as move lists and report visits, policy, value."""

from __future__ import annotations

import re
from typing import Iterable, Iterator

import numpy as np

from games import play_actions

ANALYSIS_BATCH = 64  # positions searched at once


def parse_moves(line: str) -> list[int]:
    """Action ids separated by spaces or commas; an empty line is the initial position."""
    tokens = [t for t in re.split(r"[\s,]+", line.strip()) if t]
    moves = []
    for i, token in enumerate(tokens, start=1):
        try:
            moves.append(int(token))
        except ValueError:
            raise ValueError(f"move {i} ({token!r}): expected an integer action id") from None
    return moves


def analyze_lines(game, lines: Iterable[str], searcher, *,
                  rng: np.random.Generator) -> Iterator[dict]:
    """One result dict per input line, in order: the analysis, or {"error": ...}.

    ``searcher`` has ``search(states, rng) -> engine.SearchOutput`` with no root noise and
    temperature 0 (``engine.SearchPlayer``, or a learned model's player).

    Positions are searched ANALYSIS_BATCH at a time; results stream out in line order as soon
    as every earlier line is done.
    """
    pending: list[tuple[int, list[int], object]] = []
    results: dict[int, dict] = {}
    next_number = 1
    for number, line in enumerate(lines, start=1):
        try:
            moves = parse_moves(line)
            state = play_actions(game, moves)
            if state.is_terminal():
                raise ValueError("the game is over in this position; nothing to analyse")
            pending.append((number, moves, state))
        except ValueError as error:
            results[number] = {"error": f"line {number}: {error}"}
        if len(pending) == ANALYSIS_BATCH:
            results.update(_search(game, pending, searcher, rng))
            pending = []
        while next_number in results:
            yield results.pop(next_number)
            next_number += 1
    if pending:
        results.update(_search(game, pending, searcher, rng))
    for number in sorted(results):
        yield results[number]


def _search(game, pending, searcher, rng) -> dict[int, dict]:
    states = [state for _, _, state in pending]
    out = searcher.search(states, rng)
    results = {}
    for row, (number, moves, state) in enumerate(pending):
        results[number] = {
            "actions": moves,
            "to_play": int(state.current_player()),
            "legal": np.flatnonzero(state.legal_actions_mask()).tolist(),
            "visits": out.visit_counts[row].tolist(),
            "policy": [round(float(p), 4) for p in out.policy[row]],
            "value": round(float(np.clip(out.root_value[row], -1.0, 1.0))
                           if game.num_players == 2 else float(out.root_value[row]), 4),
            "best_action": int(out.action[row]),
        }
    return results
