"""Exact minimax of small two-player zero-sum games over the State protocol.

The oracle for tic-tac-toe (4520 reachable positions): tests, benchmarks and the arena's
``minimax`` player (a perfect player that picks uniformly among the optimal moves).
"""

from __future__ import annotations

import numpy as np


def _key(state):
    return state.observation(0).tobytes(), state.current_player()


class Minimax:
    """Negamax values (for the player to move) with a transposition table."""

    def __init__(self):
        self.table: dict = {}

    def value(self, state) -> float:
        key = _key(state)
        if key in self.table:
            return self.table[key]
        if state.is_terminal():
            raise ValueError("terminal states have returns, not a value to move")
        player = state.current_player()
        best = -np.inf
        for action in state.legal_actions():
            best = max(best, self.action_value(state, action, player))
        self.table[key] = best
        return best

    def action_value(self, state, action, player) -> float:
        child = state.clone()
        child.apply_action(action)
        if child.is_terminal():
            return float(child.returns()[player])
        sign = 1.0 if child.current_player() == player else -1.0
        return sign * self.value(child)

    def optimal_actions(self, state) -> set[int]:
        player = state.current_player()
        values = {a: self.action_value(state, a, player) for a in state.legal_actions()}
        best = max(values.values())
        return {a for a, v in values.items() if v == best}


def reachable_states(game) -> list:
    """Every distinct non-terminal position reachable from the initial state."""
    seen = {}
    stack = [game.new_initial_state()]
    while stack:
        state = stack.pop()
        key = _key(state)
        if key in seen or state.is_terminal():
            continue
        seen[key] = state
        for action in state.legal_actions():
            child = state.clone()
            child.apply_action(action)
            stack.append(child)
    return list(seen.values())


class MinimaxPlayer:
    """A perfect player for small games: a uniformly random optimal move.

    An ``engine.Player`` by structure (``name``, batched ``choose``): games import no engine.
    """

    def __init__(self, name: str = "minimax"):
        self.name = name
        self.oracle = Minimax()

    def choose(self, states, rng) -> np.ndarray:
        actions = []
        for state in states:
            optimal = sorted(self.oracle.optimal_actions(state))
            actions.append(optimal[rng.integers(len(optimal))])
        return np.asarray(actions, np.int64)
