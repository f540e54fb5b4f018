"""What the native games share: states kept as one row of their pool's array, the array pool,
and the dihedral symmetries of a square board.

Every native game keeps a position in one row of a small integer array, the same row layout in
the pool (``[capacity, W]``) and in a State (``[1, W]``), and steps it with the same numba
kernels. So a State and a pool slot convert by copying one row, and the State methods are the
kernels applied to slot 0 of a one-row array.

A row starts with three shared columns (``PLAYER``, ``OUTCOME``, ``PLY``); a game lays out the
rest. Each game supplies four kernels on ``(data [N, W], slots [K] int64, ...)``:

- ``apply(data, slots, actions) -> (reward [K] float64, terminal [K] bool)``, raising
  ValueError on an illegal action;
- ``legal(data, slots) -> [K, A] bool``;
- ``observe(data, slots, viewpoint) -> [K, *observation_shape] float32``: from ``viewpoint``'s
  point of view, or with ``viewpoint = -1`` from each slot's player to move (player 0 where the
  game is over, as games.pool.ObjectStatePool does);
- ``rollout(data, slots, seed) -> [K] float64``: one uniformly random playout per slot, the
  outcome for the player to move there (0 where the game is over), slots unchanged.

Each game writes its own short loop over the slots around its step function: a shared kernel
taking the step function as an argument is neither cached by numba nor cheap to call.
Inner loops are written out too: in numba a helper call with an array argument costs more than
a line scan of a small board.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numba import njit

from ._rng import draw_seed
from .base import TERMINAL, Symmetry
from .pool import play_actions

PLAYER = 0  # player to move, or TERMINAL once the game is over
OUTCOME = 1  # the final return of player 0 (+1, -1, 0); 0 until the end
PLY = 2  # number of actions played

# The slot of a State's one-row array. Left writeable (never written): a read-only array would
# make numba compile every kernel a second time.
_SLOT0 = np.zeros(1, dtype=np.int64)


@njit(cache=True)
def copy_rows(data, src, dst):
    """Row ``dst[k]`` becomes a copy of row ``src[k]``, in order (as ObjectStatePool does)."""
    for k in range(len(src)):
        data[dst[k]] = data[src[k]]


@njit(cache=True)
def players(data, slots):
    """[K] int64: the player to move in each row, TERMINAL where over."""
    out = np.empty(len(slots), dtype=np.int64)
    for k in range(len(slots)):
        out[k] = data[slots[k], PLAYER]
    return out


@njit(cache=True)
def end_turn(data, s, player, won, full):
    """Ends ``player``'s move in row ``s``: a win or (else) a full board ends the game, otherwise
    the other player is to move. Returns (reward for the mover, terminal)."""
    if won:
        data[s, PLAYER] = TERMINAL
        data[s, OUTCOME] = 1 if player == 0 else -1
        return 1.0, True
    if full:
        data[s, PLAYER] = TERMINAL
        return 0.0, True
    data[s, PLAYER] = 1 - player
    return 0.0, False


class NativeState:
    """A two-player zero-sum board game position held as one row of its pool's layout."""

    # Set by each game's State subclass: numba kernels (see the module docstring).
    _apply: ClassVar
    _legal: ClassVar
    _observe: ClassVar
    _rollout: ClassVar

    __slots__ = ("_game", "_data")
    truncated = False  # a board game ends by its rules only (games.base.State)

    def __init__(self, game: "NativeGame", data: np.ndarray):
        self._game = game
        self._data = data  # [1, W]: this position, in the pool's row layout

    def current_player(self) -> int:
        return int(self._data[0, PLAYER])

    def is_terminal(self) -> bool:
        return bool(self._data[0, PLAYER] == TERMINAL)

    def legal_actions_mask(self) -> np.ndarray:
        return type(self)._legal(self._data, _SLOT0)[0]

    def legal_actions(self) -> list[int]:
        return np.flatnonzero(self.legal_actions_mask()).tolist()

    def apply_action(self, action: int) -> None:
        action = int(action)
        num_actions = self._game.num_actions
        if self.is_terminal():
            raise ValueError(f"{self._game.name}: action {action} played after the end of the game")
        if not 0 <= action < num_actions:
            raise ValueError(
                f"{self._game.name}: expected an action id in 0..{num_actions - 1}, got {action}")
        if not self.legal_actions_mask()[action]:
            raise ValueError(f"{self._game.name}: action {action} is illegal here; "
                             f"legal actions are {self.legal_actions()}")
        type(self)._apply(self._data, _SLOT0, np.array([action], dtype=np.int64))

    def clone(self) -> "NativeState":
        return type(self)(self._game, self._data.copy())

    def returns(self) -> np.ndarray:
        outcome = float(self._data[0, OUTCOME])
        return np.array([outcome, 0.0 - outcome])  # no -0.0 in a draw

    def rewards(self) -> np.ndarray:
        return np.zeros(2)

    def observation(self, player: int) -> np.ndarray:
        if player not in (0, 1):
            raise ValueError(f"{self._game.name}: expected player 0 or 1, got {player}")
        return type(self)._observe(self._data, _SLOT0, player)[0]

    def history(self) -> list[int]:
        raise NotImplementedError

    def _status(self, marks: str, how: str) -> str:
        """The line under a board: who is to move and ``how`` (the action ids), or how the game
        ended."""
        player = self.current_player()
        if player != TERMINAL:
            return f"{marks[player]} (player {player}) to move; action = {how}"
        outcome = self._data[0, OUTCOME]
        if outcome == 0:
            return "game over: draw"
        winner = 0 if outcome > 0 else 1
        return f"game over: {marks[winner]} (player {winner}) won"

    def __repr__(self) -> str:
        return f"{type(self).__name__}(history={self.history()})"


class NativePool:
    """``capacity`` slots of a native game in one ``[capacity, W]`` array (games.base.StatePool).

    Every method is one numpy operation or one kernel call, whatever the number of slots.
    ``slots`` and ``actions`` are int64 arrays. Slots start as the initial position.
    """

    def __init__(self, game: "NativeGame", capacity: int):
        if capacity < 1:
            raise ValueError(f"{game.name}: a pool needs a capacity of at least 1, got {capacity}")
        initial = game.new_initial_state()._data
        self.game = game
        self.capacity = int(capacity)
        self._data = np.repeat(initial, capacity, axis=0)  # [capacity, W]
        cls = game.state_class
        self._state_class = cls
        self._apply = cls._apply
        self._legal = cls._legal
        self._observe = cls._observe
        self._rollout = cls._rollout

    def set_state(self, slot: int, state: NativeState) -> None:
        if type(state) is not self._state_class or state._game != self.game:
            raise ValueError(f"expected a state of {self.game!r}, got {state!r}")
        self._data[slot] = state._data[0]

    def get_state(self, slot: int) -> NativeState:
        return self._state_class(self.game, self._data[slot:slot + 1].copy())

    def copy(self, src: np.ndarray, dst: np.ndarray) -> None:
        copy_rows(self._data, src, dst)

    def apply(self, slots: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._apply(self._data, slots, actions)

    def current_player(self, slots: np.ndarray) -> np.ndarray:
        return players(self._data, slots)

    def legal_mask(self, slots: np.ndarray) -> np.ndarray:
        return self._legal(self._data, slots)

    def observations(self, slots: np.ndarray) -> np.ndarray:
        return self._observe(self._data, slots, -1)

    def rollout(self, slots: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self._rollout(self._data, slots, draw_seed(rng))


class NativeGame:
    """The facts shared by the native games; subclasses set the rest of games.base.Game."""

    state_class: ClassVar[type[NativeState]]
    name: str
    num_actions: int
    observation_shape: tuple[int, ...]
    max_game_length: int
    symmetries: tuple[Symmetry, ...]
    num_players = 2
    zero_sum = True
    discount = 1.0
    # Board positions: one float32 observation each, one fixed start (games.base.Game).
    frame_stack = 1
    observation_storage = np.float32
    seeded_episodes = False

    def _initial_row(self) -> np.ndarray:
        """[1, W] the initial position in the row layout."""
        raise NotImplementedError

    def _options(self) -> dict:
        """The constructor's options (two games are equal when their options are)."""
        return {}

    def new_initial_state(self) -> NativeState:
        return self.state_class(self, self._initial_row())

    def check_cloneable(self) -> None:
        """A state is one array row: its copy is exact."""

    def new_pool(self, capacity: int) -> NativePool:
        return NativePool(self, capacity)

    def state_from_actions(self, actions: list[int]) -> NativeState:
        return play_actions(self, [int(a) for a in actions])

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other._options() == self._options()

    def __hash__(self) -> int:
        return hash((type(self).__name__, tuple(sorted(self._options().items()))))

    def __repr__(self) -> str:
        options = ", ".join(f"{key}={value!r}" for key, value in self._options().items())
        return f"{type(self).__name__}({options})"


# --- square boards (gomoku, tictactoe, othello) ------------------------------------------------
# Row layout (int16): PLAYER, OUTCOME, PLY, SIZE, IN_A_ROW (gomoku's k; 0 for othello), then the
# cells row-major (0 empty, 1 player 0's stone, 2 player 1's), then the actions played.

SIZE = 3
IN_A_ROW = 4
CELLS = 5


def board_row(size: int, k: int, max_game_length: int) -> np.ndarray:
    """[1, W] int16: an empty square board in the row layout."""
    row = np.zeros((1, CELLS + size * size + max_game_length), dtype=np.int16)
    row[0, SIZE] = size
    row[0, IN_A_ROW] = k
    return row


@njit(cache=True)
def observe_board(data, slots, viewpoint):
    """[K, 2, size, size] float32: the viewer's stones, then the opponent's (see NativeState)."""
    size = data[0, SIZE]
    out = np.zeros((len(slots), 2, size, size), dtype=np.float32)
    for k in range(len(slots)):
        s = slots[k]
        player = viewpoint
        if player < 0:
            player = max(data[s, PLAYER], 0)
        for r in range(size):
            for c in range(size):
                stone = data[s, CELLS + r * size + c]
                if stone == player + 1:
                    out[k, 0, r, c] = 1.0
                elif stone != 0:
                    out[k, 1, r, c] = 1.0
    return out


class BoardState(NativeState):
    """A square-board position (row layout above); subclasses set the rule kernels."""

    __slots__ = ()
    _observe = staticmethod(observe_board)
    _marks = ".XO"  # empty, player 0, player 1

    def history(self) -> list[int]:
        row = self._data[0]
        start = CELLS + int(row[SIZE]) ** 2
        return row[start:start + int(row[PLY])].tolist()

    def __str__(self) -> str:
        """The board with column numbers on top and row numbers on the left."""
        size = int(self._data[0, SIZE])
        cells = self._data[0, CELLS:CELLS + size * size].reshape(size, size)
        width = len(str(size - 1))
        lines = [" " * (width + 1) + " ".join(str(c).rjust(width) for c in range(size))]
        for r in range(size):
            marks = " ".join(self._marks[v].rjust(width) for v in cells[r])
            lines.append(f"{str(r).rjust(width)} {marks}")
        lines.append(self._status(self._marks[1:], f"row * {size} + column"))
        return "\n".join(lines)


# --- symmetries --------------------------------------------------------------------------------
# Module-level functions, not lambdas, so that games (and their symmetries) pickle.

def _rot90(x):
    return np.ascontiguousarray(np.rot90(x, 1, axes=(-2, -1)))


def _rot180(x):
    return np.ascontiguousarray(np.rot90(x, 2, axes=(-2, -1)))


def _rot270(x):
    return np.ascontiguousarray(np.rot90(x, 3, axes=(-2, -1)))


def flip_left_right(x):
    """Mirrors ``[..., H, W]`` boards left to right."""
    return np.ascontiguousarray(x[..., ::-1])


def _flip_up_down(x):
    return np.ascontiguousarray(x[..., ::-1, :])


def _transpose(x):
    return np.ascontiguousarray(np.swapaxes(x, -1, -2))


def _anti_transpose(x):
    return _rot180(_transpose(x))


_DIHEDRAL = (
    ("rot90", _rot90), ("rot180", _rot180), ("rot270", _rot270),
    ("flip_left_right", flip_left_right), ("flip_up_down", _flip_up_down),
    ("transpose", _transpose), ("anti_transpose", _anti_transpose),
)


def board_symmetry(name, transform, height: int, width: int, extra_actions: int = 0) -> Symmetry:
    """The Symmetry of ``transform`` for a game whose actions are cells ``row * width + col``,
    followed by ``extra_actions`` actions (such as a pass) that map to themselves."""
    cells = transform(np.arange(height * width).reshape(height, width)).ravel()
    extra = np.arange(height * width, height * width + extra_actions)
    return Symmetry(name, np.concatenate([cells, extra]).astype(np.int64), transform)


def dihedral_symmetries(size: int, extra_actions: int = 0) -> tuple[Symmetry, ...]:
    """The 7 non-identity symmetries of a ``size`` x ``size`` board (see board_symmetry)."""
    return tuple(board_symmetry(name, transform, size, size, extra_actions)
                 for name, transform in _DIHEDRAL)
