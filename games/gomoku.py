"""Gomoku (free style): k stones in a row on a size x size board; tictactoe is size 3, k 3.

Action ``row * size + col``; player 0 (X) moves first. A line of k or more of one player's stones
(row, column or diagonal) wins; a full board without one is a draw.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._native import (CELLS, IN_A_ROW, OUTCOME, PLAYER, PLY, SIZE, BoardState, NativeGame,
                      board_row, dihedral_symmetries, end_turn)
from ._rng import below, seed_state

MIN_SIZE, MAX_SIZE = 3, 32


@njit(cache=True)
def completes_line(data, s, size, k, cell, stone):
    """Whether the stone at ``cell`` of row ``s`` lies on a line of at least ``k`` of ``stone``.

    Written flat: a helper call per direction (with an array argument) made it 15x slower.
    """
    r0, c0 = cell // size, cell % size
    for d in range(4):  # right, down, down-right, down-left, each with its opposite
        dr = 0 if d == 0 else 1
        dc = 1 if d == 0 or d == 2 else 0 if d == 1 else -1
        n = 1
        r, c = r0 + dr, c0 + dc
        while 0 <= r < size and 0 <= c < size and data[s, CELLS + r * size + c] == stone:
            n += 1
            r += dr
            c += dc
        r, c = r0 - dr, c0 - dc
        while 0 <= r < size and 0 <= c < size and data[s, CELLS + r * size + c] == stone:
            n += 1
            r -= dr
            c -= dc
        if n >= k:
            return True
    return False


@njit(cache=True)
def _play(data, s, action):
    """Plays ``action`` in row ``s``; returns (reward for the mover, terminal)."""
    size = np.int64(data[s, SIZE])
    n = size * size
    player = data[s, PLAYER]
    if player < 0 or action < 0 or action >= n or data[s, CELLS + action] != 0:
        raise ValueError("gomoku: illegal action")
    stone = player + 1
    data[s, CELLS + action] = stone
    ply = data[s, PLY]
    data[s, CELLS + n + ply] = action
    data[s, PLY] = ply + 1
    won = completes_line(data, s, size, data[s, IN_A_ROW], action, stone)
    return end_turn(data, s, player, won, ply + 1 == n)


@njit(cache=True)
def _apply(data, slots, actions):
    reward = np.zeros(len(slots))
    terminal = np.zeros(len(slots), dtype=np.bool_)
    for k in range(len(slots)):
        reward[k], terminal[k] = _play(data, slots[k], actions[k])
    return reward, terminal


@njit(cache=True)
def _legal(data, slots):
    n = np.int64(data[0, SIZE]) ** 2
    out = np.zeros((len(slots), n), dtype=np.bool_)
    for k in range(len(slots)):
        s = slots[k]
        if data[s, PLAYER] >= 0:
            for i in range(n):
                out[k, i] = data[s, CELLS + i] == 0
    return out


@njit(cache=True)
def _rollout(data, slots, seed):
    n = np.int64(data[0, SIZE]) ** 2
    out = np.zeros(len(slots))
    playout = np.empty((1, data.shape[1]), dtype=data.dtype)
    empty = np.empty(n, dtype=np.int64)
    for k in range(len(slots)):
        playout[0] = data[slots[k]]
        player = playout[0, PLAYER]
        if player < 0:
            continue
        m = 0
        for i in range(n):
            if playout[0, CELLS + i] == 0:
                empty[m] = i
                m += 1
        state = seed_state(seed, k)
        while True:
            state, j = below(state, m)
            action = empty[j]
            m -= 1
            empty[j] = empty[m]
            _, terminal = _play(playout, 0, action)
            if terminal:
                out[k] = playout[0, OUTCOME] if player == 0 else -playout[0, OUTCOME]
                break
    return out


class GomokuState(BoardState):
    """A gomoku (or tictactoe) position; see games.base.State."""

    __slots__ = ()
    _apply = staticmethod(_apply)
    _legal = staticmethod(_legal)
    _rollout = staticmethod(_rollout)


class Gomoku(NativeGame):
    """Gomoku on a ``size`` x ``size`` board, ``k`` in a row to win (an overline wins too)."""

    state_class = GomokuState
    name = "gomoku"

    def __init__(self, size: int = 9, k: int = 5):
        size = _integer_option("size", size, MIN_SIZE, MAX_SIZE)
        k = _integer_option("k", k, 2, size)
        self.size = size
        self.k = k
        self.num_actions = size * size
        self.observation_shape = (2, size, size)
        self.max_game_length = size * size
        self.symmetries = dihedral_symmetries(size)

    def _options(self) -> dict:
        return {"size": self.size, "k": self.k}

    def _initial_row(self) -> np.ndarray:
        return board_row(self.size, self.k, self.max_game_length)


def _integer_option(name: str, value, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not low <= value <= high:
        raise ValueError(f"gomoku: {name} must be an integer in {low}..{high}, got {value!r}")
    return int(value)
