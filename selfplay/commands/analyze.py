"""`zeroplay analyze`: search positions given as move lists and report visits, policy, value."""

from __future__ import annotations

import os
import re
import select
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


def split_lines(text: str) -> list[str]:
    r"""The lines of ``text``, split at ``\n`` only (``\r\n`` accepted); a last line without a
    newline counts. ``str.splitlines`` would also split at U+0085, U+2028, \x0b, \x0c and
    \x1c-\x1e, giving one input line two answers and shifting every later line number."""
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    return [line[:-1] if line.endswith("\r") else line for line in lines]


def read_line_batches(fd: int, chunk: int = 1 << 16) -> Iterator[list[str]]:
    """The lines arriving on file descriptor ``fd``, in batches: each batch holds every
    complete line that has arrived by the time the first of them was read. A client that
    writes one line and waits for its answer gets a batch of one line at once (an engine
    protocol's way); lines that arrive together (a file, a pipe written in one go) come as
    one batch, to be searched together. A last line without a newline ends the input."""
    pending = b""
    finished = False
    while not finished:
        data = os.read(fd, chunk)  # blocks until something arrives
        finished = not data
        pending += data
        while not finished and select.select([fd], [], [], 0)[0]:  # whatever else is there
            data = os.read(fd, chunk)
            finished = not data
            pending += data
        *lines, pending = pending.split(b"\n")
        if finished and pending:
            lines.append(pending)
        if lines:
            yield [line.decode("utf-8", errors="replace").removesuffix("\r") for line in lines]


def analyze_lines(game, lines: Iterable[str], searcher, *,
                  rng: np.random.Generator, first_number: int = 1) -> Iterator[dict]:
    """One result dict per input line, in order: the analysis, or {"error": ...}.

    ``searcher`` has ``search(states, rng) -> engine.SearchOutput`` with no root noise and
    temperature 0 (``engine.SearchPlayer``, or a learned model's player).

    Positions are searched ANALYSIS_BATCH at a time; results stream out in line order as soon
    as every earlier line is done. Lines are numbered from ``first_number`` in error messages.
    """
    pending: list[tuple[int, list[int], object]] = []
    results: dict[int, dict] = {}
    next_number = first_number
    for number, line in enumerate(lines, start=first_number):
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
