"""Training checkpoints: atomic writes, safe loads, clear errors (docs/architecture.md#contracts).

A checkpoint is one torch file holding a plain dict: tensors, containers and str/int/float/bool/
None only, so that ``torch.load(path, weights_only=True)`` reads it without unpickling code.
It carries a format marker, the run's config (a plain dict, see ``selfplay.config.config_to_dict``),
the game and its options, the training step, the network version and the network spec (what the
network factory needs to rebuild the module before loading ``model_state``).

Files in a run directory are named ``ckpt_<step>.pt`` (:func:`checkpoint_path`); a save writes a
hidden temporary file in the same directory, fsyncs it and renames it over the target, so a crash
mid-save leaves every earlier checkpoint intact and never a half-written ``ckpt_*.pt``.
"""

from __future__ import annotations

import pickle
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from selfplay._io import atomic_write
from selfplay.errors import CheckpointError

__all__ = [
    "FORMAT_KEY",
    "FORMAT_VERSION",
    "Checkpoint",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "checkpoint_path",
    "list_checkpoints",
    "latest_checkpoint",
    "prune_checkpoints",
]

FORMAT_KEY = "zeroplay_checkpoint"
"""The marker key of a zeroplay checkpoint; its value is the format version."""

FORMAT_VERSION = 1
"""The checkpoint format this code writes and reads."""

_NAME = re.compile(r"ckpt_(\d+)\.pt")  # checkpoint file names; temporary files never match
_FIELDS = ("game", "game_options", "config", "step", "network_version", "network_spec",
           "model_state", "optimizer_state", "extra")


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint."""

    path: Path  # where it was read from
    format_version: int  # FORMAT_VERSION
    game: str  # the game's registry name, e.g. "connect4"
    game_options: dict  # options the game was made with, e.g. {"rows": 6}; {} for none
    config: dict  # the TrainConfig as a plain dict (selfplay.config.config_from_dict rebuilds it)
    step: int  # training steps taken when it was written
    network_version: int  # version of the weights (what actors report with their games)
    network_spec: dict  # what the network factory needs to rebuild the module (kind, sizes)
    model_state: dict  # the module's state_dict (tensors on map_location)
    optimizer_state: dict | None  # the optimizer's state_dict, None if not saved
    extra: dict  # anything else the writer stored (plain values only); {} for none


def _check_plain(value: Any, where: str) -> None:
    """TypeError unless ``value`` holds only what ``weights_only=True`` loads back."""
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, (str, int)):
                raise TypeError(f"{where} has a key {key!r} of type {type(key).__name__}; "
                                f"checkpoint keys must be str or int")
            _check_plain(item, f"{where}[{key!r}]")
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_plain(item, f"{where}[{i}]")
        return
    raise TypeError(f"{where} is a {type(value).__module__}.{type(value).__qualname__}; a checkpoint "
                    f"holds only tensors, dict/list/tuple, str, int, float, bool and None")


def save_checkpoint(path: str | Path, *, model_state: dict, optimizer_state: dict | None = None,
                    config: dict, game: str, game_options: dict, step: int, network_version: int,
                    network_spec: dict, extra: dict | None = None) -> Path:
    """Writes a checkpoint to ``path`` atomically and returns the path.

    The payload is written to a temporary file in the same directory, flushed and fsynced, then
    renamed over ``path`` (``os.replace``): readers see the old file or the new one, never a
    partial one. Nothing is written when the payload is refused.

    Args:
      path: the target file, usually ``checkpoint_path(run_dir, step)``; its directory is made.
      model_state: the network's ``state_dict()``.
      optimizer_state: the optimizer's ``state_dict()``, or None.
      config: the run's config as a plain dict (``config_to_dict``).
      game, game_options: the game's name and the options it was made with.
      step: training steps taken; network_version: version of these weights (both >= 0).
      network_spec: plain description of the network, to rebuild it before loading weights.
      extra: other plain values to keep (e.g. counters, Elo history).

    Raises:
      TypeError: a value ``torch.load(weights_only=True)`` could not read back (numpy arrays,
        arbitrary objects), naming where it sits.
    """
    path = Path(path)
    for name, value in (("step", step), ("network_version", network_version)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    if not isinstance(game, str) or not game:
        raise ValueError(f"game must be a non-empty string, got {game!r}")
    payload = {
        FORMAT_KEY: FORMAT_VERSION,
        "game": game,
        "game_options": dict(game_options),
        "config": dict(config),
        "step": step,
        "network_version": network_version,
        "network_spec": dict(network_spec),
        "model_state": dict(model_state),
        "optimizer_state": None if optimizer_state is None else dict(optimizer_state),
        "extra": {} if extra is None else dict(extra),
    }
    for key, value in payload.items():
        _check_plain(value, key)

    return atomic_write(path, lambda f: torch.save(payload, f))


def _reason(error: BaseException) -> str:
    """The gist of a torch.load error, on one short line."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(error))
    unsupported = re.search(r"Unsupported global: GLOBAL [\w.]+", text)
    if unsupported:
        return unsupported.group(0)
    first = text.strip().split(". ")[0].splitlines()[0] if text.strip() else ""
    return f"{type(error).__name__}: {first[:160]}" if first else type(error).__name__


def load_checkpoint(path: str | Path, expected_game: str | None = None,
                    map_location: Any = "cpu") -> Checkpoint:
    """Reads a checkpoint written by :func:`save_checkpoint` (``weights_only=True``).

    Args:
      path: the checkpoint file.
      expected_game: if given, the game the checkpoint must be for.
      map_location: where tensors go, as for ``torch.load``.

    Raises:
      CheckpointError: (one line) the file is missing or a directory, not a readable torch file
        (corrupt, truncated, holding code objects), not a zeroplay checkpoint (e.g. a bare
        state_dict), of another format version or missing fields, or for another game.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} not found")
    if path.is_dir():
        raise CheckpointError(f"checkpoint {str(path)!r} is a directory, not a checkpoint file "
                              f"(latest_checkpoint(run_dir) finds the newest in a run directory)")
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; this checks its end too
        size = path.stat().st_size
        raise CheckpointError(f"checkpoint {str(path)!r} is not a torch file ({size} bytes, not a "
                              f"zip archive: corrupt, truncated or another format)")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as e:
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read with weights_only=True: "
                              f"damaged, or holds objects other than tensors and plain values "
                              f"({_reason(e)})") from None
    except Exception as e:  # torch raises RuntimeError, EOFError, ... for damaged archives
        raise CheckpointError(f"checkpoint {str(path)!r} is a damaged torch file ({_reason(e)})") from None
    if not isinstance(payload, dict) or FORMAT_KEY not in payload:
        what = "a bare state_dict?" if isinstance(payload, dict) else f"it holds a {type(payload).__name__}"
        raise CheckpointError(f"{str(path)!r} is a torch file but not a zeroplay checkpoint "
                              f"(no {FORMAT_KEY!r} marker; {what})")
    version = payload[FORMAT_KEY]
    if version != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has format version {version!r}; "
                              f"this zeroplay reads version {FORMAT_VERSION}")
    missing = [name for name in _FIELDS if name not in payload]
    if missing:
        raise CheckpointError(f"checkpoint {str(path)!r} lacks {', '.join(missing)}")
    if expected_game is not None and payload["game"] != expected_game:
        raise CheckpointError(f"checkpoint {str(path)!r} is for game {payload['game']!r}, "
                              f"not {expected_game!r}")
    return Checkpoint(path=path, format_version=version,
                      **{name: payload[name] for name in _FIELDS})


def checkpoint_path(run_dir: str | Path, step: int) -> Path:
    """``run_dir/ckpt_<step>.pt``, the step zero-padded to 6 digits (more digits past 999999)."""
    if not isinstance(step, int) or isinstance(step, bool) or step < 0:
        raise ValueError(f"step must be an integer >= 0, got {step!r}")
    return Path(run_dir) / f"ckpt_{step:06d}.pt"


def list_checkpoints(run_dir: str | Path) -> list[tuple[int, Path]]:
    """``(step, path)`` of every checkpoint file in ``run_dir``, by increasing step.

    Temporary files of an unfinished save and other files are ignored; a missing directory has
    none."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    found = []
    for entry in run_dir.iterdir():
        match = _NAME.fullmatch(entry.name)
        if match and entry.is_file():
            found.append((int(match.group(1)), entry))
    return sorted(found)


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The checkpoint in ``run_dir`` with the highest step, or None if there is none."""
    found = list_checkpoints(run_dir)
    return found[-1][1] if found else None


def prune_checkpoints(run_dir: str | Path, *, keep_last: int, keep_every: int,
                      keep_steps: tuple[int, ...] = ()) -> list[Path]:
    """Deletes the checkpoints of ``run_dir`` that no rule keeps; returns the deleted paths.

    Kept: the newest ``keep_last`` (0 keeps all), every step that is a multiple of
    ``keep_every`` (0: none), and the steps in ``keep_steps`` (e.g. the arena's anchor). The
    newest checkpoint is always kept, so ``--resume`` always has one to start from.
    """
    if keep_last < 0 or keep_every < 0:
        raise ValueError(f"keep_last and keep_every must be >= 0, got {keep_last} and {keep_every}")
    found = list_checkpoints(run_dir)
    if keep_last == 0 or not found:
        return []
    newest = {step for step, _ in found[-max(keep_last, 1):]}
    deleted = []
    for step, path in found:
        if step in newest or step in keep_steps or (keep_every and step % keep_every == 0):
            continue
        path.unlink(missing_ok=True)
        deleted.append(path)
    return deleted
