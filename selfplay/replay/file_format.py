"""The replay buffer's file: an ``.npz`` of its columns and a JSON header, versioned.

A file holds one array per column of :data:`selfplay.replay.columns.COLUMNS` (the held slots
``[0, size)``) and ``meta``, a JSON string: the format marker, the version, the buffer's
settings and its ring counters. Files are written atomically (temporary file, fsync, rename).

Versions: 1 kept observations, masks, policies, values, players, game ids, move indices and
priorities; 2 added actions, rewards, root values, game lengths and ends; 3 the full-search
flags. Older versions still load: :func:`_upgrade` fills in what they lack.

A resigned game's rewards changed meaning without a version: files written before the
resignation's outcome became a bootstrap hold it as the last move's reward. They read as
written, with no migration: z (the values to the end) is the same either way, and the K-step
windows give such a game's last move its reward of 1 and the step after it a bootstrap of
value - reward = 0, the absorbing end those files recorded.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from selfplay._io import StagedWrite, stage_write
from selfplay.errors import ReplayError
from selfplay.replay.columns import shape_text

if TYPE_CHECKING:
    from selfplay.replay.buffer import ReplayBuffer

__all__ = ["FORMAT", "VERSION", "load", "save", "stage"]

FORMAT = "zeroplay_replay"  # marker in saved files
VERSION = 3
_READABLE = (1, 2, VERSION)


def save(buffer: ReplayBuffer, path: str | Path) -> Path:
    """Writes ``buffer`` to ``path`` (an .npz) atomically; returns the path."""
    return stage(buffer, path).commit()


def stage(buffer: ReplayBuffer, path: str | Path) -> StagedWrite:
    """Writes ``buffer``'s file beside ``path``, to be put in place by ``commit()`` (a run
    folder commits it once the checkpoint it belongs with is written)."""
    size = len(buffer)
    arrays = {name: array[:size] for name, array in buffer._columns().items()}
    meta = np.array(json.dumps(_header(buffer)))
    return stage_write(path, lambda f: np.savez(f, meta=meta, **arrays))


def _header(buffer: ReplayBuffer) -> dict:
    return {
        "format": FORMAT, "version": VERSION, "capacity": buffer.capacity,
        "observation_shape": list(buffer.observation_shape), "num_actions": buffer.num_actions,
        "observation_dtype": buffer.observation_dtype.str, "frame_stack": buffer.frame_stack,
        "prioritized": buffer.prioritized,
        "priority_exponent": buffer.priority_exponent, "size": len(buffer),
        "write_pos": buffer._write_pos, "total_added": buffer.total_added,
        "games_added": buffer.games_added, "max_priority": buffer._max_priority,
    }


def load(cls: type[ReplayBuffer], path: str | Path, *,
         observation_shape: tuple[int, ...] | None, num_actions: int | None,
         repeated_positions: str) -> ReplayBuffer:
    """Reads a buffer written by :func:`save` (see :meth:`ReplayBuffer.load`)."""
    path = Path(path)
    where = f"replay file {str(path)!r}"
    meta, arrays = _read(path, where)
    try:
        shape = tuple(meta["observation_shape"])
        actions = int(meta["num_actions"])
        if observation_shape is not None and shape != tuple(observation_shape):
            raise ReplayError(f"{where} holds observations of shape {shape}, "
                              f"expected {tuple(observation_shape)}")
        if num_actions is not None and actions != num_actions:
            raise ReplayError(f"{where} holds {actions} actions per position, expected {num_actions}")
        buffer = cls(meta["capacity"], shape, actions, prioritized=meta["prioritized"],
                     priority_exponent=meta["priority_exponent"],
                     observation_dtype=np.dtype(meta["observation_dtype"]),
                     frame_stack=int(meta.get("frame_stack", 1)),
                     repeated_positions=repeated_positions)
        size, write_pos = int(meta["size"]), int(meta["write_pos"])
        consistent = (0 <= size <= buffer.capacity and 0 <= write_pos < buffer.capacity
                      and (size == buffer.capacity or write_pos == size)
                      and meta["total_added"] >= size and meta["games_added"] >= 0)
        if not consistent:
            raise ReplayError(f"{where} has inconsistent counters (size {size}, write position "
                              f"{write_pos}, capacity {buffer.capacity})")
        _upgrade(meta["version"], arrays, size)
        for name, target in buffer._columns().items():
            if name not in arrays:
                raise ReplayError(f"{where} lacks the array {name!r}")
            source = arrays[name]
            if source.shape != (size, *target.shape[1:]) or source.dtype != target.dtype:
                raise ReplayError(f"{where}: {name} is {source.dtype}{shape_text(source.shape)}, "
                                  f"expected {target.dtype}{shape_text((size, *target.shape[1:]))}")
            target[:size] = source
    except ReplayError:
        raise
    except (KeyError, TypeError, ValueError) as e:
        raise ReplayError(f"{where} has bad metadata ({type(e).__name__}: {e})") from None
    buffer._restore_counters(size=size, write_pos=write_pos, total_added=int(meta["total_added"]),
                             games_added=int(meta["games_added"]),
                             max_priority=float(meta["max_priority"]))
    return buffer


def _read(path: Path, where: str) -> tuple[dict, dict[str, np.ndarray]]:
    """The header and the arrays of a replay file of a version this code reads."""
    if not path.is_file():
        raise ReplayError(f"{where} not found")
    if not zipfile.is_zipfile(path):  # np.load would try to unpickle anything else
        raise ReplayError(f"{where} is not an .npz file ({path.stat().st_size} bytes, not a zip "
                          f"archive: corrupt, truncated or another format)")
    try:
        with np.load(path, allow_pickle=False) as data:
            if "meta" not in data.files:
                raise ReplayError(f"{where} is not a zeroplay replay buffer (no metadata)")
            meta = json.loads(str(data["meta"]))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise ReplayError(f"{where} is not a zeroplay replay buffer")
            if meta.get("version") not in _READABLE:
                raise ReplayError(f"{where} has format version {meta.get('version')!r}; "
                                  f"this zeroplay reads versions 1 to {VERSION}")
            arrays = {name: data[name] for name in data.files if name != "meta"}
    except ReplayError:
        raise
    except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError, OSError, ...
        raise ReplayError(f"{where} is corrupt or not an .npz file ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''})") from None
    return meta, arrays


def _upgrade(version: int, arrays: dict[str, np.ndarray], size: int) -> None:
    """Adds to ``arrays`` (of a file of ``version``) the columns that version lacks."""
    if version == 1:
        arrays.update(_version_1_columns(arrays, size))
    if version < 3:  # every position had the full search
        arrays["full_search"] = np.ones(size, dtype=bool)


def _version_1_columns(arrays: dict, size: int) -> dict[str, np.ndarray]:
    """What a version 1 file lacks: unknown actions (-1), zero rewards, root values taken to be
    the value targets, every game terminated, and each game's length read off its positions (a
    game whose first positions were overwritten still has its last one, the longest move)."""
    game_ids = arrays["game_ids"].astype(np.int64)
    moves = arrays["move_indices"].astype(np.int64)
    lengths = np.zeros(size, dtype=np.int32)
    if size:
        ids, inverse = np.unique(game_ids, return_inverse=True)
        longest = np.zeros(len(ids), dtype=np.int64)
        np.maximum.at(longest, inverse, moves + 1)
        lengths = longest[inverse].astype(np.int32)
    return {"actions": np.full(size, -1, dtype=np.int64),
            "rewards": np.zeros(size, dtype=np.float32),
            "root_values": arrays["values"].astype(np.float32),
            "game_lengths": lengths, "ends": np.zeros(size, dtype=np.int8)}

