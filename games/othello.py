"""Othello (Reversi) on 8 x 8 with the standard start; black (player 0, X) moves first.

Action ``row * 8 + col`` places a disc; action 64 passes, legal only (and then the only legal
action) when the player to move has no placing move. A placing move must flip at least one line
of opponent discs. The game ends when neither player can place; the player with more discs
wins, equal counts draw.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._native import (CELLS, OUTCOME, PLAYER, PLY, BoardState, NativeGame, board_row,
                      dihedral_symmetries)
from ._rng import below, seed_state
from .base import TERMINAL

SIZE = 8
PASS = SIZE * SIZE
# Every pass is followed by a placing move (else the game would have ended), and there are at
# most 60 placing moves: 120 actions bound a game.
MAX_GAME_LENGTH = 2 * (SIZE * SIZE - 4)


@njit(cache=True)
def _flips(data, s, cell, me, flip):
    """How many opponent discs a disc of ``me`` at ``cell`` of row ``s`` brackets. With
    ``flip``, turns them over; without, stops at the first line (returns 0 or more than 0)."""
    r0, c0 = cell // SIZE, cell % SIZE
    total = 0
    for d in range(9):  # the 8 directions, as (d // 3 - 1, d % 3 - 1) for d other than 4
        dr, dc = d // 3 - 1, d % 3 - 1
        if d == 4:
            continue
        r, c = r0 + dr, c0 + dc
        between = 0
        while 0 <= r < SIZE and 0 <= c < SIZE and data[s, CELLS + r * SIZE + c] == 3 - me:
            between += 1
            r += dr
            c += dc
        if between and 0 <= r < SIZE and 0 <= c < SIZE and data[s, CELLS + r * SIZE + c] == me:
            if not flip:
                return between
            for i in range(1, between + 1):
                data[s, CELLS + (r0 + i * dr) * SIZE + c0 + i * dc] = me
            total += between
    return total


@njit(cache=True)
def _placements(data, s, me, out, first_only):
    """Writes the cells of row ``s`` where ``me`` can place into ``out`` and returns how many;
    with ``first_only``, stops at the first."""
    n = 0
    for cell in range(SIZE * SIZE):
        if data[s, CELLS + cell] == 0 and _flips(data, s, cell, me, False):
            out[n] = cell
            n += 1
            if first_only:
                break
    return n


@njit(cache=True)
def _play(data, s, action, scratch):
    """Plays ``action`` in row ``s``; returns (reward for the mover, terminal). ``scratch`` is
    an int64 array of 64."""
    player = data[s, PLAYER]
    if player < 0 or action < 0 or action > PASS:
        raise ValueError("othello: illegal action")
    me = player + 1
    opponent = 2 - player
    if action == PASS:
        if _placements(data, s, me, scratch, True):
            raise ValueError("othello: pass is illegal while a disc can be placed")
    else:
        if data[s, CELLS + action] != 0:
            raise ValueError("othello: the cell is taken")
        if _flips(data, s, action, me, True) == 0:
            raise ValueError("othello: the disc flips nothing")
        data[s, CELLS + action] = me
    ply = data[s, PLY]
    data[s, CELLS + SIZE * SIZE + ply] = action
    data[s, PLY] = ply + 1
    if _placements(data, s, opponent, scratch, True) or _placements(data, s, me, scratch, True):
        data[s, PLAYER] = 1 - player  # who passes next if only ``me`` can place
        return 0.0, False
    balance = 0
    for cell in range(SIZE * SIZE):
        if data[s, CELLS + cell] == 1:
            balance += 1
        elif data[s, CELLS + cell] == 2:
            balance -= 1
    outcome = 1 if balance > 0 else -1 if balance < 0 else 0
    data[s, PLAYER] = TERMINAL
    data[s, OUTCOME] = outcome
    return float(outcome if player == 0 else -outcome), True


@njit(cache=True)
def _apply(data, slots, actions):
    reward = np.zeros(len(slots))
    terminal = np.zeros(len(slots), dtype=np.bool_)
    scratch = np.empty(SIZE * SIZE, dtype=np.int64)
    for k in range(len(slots)):
        reward[k], terminal[k] = _play(data, slots[k], actions[k], scratch)
    return reward, terminal


@njit(cache=True)
def _legal(data, slots):
    out = np.zeros((len(slots), PASS + 1), dtype=np.bool_)
    moves = np.empty(SIZE * SIZE, dtype=np.int64)
    for k in range(len(slots)):
        s = slots[k]
        if data[s, PLAYER] < 0:
            continue
        n = _placements(data, s, data[s, PLAYER] + 1, moves, False)
        for i in range(n):
            out[k, moves[i]] = True
        if n == 0:
            out[k, PASS] = True
    return out


@njit(cache=True)
def _rollout(data, slots, seed):
    out = np.zeros(len(slots))
    playout = np.empty((1, data.shape[1]), dtype=data.dtype)
    moves = np.empty(SIZE * SIZE, dtype=np.int64)
    for k in range(len(slots)):
        playout[0] = data[slots[k]]
        player = playout[0, PLAYER]
        if player < 0:
            continue
        state = seed_state(seed, k)
        while True:
            n = _placements(playout, 0, playout[0, PLAYER] + 1, moves, False)
            action = PASS
            if n:
                state, j = below(state, n)
                action = moves[j]
            _, terminal = _play(playout, 0, action, moves)
            if terminal:
                out[k] = playout[0, OUTCOME] if player == 0 else -playout[0, OUTCOME]
                break
    return out


class OthelloState(BoardState):
    """An Othello position; see games.base.State."""

    __slots__ = ()
    _apply = staticmethod(_apply)
    _legal = staticmethod(_legal)
    _rollout = staticmethod(_rollout)

    def __str__(self) -> str:
        text = super().__str__()
        if self.legal_actions() == [PASS]:
            text += f"; no disc can be placed: pass with {PASS}"
        return text


class Othello(NativeGame):
    """Othello on the standard 8 x 8 board."""

    state_class = OthelloState
    name = "othello"
    size = SIZE
    num_actions = PASS + 1
    observation_shape = (2, SIZE, SIZE)
    max_game_length = MAX_GAME_LENGTH
    symmetries = dihedral_symmetries(SIZE, extra_actions=1)

    def _initial_row(self) -> np.ndarray:
        row = board_row(SIZE, 0, MAX_GAME_LENGTH)
        centre = SIZE // 2
        for r, c, stone in ((centre - 1, centre - 1, 2), (centre, centre, 2),
                            (centre - 1, centre, 1), (centre, centre - 1, 1)):
            row[0, CELLS + r * SIZE + c] = stone
        return row
