"""The run folder's faults for real, each through the `zeroplay` command as a user meets it,
printing what the user sees: exit codes, stderr, what the folder holds after, and whether
``--resume`` goes on.

- second writer: ``train --resume`` on a folder another ``train`` is writing;
- full disk: the run folder on a 12 MB tmpfs (``mount -t tmpfs``, which needs root) filled
  but for a few hundred KB, then freed and resumed; where the mount fails, a subprocess whose
  checkpoint writes raise ENOSPC from the third on stands in;
- kill at the rename: SIGKILL between a checkpoint's write and its rename;
- --ray without Ray, and a config error: what is written before the one-line error.

Each child process imports zeroplay from PYTHONPATH, so the same script shows the code before a
change (PYTHONPATH pointing at an export of the older tree) and after.

Usage: python bench/faults.py [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ["selfplay.num_parallel_games=4", "search.num_simulations=4",
        "learner.min_buffer_positions=50", "learner.batch_size=16",
        "run.checkpoint_every_steps=5", "run.arena_games=0", "network.channels=8",
        "network.hidden=16"]
SETS = [arg for key in TINY for arg in ("--set", key)]
TMPFS_BYTES = 12 * 1024 * 1024
ROOM_LEFT = 300 * 1024  # what the filler leaves of the tmpfs: a few tiny checkpoints

# A `zeroplay` whose writes fail as a full disk's would, from the third checkpoint on.
_FULL_DISK = """
import errno, os, sys, torch
real, calls = torch.save, [0]
def save(*args, **kwargs):
    calls[0] += 1
    if calls[0] >= 3:
        args[1].write(b"PK half a checkpoint")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return real(*args, **kwargs)
torch.save = save
from selfplay.cli import main
sys.exit(main(sys.argv[1:]))
"""
# A `zeroplay` killed outright as it renames its checkpoint of step 10 into place.
_KILL_AT_RENAME = """
import os, signal, sys
real = os.replace
def replace(source, target):
    if str(target).endswith("ckpt_000010.pt"):
        os.kill(os.getpid(), signal.SIGKILL)
    return real(source, target)
os.replace = replace
from selfplay.cli import main
sys.exit(main(sys.argv[1:]))
"""
# A `zeroplay` on a machine without Ray, progress bar on.
_NO_RAY = """
import sys
sys.modules["ray"] = None
from selfplay.cli import main
sys.exit(main(sys.argv[1:]))
"""


_PROGRESS_BAR = re.compile(r"^\s*\d+%\|")  # a tqdm line
WORKDIR = tempfile.gettempdir()  # the children's: `python -m` and `-c` put it first on sys.path


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.setdefault("PYTHONPATH", str(ROOT))
    return env


def _zeroplay(*args, code: str | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    prefix = ["-c", code] if code else ["-m", "selfplay.cli"]
    return subprocess.run([sys.executable, *prefix, *args], capture_output=True, text=True,
                          timeout=timeout, env=_env(), cwd=WORKDIR)


def _show(label: str, done: subprocess.CompletedProcess) -> None:
    err = done.stderr.replace("\r", "\n")
    lines = [line for line in err.splitlines() if line.strip()]
    bar = [line for line in lines if _PROGRESS_BAR.search(line)]
    lines = [line for line in lines if line not in bar]
    print(f"  {label}: exit {done.returncode}, stderr {len(lines)} lines"
          f"{f' (besides {len(bar)} progress-bar refreshes)' if bar else ''}"
          f"{', with a traceback' if 'Traceback' in err else ''}")
    for line in lines[-3:]:
        print(f"    | {line[:300]}")
    out = done.stdout.strip().splitlines()
    if out:
        print(f"    > {out[-1][:300]}")


def _holds(folder: Path) -> str:
    if not folder.exists():
        return "no folder"
    return " ".join(sorted(p.name for p in folder.iterdir())) or "an empty folder"


def second_writer(root: Path) -> None:
    print("second writer: train --resume on a folder another train is writing")
    folder = root / "second"
    first = subprocess.Popen([sys.executable, "-m", "selfplay.cli", "train", "tictactoe",
                              "--run-dir", str(folder), "--minutes", "1", "--no-progress", *SETS],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                             cwd=WORKDIR)
    deadline = time.monotonic() + 120
    while not list(folder.glob("ckpt_*.pt")) and time.monotonic() < deadline:
        time.sleep(0.2)
    started = time.monotonic()
    second = _zeroplay("train", "tictactoe", "--run-dir", str(folder), "--resume", "--steps", "5",
                       "--no-progress")
    print(f"  the second answered in {time.monotonic() - started:.1f} s, the first still "
          f"{'running' if first.poll() is None else 'ended'}")
    _show("second", second)
    out, err = first.communicate(timeout=300)
    _show("first", subprocess.CompletedProcess(first.args, first.returncode, out, err))


def _mount_tmpfs(path: Path) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TMPFS_BYTES}", "tmpfs",
                              str(path)], capture_output=True, text=True)
    if mounted.returncode != 0:
        print(f"  (no tmpfs: {mounted.stderr.strip() or 'mount failed'}; injecting ENOSPC)")
    return mounted.returncode == 0


def full_disk(root: Path) -> None:
    print("full disk: the run folder on a 12 MB filesystem that fills up")
    disk = root / "disk"
    mounted = _mount_tmpfs(disk)
    folder = disk / "run"
    try:
        filler = disk / "filler"
        if mounted:
            free = shutil.disk_usage(disk).free
            with open(filler, "wb") as f:
                f.write(b"\0" * max(free - ROOM_LEFT, 0))
        args = ["train", "tictactoe", "--run-dir", str(folder), "--steps", "200", *SETS]
        _show("train", _zeroplay(*args) if mounted else _zeroplay(*args, code=_FULL_DISK))
        print(f"  the folder holds: {_holds(folder)}")
        filler.unlink(missing_ok=True)
        _show("freed, --resume", _zeroplay("train", "tictactoe", "--run-dir", str(folder),
                                           "--resume", "--steps", "3", "--no-progress"))
    finally:
        if mounted:
            subprocess.run(["umount", str(disk)], capture_output=True)


def kill_at_rename(root: Path) -> None:
    print("kill at the rename: SIGKILL between a checkpoint's write and its rename")
    folder = root / "killed"
    _show("train", _zeroplay("train", "tictactoe", "--run-dir", str(folder), "--steps", "30",
                             "--no-progress", *SETS, code=_KILL_AT_RENAME))
    print(f"  the folder holds: {_holds(folder)}")
    _show("--resume", _zeroplay("train", "tictactoe", "--run-dir", str(folder), "--resume",
                                "--steps", "1", "--no-progress"))
    print(f"  then it holds: {_holds(folder)}")


def errors_before_effects(root: Path) -> None:
    print("--ray without Ray (progress bar on), and a config error")
    folder = root / "ray"
    _show("--ray", _zeroplay("train", "tictactoe", "--ray", "--run-dir", str(folder), "--steps",
                             "1", *SETS, code=_NO_RAY))
    print(f"  the run folder: {_holds(folder)}")
    folder = root / "config"
    _show("config error", _zeroplay("train", "tictactoe", "--run-dir", str(folder), "--steps",
                                    "1", "--set", "search.num_simulation=4"))
    print(f"  the run folder: {_holds(folder)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--keep", metavar="DIR", help="work in DIR and keep it (default: a "
                        "temporary folder, removed)")
    args = parser.parse_args()
    root = Path(args.keep or tempfile.mkdtemp(prefix="zeroplay-faults-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        for case in (second_writer, full_disk, kill_at_rename, errors_before_effects):
            case(root)
            print(flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
