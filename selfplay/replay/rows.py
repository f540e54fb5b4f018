"""The rows :meth:`ReplayBuffer.add <selfplay.replay.buffer.ReplayBuffer.add>` writes: its
arguments checked, in the columns' dtypes, with the columns derived per game filled in.

Nothing is written before every check has passed, so a bad call leaves the buffer as it was.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from selfplay.errors import ReplayError
from selfplay.replay.columns import COLUMNS, RowFacts, shape_text
from selfplay.trajectory import ENDS

__all__ = ["checked_rows"]

_COMPACT_EXACT = (np.uint8, np.int8, np.int16, np.bool_)  # dtypes that must hold observations exactly


def checked_rows(arguments: dict[str, Any], facts: RowFacts, *, game_lengths: Any, ends: Any,
                 first_game_id: int, max_priority: float
                 ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The [T, ...] rows of every column, by name, and the [G] game lengths, for ``add``.

    Args:
      arguments: ``add``'s per-position arrays by column name (None where not given).
      facts: the buffer's row facts.
      game_lengths, ends: ``add``'s arguments of the same names.
      first_game_id: the id the first game gets (the buffer's games added so far).
      max_priority: the priority of positions given none (the largest seen so far).

    Raises:
      ReplayError: naming the first argument that does not fit.
    """
    observations = np.asarray(arguments["observations"])
    if observations.ndim == 0 or len(observations) == 0:
        raise ReplayError(f"observations must be [T, {', '.join(map(str, facts.stored_shape))}] "
                          f"with T >= 1 positions, got {shape_text(observations.shape)}")
    t = len(observations)
    arguments = {**arguments, "observations": observations}
    if arguments["priorities"] is not None:
        arguments["priorities"] = np.asarray(arguments["priorities"], dtype=np.float64)
    rows: dict[str, np.ndarray] = {}
    for column in COLUMNS:  # shapes first, in the table's order: the first wrong one is named
        if not column.from_caller or arguments[column.name] is None:
            continue
        rows[column.name] = np.asarray(arguments[column.name])
        shape = (t, *column.row_shape(facts))
        if rows[column.name].shape != shape:
            raise ReplayError(f"{column.name} must have shape {shape_text(shape)} for {t} "
                              f"positions, got {shape_text(rows[column.name].shape)}")
    if rows["legal_masks"].dtype != bool:
        raise ReplayError(f"legal_masks must be bool (True = legal), got {rows['legal_masks'].dtype}")
    lengths = np.array([t] if game_lengths is None else game_lengths, dtype=np.int64).reshape(-1)
    if lengths.sum() != t or np.any(lengths < 1):
        raise ReplayError(f"game_lengths must be >= 1 each and sum to {t} positions, got {lengths.tolist()}")
    rows["policies"] = rows["policies"].astype(np.float32, copy=False)
    rows["values"] = rows["values"].astype(np.float32, copy=False)
    if not (np.isfinite(rows["policies"]).all() and np.isfinite(rows["values"]).all()):
        raise ReplayError("policies and values must be finite")
    if "priorities" in rows:
        if not np.isfinite(rows["priorities"]).all() or np.any(rows["priorities"] < 0):
            raise ReplayError("priorities must be finite and >= 0")
    else:
        rows["priorities"] = np.full(t, max_priority)
    rows["observations"] = observations.astype(facts.observation_dtype, copy=False)
    if (facts.observation_dtype.type in _COMPACT_EXACT
            and not np.array_equal(rows["observations"], observations)):
        raise ReplayError(f"observations are not exactly representable as {facts.observation_dtype}")
    end_names = ["terminated"] * len(lengths) if ends is None else list(ends)
    if len(end_names) != len(lengths) or any(e not in ENDS for e in end_names):
        raise ReplayError(f"ends must name how each of the {len(lengths)} games ended "
                          f"({', '.join(ENDS)}), got {end_names!r}")
    if "full_search" in rows and rows["full_search"].dtype != bool:
        raise ReplayError(f"full_search must be bool, got {rows['full_search'].dtype}")
    for name in ("rewards", "root_values"):
        if name in rows and not np.isfinite(rows[name].astype(np.float64)).all():
            raise ReplayError(f"{name} must be finite")
    rows.setdefault("root_values", rows["values"])
    for column in COLUMNS:  # the rest not given: the column's fill
        if column.from_caller and column.name not in rows:
            rows[column.name] = np.full(t, column.fill, column.dtype_for(facts))
    rows["actions"] = rows["actions"].astype(np.int64)
    if np.any((rows["actions"] < -1) | (rows["actions"] >= facts.num_actions)):
        raise ReplayError(f"actions must lie in [0, {facts.num_actions})")
    starts = np.cumsum(lengths) - lengths
    rows["game_ids"] = np.repeat(first_game_id + np.arange(len(lengths), dtype=np.int64), lengths)
    rows["move_indices"] = np.arange(t) - np.repeat(starts, lengths)
    rows["game_lengths"] = np.repeat(lengths, lengths)
    rows["ends"] = np.repeat([ENDS.index(e) for e in end_names], lengths)
    return {column.name: rows[column.name].astype(column.dtype_for(facts), copy=False)
            for column in COLUMNS}, lengths

