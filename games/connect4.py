"""Connect Four: 6 rows x 7 columns, four in a row wins; action = column 0..6 from the left.

Player 0 (X) moves first. Positions are bitboards: bit ``7 * col + height`` of a player's int64
is set when they have a stone there (height 0 = bottom row). The 7th bit of every column stays
empty, so shifted lines never wrap from one column into the next, and ``stones + bottom`` of a
column is the next free cell in it: the heights need not be stored.

Row layout (int64): PLAYER, OUTCOME, PLY, then the two players' bitboards, then the actions
played, three bits each, 21 to a word.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._native import (PLAYER, PLY, NativeGame, NativeState, board_symmetry, end_turn,
                      flip_left_right)
from ._rng import below, seed_state

ROWS, COLUMNS = 6, 7
STONES = 3  # bitboard of player p at column STONES + p
HISTORY = 5  # actions played: word HISTORY + i // 21 holds action i in bits 3 * (i % 21)
WIDTH = 7
_BOTTOM = sum(1 << (7 * c) for c in range(COLUMNS))  # the bottom cell of every column
_BOARD = sum(0x3F << (7 * c) for c in range(COLUMNS))  # every cell


@njit(cache=True, inline="always")
def _four(stones):
    """Whether a bitboard has four in a row: vertically, horizontally or on either diagonal."""
    for shift in (1, 7, 6, 8):
        pairs = stones & (stones >> shift)
        if pairs & (pairs >> (2 * shift)):
            return True
    return False


@njit(cache=True)
def _play(data, s, col):
    """Plays column ``col`` in row ``s``; returns (reward for the mover, terminal)."""
    player = data[s, PLAYER]
    if player < 0 or col < 0 or col >= COLUMNS:
        raise ValueError("connect4: illegal action")
    occupied = data[s, STONES] | data[s, STONES + 1]
    move = (occupied + (np.int64(1) << (7 * col))) & (np.int64(0x3F) << (7 * col))
    if move == 0:
        raise ValueError("connect4: the column is full")
    stones = data[s, STONES + player] | move
    data[s, STONES + player] = stones
    ply = data[s, PLY]
    data[s, HISTORY + ply // 21] |= col << (3 * (ply % 21))
    data[s, PLY] = ply + 1
    return end_turn(data, s, player, _four(stones), ply + 1 == ROWS * COLUMNS)


@njit(cache=True)
def _apply(data, slots, actions):
    reward = np.zeros(len(slots))
    terminal = np.zeros(len(slots), dtype=np.bool_)
    for k in range(len(slots)):
        reward[k], terminal[k] = _play(data, slots[k], actions[k])
    return reward, terminal


@njit(cache=True)
def _legal(data, slots):
    out = np.zeros((len(slots), COLUMNS), dtype=np.bool_)
    for k in range(len(slots)):
        s = slots[k]
        if data[s, PLAYER] >= 0:
            occupied = data[s, STONES] | data[s, STONES + 1]
            for col in range(COLUMNS):
                out[k, col] = (occupied >> (7 * col + ROWS - 1)) & 1 == 0
    return out


@njit(cache=True)
def _observe(data, slots, viewpoint):
    """[K, 2, 6, 7]; row 0 of a plane is the top of the board, as PettingZoo draws it."""
    out = np.zeros((len(slots), 2, ROWS, COLUMNS), dtype=np.float32)
    for k in range(len(slots)):
        s = slots[k]
        player = viewpoint
        if player < 0:
            player = max(data[s, PLAYER], 0)
        mine, theirs = data[s, STONES + player], data[s, STONES + 1 - player]
        for col in range(COLUMNS):
            for height in range(ROWS):
                bit = np.int64(1) << (7 * col + height)
                if mine & bit:
                    out[k, 0, ROWS - 1 - height, col] = 1.0
                elif theirs & bit:
                    out[k, 1, ROWS - 1 - height, col] = 1.0
    return out


@njit(cache=True)
def _rollout(data, slots, seed):
    out = np.zeros(len(slots))
    for k in range(len(slots)):
        s = slots[k]
        player = data[s, PLAYER]
        if player < 0:
            continue
        mover, waiting = data[s, STONES + player], data[s, STONES + 1 - player]
        occupied = mover | waiting
        ply = data[s, PLY]
        sign = 1.0  # the outcome for the root's player to move when the mover wins
        state = seed_state(seed, k)
        while True:
            moves = (occupied + _BOTTOM) & _BOARD  # the next free cell of every open column
            n = 0
            rest = moves
            while rest:
                rest &= rest - 1
                n += 1
            state, j = below(state, n)
            for _ in range(j):
                moves &= moves - 1
            move = moves & -moves
            mover |= move
            occupied |= move
            ply += 1
            if _four(mover):
                out[k] = sign
                break
            if ply == ROWS * COLUMNS:
                break
            mover, waiting = waiting, mover
            sign = -sign
    return out


class Connect4State(NativeState):
    """A Connect Four position; see games.base.State."""

    __slots__ = ()
    _apply = staticmethod(_apply)
    _legal = staticmethod(_legal)
    _observe = staticmethod(_observe)
    _rollout = staticmethod(_rollout)

    def history(self) -> list[int]:
        row = self._data[0].tolist()
        return [(row[HISTORY + i // 21] >> (3 * (i % 21))) & 7 for i in range(row[PLY])]

    def __str__(self) -> str:
        planes = self.observation(0)
        numbers = " " + " ".join(str(c) for c in range(COLUMNS))
        lines = [numbers]
        for r in range(ROWS):
            marks = ("X" if planes[0, r, c] else "O" if planes[1, r, c] else "."
                     for c in range(COLUMNS))
            lines.append("|" + " ".join(marks) + "|")
        lines.append(numbers)
        lines.append(self._status("XO", "column"))
        return "\n".join(lines)


class Connect4(NativeGame):
    """Connect Four on the standard 6 x 7 board."""

    state_class = Connect4State
    name = "connect4"
    num_actions = COLUMNS
    observation_shape = (2, ROWS, COLUMNS)
    max_game_length = ROWS * COLUMNS
    symmetries = (board_symmetry("flip_left_right", flip_left_right, 1, COLUMNS),)

    def _initial_row(self) -> np.ndarray:
        return np.zeros((1, WIDTH), dtype=np.int64)
