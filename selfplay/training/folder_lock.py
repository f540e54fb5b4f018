"""One writer per run folder: an exclusive OS lock (flock) on the folder's ``train.lock``.

The lock lives as long as its open file descriptor, so a run killed outright leaves no stale
lock behind: the kernel drops it with the process. The holder writes its pid, host and start
time into the file after locking, for the message a second writer gets. The file itself stays
between runs (deleting a lock file races with a process that has just opened it).
"""

from __future__ import annotations

import errno
import json
import os
import socket
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # no flock on this platform: runs need --no-lock
    fcntl = None

__all__ = ["LOCK_FILE", "take_lock"]

LOCK_FILE = "train.lock"
# flock's errors where the filesystem has no working locks (some network filesystems)
_NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, getattr(errno, "ENOTSUP", errno.EOPNOTSUPP)}


def take_lock(folder: Path) -> int:
    """Locks ``folder`` for this process and says so in its lock file; returns the descriptor
    that holds the lock (closing it lets the lock go).

    Raises:
      ValueError: another process holds the lock (naming it), or the filesystem (or platform)
        has no working locks, which ``--no-lock`` trains without.
      OSError: the lock file cannot be made or written.
    """
    where = str(folder)
    if fcntl is None:
        raise ValueError(f"run folder {where!r}: this platform has no flock; pass --no-lock to "
                         f"train without the one-writer check")
    fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        holder = {"pid": os.getpid(), "host": socket.gethostname(),
                  "started": time.strftime("%Y-%m-%d %H:%M:%S %z")}
        # In place, not by rename: the lock belongs to this file, not to its name.
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(holder) + "\n").encode(), 0)
    except OSError as error:
        who = _holder(fd)
        os.close(fd)
        if isinstance(error, BlockingIOError):
            raise ValueError(f"run folder {where!r} is being written by another train ({who}); "
                             f"wait for it to end, or pass another --run-dir") from None
        if error.errno in _NO_LOCKS:
            raise ValueError(f"run folder {where!r} is on a filesystem without working file "
                             f"locks (flock: {error.strerror}); pass --no-lock to train there, "
                             f"making sure no other train writes it") from None
        raise
    return fd


def _holder(fd: int) -> str:
    """Who holds a run folder's lock, as its lock file says."""
    try:
        holder = json.loads(os.pread(fd, 4096, 0).decode() or "null")
        return f"pid {holder['pid']} on {holder['host']}, started {holder['started']}"
    except (OSError, ValueError, TypeError, KeyError):  # being written this very moment
        return "a process that has not yet said which"
