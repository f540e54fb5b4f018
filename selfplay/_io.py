"""Atomic file writes, shared by checkpoints and replay buffers (docs/architecture.md#contracts).

A write goes to a hidden temporary file in the target's directory (``.<name>.<random>.tmp``),
which is flushed, fsynced and renamed over the target with ``os.replace``; the directory is then
fsynced so that the rename itself survives a crash. Readers see the old file or the new one,
never a partial one, and a failed or interrupted write leaves the old file as it was.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import BinaryIO, Callable

__all__ = ["atomic_write"]

_FILE_MODE = 0o666  # before the umask, as open() creates files (mkstemp would give 0600)
_NAME_TRIES = 100  # random temporary names tried before giving up (a clash is already rare)


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Writes ``path`` atomically with ``write(f)``, ``f`` a binary file open for writing.

    The parent directory is created if needed. If ``write`` raises (or the process is
    interrupted), the temporary file is removed and ``path`` is left untouched; a process
    killed outright can leave a ``.<name>.*.tmp`` file behind, never a partial ``path``.

    Returns:
      ``path`` as a Path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp, fd = _create_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _create_temporary(path: Path) -> tuple[Path, int]:
    """A new hidden file beside ``path`` and its descriptor (created with O_EXCL)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(_NAME_TRIES):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            return tmp, os.open(tmp, flags, _FILE_MODE)
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {str(path)!r} after {_NAME_TRIES} tries")


def _fsync_dir(directory: Path) -> None:
    """Makes a rename in ``directory`` durable (best effort: not every platform allows it)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
