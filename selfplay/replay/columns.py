"""What the replay buffer keeps of every position: one table of columns.

Each :class:`Column` is one preallocated array of the buffer, ``[capacity, *row shape]``. The
table :data:`COLUMNS` is the only place a column is named: the buffer allocates its arrays from
it, :meth:`ReplayBuffer.add <selfplay.replay.buffer.ReplayBuffer.add>` checks and writes the
rows it is given in its order, and the file format saves and loads the arrays by its names (in
its order, which is the order of the arrays in a saved file).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

__all__ = ["COLUMNS", "Column", "RowFacts", "shape_text"]


@dataclass(frozen=True)
class RowFacts:
    """What the shape and dtype of a column's rows depend on."""

    stored_shape: tuple[int, ...]  # one stored observation (one frame for frame stacks)
    num_actions: int  # A, the game's number of distinct actions
    observation_dtype: np.dtype  # how observations are stored


def _observation(facts: RowFacts) -> tuple[int, ...]:
    return facts.stored_shape


def _per_action(facts: RowFacts) -> tuple[int, ...]:
    return (facts.num_actions,)


def _scalar(facts: RowFacts) -> tuple[int, ...]:
    return ()


@dataclass(frozen=True)
class Column:
    """One array of the buffer: a row per slot."""

    name: str  # the buffer's array ``_<name>``, the argument of ``add`` and the array in files
    dtype: np.dtype | None  # None: the buffer's observation dtype
    row_shape: Callable[[RowFacts], tuple[int, ...]]  # one row's shape, from the facts
    fill: Any  # what a slot holds before its first write, and what ``add`` writes when not given
    from_caller: bool  # ``add`` takes it as a [T, ...] argument; else ``add`` derives it per game

    def dtype_for(self, facts: RowFacts) -> np.dtype:
        return facts.observation_dtype if self.dtype is None else self.dtype

    def allocate(self, capacity: int, facts: RowFacts) -> np.ndarray:
        """[capacity, *row shape] filled with ``fill``."""
        shape, dtype = (capacity, *self.row_shape(facts)), self.dtype_for(facts)
        if self.fill == 0:  # zeroed pages are mapped lazily: an empty large buffer costs no memory
            return np.zeros(shape, dtype=dtype)
        return np.full(shape, self.fill, dtype=dtype)


COLUMNS: tuple[Column, ...] = (
    Column("observations", None, _observation, 0, True),
    Column("legal_masks", np.dtype(bool), _per_action, False, True),  # True = legal
    Column("policies", np.dtype(np.float32), _per_action, 0.0, True),  # policy targets
    # Value targets to the end of the game, for the player to move.
    Column("values", np.dtype(np.float32), _scalar, 0.0, True),
    Column("players", np.dtype(np.int8), _scalar, 0, True),  # player to move
    Column("game_ids", np.dtype(np.int64), _scalar, 0, False),  # games numbered 0, 1, ... as added
    Column("move_indices", np.dtype(np.int32), _scalar, 0, False),  # ply in its game, 0 = initial
    # Sampling priorities; ``add`` gives new positions the largest seen so far.
    Column("priorities", np.dtype(np.float64), _scalar, 0.0, True),
    Column("actions", np.dtype(np.int64), _scalar, -1, True),  # -1: not recorded (version 1 files)
    Column("rewards", np.dtype(np.float32), _scalar, 0.0, True),  # of the step, for who acted
    # The search's value of the position, for the player to move; ``add`` defaults it to the value.
    Column("root_values", np.dtype(np.float32), _scalar, 0.0, True),
    Column("game_lengths", np.dtype(np.int32), _scalar, 0, False),  # positions in its game
    Column("ends", np.dtype(np.int8), _scalar, 0, False),  # how its game ended, index into ENDS
    # The policy is a target (a full search; playout cap randomization). Version 1-2 files: all.
    Column("full_search", np.dtype(bool), _scalar, True, True),
)


def shape_text(shape: tuple) -> str:
    """``(3, 2)`` as ``[3, 2]``, as error messages write shapes."""
    return "[" + ", ".join(str(d) for d in shape) + "]"
