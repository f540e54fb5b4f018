"""Atomic file writes, shared by checkpoints and replay buffers (docs/architecture.md#contracts).

A write goes to a hidden temporary file in the target's directory (``.<name>.<random>.tmp``),
which is flushed, fsynced and renamed over the target with ``os.replace``; the directory is then
fsynced so that the rename itself survives a crash. Readers see the old file or the new one,
never a partial one, and a failed or interrupted write leaves the old file as it was.

A write can also be staged (:func:`stage_write`): written and fsynced beside its target, put in
place later by :meth:`StagedWrite.commit`. A run folder stages its buffer, writes the
checkpoint, then commits the buffer, so that a write that fails leaves the newest checkpoint
with the buffer it was saved with.
"""

from __future__ import annotations

import os
import re
import secrets
from pathlib import Path
from typing import BinaryIO, Callable

__all__ = ["RunWriteError", "StagedWrite", "atomic_write", "remove_temporaries", "stage_write"]

_FILE_MODE = 0o666  # before the umask, as open() creates files (mkstemp would give 0600)
_NAME_TRIES = 100  # random temporary names tried before giving up (a clash is already rare)
_TEMPORARY = re.compile(r"\..+\.[0-9a-f]{8}\.tmp")  # the names _create_temporary gives


class RunWriteError(RuntimeError):
    """A write of a training run's files failed (no space, read-only, permission, quota).

    Not a user mistake (those are ValueErrors, exit 2): the CLI prints its one line, which says
    what could not be written and where the run can resume, and exits 1."""


class StagedWrite:
    """A file written and fsynced beside ``path``, not yet in its place."""

    def __init__(self, path: Path, temporary: Path):
        self.path = path
        self.temporary = temporary

    def commit(self) -> Path:
        """Renames the file over ``path`` (atomically); on failure it is removed."""
        try:
            os.replace(self.temporary, self.path)
        except BaseException:
            self.discard()
            raise
        _fsync_dir(self.path.parent)
        return self.path

    def discard(self) -> None:
        """Removes the staged file (``path`` stays as it was)."""
        _remove_quietly(self.temporary)


def stage_write(path: str | Path, write: Callable[[BinaryIO], object]) -> StagedWrite:
    """Writes the future content of ``path`` with ``write(f)`` into a temporary file beside it
    (flushed and fsynced); :meth:`StagedWrite.commit` puts it in place.

    The parent directory is created if needed. If ``write`` raises (or the process is
    interrupted), the temporary file is removed. A writer that wraps the OSError it met in
    another exception (torch.save's zip writer does) raises that OSError, so that callers see
    a full disk as the OSError it is.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp, fd = _create_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as error:
        _remove_quietly(tmp)
        cause = _os_error_behind(error)
        if cause is None:
            raise
        raise cause from None
    return StagedWrite(path, tmp)


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Writes ``path`` atomically with ``write(f)``, ``f`` a binary file open for writing.

    The parent directory is created if needed. If ``write`` raises (or the process is
    interrupted), the temporary file is removed and ``path`` is left untouched; a process
    killed outright can leave a ``.<name>.*.tmp`` file behind, never a partial ``path``.

    Returns:
      ``path`` as a Path.
    """
    return stage_write(path, write).commit()


def remove_temporaries(directory: str | Path) -> list[Path]:
    """Deletes the temporary files that writes killed outright left in ``directory`` (only
    safe where no other process writes there: a run folder under its lock); returns them."""
    removed = []
    for entry in Path(directory).iterdir():
        if _TEMPORARY.fullmatch(entry.name) and entry.is_file():
            _remove_quietly(entry)
            removed.append(entry)
    return removed


def _os_error_behind(error: BaseException) -> OSError | None:
    """The OSError that ``error`` (an Exception that is not one) was raised in handling."""
    if isinstance(error, OSError) or not isinstance(error, Exception):
        return None
    seen = set()
    inner = error.__cause__ or error.__context__
    while inner is not None and id(inner) not in seen:
        if isinstance(inner, OSError):
            return inner
        seen.add(id(inner))
        inner = inner.__cause__ or inner.__context__
    return None


def _remove_quietly(path: Path) -> None:
    """Removes ``path`` if it can: a failed write's cleanup must not hide the failure."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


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
