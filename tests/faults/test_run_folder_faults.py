"""Faults of a run folder: one writer at a time; a write that fails (full disk, read-only,
permission, quota: an OSError injected at each write site) stops training with one line and
leaves the run resumable from its newest complete checkpoint, with that checkpoint's step and
buffer; a kill between a checkpoint's write and its rename leaves the previous one the newest;
errors in the config, the game, the path or a dependency come before anything is written."""

import errno
import json
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
import torch

from selfplay.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint
from selfplay.cli import main
from selfplay.config import config_from_dict
from selfplay.replay.buffer import ReplayBuffer
from selfplay.training import folder_lock, run_folder
from selfplay.training.run_folder import BUFFER_FILE, LOCK_FILE, RunFolder
from tests.conftest import TINY_TRAIN

TINY = [*TINY_TRAIN, "run.checkpoint_every_steps=5", "run.log_every=1"]
SETS = [arg for key in TINY for arg in ("--set", key)]
FULL = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _train(run_dir, *args, steps=12) -> int:
    return main(["train", "tictactoe", "--run-dir", str(run_dir), "--steps", str(steps),
                 "--no-progress", *SETS, *args])


def _error_line(capfd) -> str:
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception in thread" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("zeroplay train: error: ")
    return lines[0]


def _files(run_dir) -> dict:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*"))
            if p.is_file()}


def _temporaries(run_dir) -> list[str]:
    return [p.name for p in run_dir.iterdir() if p.name.endswith(".tmp")]


def _resumed(run_dir):
    """What a resume of ``run_dir`` reads: its newest checkpoint and buffer."""
    newest = load_checkpoint(latest_checkpoint(run_dir))
    folder = RunFolder(run_dir, config_from_dict(newest.config), game="tictactoe",
                       game_options={}, network_spec=newest.network_spec)
    return folder.open(resume=True)


# --- one writer ---------------------------------------------------------------------------

def test_a_second_writer_is_refused_with_the_holder_and_the_first_is_untouched(tmp_path):
    run_dir = tmp_path / "run"
    assert _train(run_dir, steps=5) == 0
    first = _resumed(run_dir)  # the first writer, in this process
    first_folder = RunFolder(run_dir, config_from_dict(first.checkpoint.config), game="tictactoe",
                             game_options={}, network_spec=first.checkpoint.network_spec)
    first_folder.open(resume=True, lock=True)
    try:
        before = _files(run_dir)
        second = subprocess.run([sys.executable, "-m", "selfplay.cli", "train", "tictactoe",
                                 "--run-dir", str(run_dir), "--resume", "--steps", "1"],
                                capture_output=True, text=True, timeout=300)
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in second.stderr, second.stderr
        assert f"run folder {str(run_dir)!r} is being written by another train" in lines[0]
        assert f"pid {os.getpid()} on " in lines[0] and ", started " in lines[0]
        assert _files(run_dir) == before  # the first writer's files are untouched
        # a fresh run into it is refused too (it holds a run), and touches nothing
        assert main(["train", "tictactoe", "--run-dir", str(run_dir), "--steps", "1"]) == 2
        assert _files(run_dir) == before
    finally:
        first_folder.unlock()
    assert _train(run_dir, "--resume", steps=1) == 0  # once it is let go, a resume goes on
    assert list_checkpoints(run_dir)[-1][0] == 6


def test_a_run_holds_the_lock_while_it_trains_and_lets_it_go(tmp_path, monkeypatch):
    held = []

    def check(self, *args, **kwargs):
        with pytest.raises(ValueError, match="is being written by another train"):
            os.close(folder_lock.take_lock(run_dir))
        held.append(self.learner.step)
        return real(self, *args, **kwargs)

    from selfplay.training.trainer import Trainer

    real = Trainer._collect
    run_dir = tmp_path / "run"
    monkeypatch.setattr(Trainer, "_collect", check)
    assert _train(run_dir, steps=2) == 0
    assert held
    os.close(folder_lock.take_lock(run_dir))  # let go at the end of the run
    assert (run_dir / LOCK_FILE).is_file()


def test_a_filesystem_without_locks_is_refused_in_one_line_unless_no_lock(tmp_path, capfd,
                                                                          monkeypatch):
    def no_locks(fd, operation):
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(folder_lock.fcntl, "flock", no_locks)
    run_dir = tmp_path / "run"
    assert _train(run_dir, steps=1) == 2
    line = _error_line(capfd)
    assert "without working file locks" in line and "--no-lock" in line
    assert latest_checkpoint(run_dir) is None
    assert _train(run_dir, "--no-lock", steps=1) == 0
    assert latest_checkpoint(run_dir) is not None


# --- a write that fails -------------------------------------------------------------------

def _fail_on_call(real, number: int, *, half=None, error=FULL):
    """``real``, except that its ``number``-th call writes half of something (``half(args)``)
    and raises ``error`` (ENOSPC)."""
    calls = [0]

    def call(*args, **kwargs):
        calls[0] += 1
        if calls[0] == number:
            if half is not None:
                half(args)
            raise error
        return real(*args, **kwargs)

    return call


class _FailingFile:
    """A text file whose ``number``-th write puts half its line down and raises ENOSPC."""

    def __init__(self, file, number: int):
        self.file, self.number, self.writes = file, number, 0

    def write(self, text):
        self.writes += 1
        if self.writes == self.number:
            self.file.write(text[:len(text) // 2])
            self.file.flush()
            raise FULL
        return self.file.write(text)

    def __getattr__(self, name):
        return getattr(self.file, name)


def _fail_log(monkeypatch, name: str, number: int) -> None:
    def opener(path, *args, **kwargs):
        file = open(path, *args, **kwargs)
        return _FailingFile(file, number) if os.path.basename(path) == name else file

    monkeypatch.setattr(run_folder, "open", opener, raising=False)


def _fail_tensorboard(monkeypatch, number: int) -> None:
    """TensorBoard's own writer thread meets the full disk at its ``number``-th record."""
    pytest.importorskip("tensorboard")
    from tensorboard.summary.writer import record_writer

    monkeypatch.setattr(record_writer.RecordWriter, "write",
                        _fail_on_call(record_writer.RecordWriter.write, number))


FAULTS = {  # site: (what the error line names, how to inject it)
    "checkpoint": ("ckpt_000010.pt", lambda mp: mp.setattr(torch, "save", _fail_on_call(
        torch.save, 3, half=lambda args: args[1].write(b"PK\x03\x04 half a checkpoint")))),
    "buffer": ("buffer.npz", lambda mp: mp.setattr(np, "savez", _fail_on_call(
        np.savez, 3, half=lambda args: args[0].write(b"PK\x03\x04 half a buffer")))),
    "metrics": ("metrics.jsonl", lambda mp: _fail_log(mp, "metrics.jsonl", 25)),
    "games log": ("games.jsonl", lambda mp: _fail_log(mp, "games.jsonl", 3)),
    "tensorboard": ("TensorBoard's events (tb/)", lambda mp: _fail_tensorboard(mp, 120)),
}


@pytest.mark.parametrize("site", FAULTS)
def test_a_failed_write_stops_in_one_line_and_the_run_resumes_from_the_newest_checkpoint(
        tmp_path, capfd, monkeypatch, site):
    what, inject = FAULTS[site]
    saved = {}  # step: buffer positions, of every checkpoint written whole

    def recording(self, snapshot, buffer=None):
        path = real_save(self, snapshot, buffer)
        saved[snapshot.step] = len(buffer) if buffer is not None else saved.get(snapshot.step)
        return path

    real_save = RunFolder.save_checkpoint
    monkeypatch.setattr(RunFolder, "save_checkpoint", recording)
    run_dir = tmp_path / "run"
    with monkeypatch.context() as faulty:
        inject(faulty)
        assert _train(run_dir, steps=30) == 1
    line = _error_line(capfd)
    newest = max(saved)
    assert newest > 0, saved  # the fault came after a checkpoint of a trained step
    assert f"could not write {what} in {str(run_dir)!r} ([Errno 28] " in line
    assert f"the newest complete checkpoint is ckpt_{newest:06d}.pt" in line
    assert f"zeroplay train tictactoe --run-dir {run_dir} --resume" in line
    assert _temporaries(run_dir) == []  # no temporary file left behind
    assert [s for s, _ in list_checkpoints(run_dir)][-1] == newest

    resumed = _resumed(run_dir)  # the newest checkpoint with the buffer it was saved with
    assert resumed.checkpoint.step == newest and len(resumed.buffer) == saved[newest]
    assert threading.active_count() < 10  # the run's threads ended with it
    assert _train(run_dir, "--resume", steps=1) == 0
    assert list_checkpoints(run_dir)[-1][0] == newest + 1
    for log in ("metrics.jsonl", "games.jsonl"):  # only a half line lost, the next ones whole
        lines = (run_dir / log).read_text().splitlines()
        assert len([line for line in lines if not _parses(line)]) <= 1 and _parses(lines[-1])


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.EDQUOT])
def test_a_read_only_folder_a_refusal_or_a_quota_ends_the_same_way(tmp_path, capfd, monkeypatch,
                                                                   code):
    run_dir = tmp_path / "run"
    with monkeypatch.context() as faulty:
        faulty.setattr(torch, "save", _fail_on_call(torch.save, 2,
                                                    error=OSError(code, os.strerror(code))))
        assert _train(run_dir, steps=12) == 1
    line = _error_line(capfd)
    assert f"could not write ckpt_000005.pt in {str(run_dir)!r} ([Errno {code}] " in line
    assert "the newest complete checkpoint is ckpt_000000.pt" in line
    assert _temporaries(run_dir) == [] and _resumed(run_dir).checkpoint.step == 0


def _parses(line: str) -> bool:
    try:
        return isinstance(json.loads(line), dict)
    except ValueError:
        return False


def test_a_kill_between_a_checkpoints_write_and_its_rename_leaves_the_previous_newest(tmp_path):
    run_dir = tmp_path / "run"
    code = ("import os, signal, sys\n"
            "real = os.replace\n"
            "def replace(source, target):\n"
            "    if str(target).endswith('ckpt_000010.pt'):\n"
            "        os.kill(os.getpid(), signal.SIGKILL)\n"
            "    return real(source, target)\n"
            "os.replace = replace\n"
            "from selfplay.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    killed = subprocess.run([sys.executable, "-c", code, "train", "tictactoe", "--run-dir",
                             str(run_dir), "--steps", "30", "--no-progress", *SETS],
                            capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert [s for s, _ in list_checkpoints(run_dir)][-1] == 5
    assert any(name.startswith(".ckpt_000010.pt.") for name in _temporaries(run_dir))
    newest = load_checkpoint(latest_checkpoint(run_dir))  # whole
    # the buffer beside it is the one saved with it (staged, not yet renamed, at the kill)
    buffer = ReplayBuffer.load(run_dir / BUFFER_FILE)
    assert buffer.total_added == newest.extra["positions"]

    assert _train(run_dir, "--resume", steps=1) == 0  # the kernel dropped the killed lock
    assert list_checkpoints(run_dir)[-1][0] == 6
    assert _temporaries(run_dir) == []  # the killed writes' leftovers are gone


# --- errors before effects ----------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--set", "search.num_simulation=4"], "did you mean 'search.num_simulations'"),
    (["--set", "learner.batch_size=0"], "learner.batch_size must be >= 1"),
])
def test_a_config_error_leaves_no_run_folder(tmp_path, capfd, args, message):
    run_dir = tmp_path / "run"
    assert main(["train", "tictactoe", "--run-dir", str(run_dir), "--steps", "1", *args]) == 2
    assert message in _error_line(capfd)
    assert not run_dir.exists()


def test_a_game_error_leaves_no_run_folder(tmp_path, capfd):
    run_dir = tmp_path / "run"
    assert main(["train", "tictactoes", "--run-dir", str(run_dir), "--steps", "1"]) == 2
    _error_line(capfd)
    assert not run_dir.exists()


def test_a_run_dir_that_is_a_file_is_one_line_and_the_file_stays(tmp_path, capfd):
    path = tmp_path / "notes.txt"
    path.write_text("mine")
    assert _train(path, steps=1) == 2
    assert "cannot make the run folder" in _error_line(capfd)
    assert path.read_text() == "mine"


def test_ray_missing_is_refused_before_the_progress_bar_and_any_file(tmp_path, capfd,
                                                                    monkeypatch):
    from selfplay.sources import RAY_MISSING

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    monkeypatch.delitem(sys.modules, "selfplay.sources.ray", raising=False)
    run_dir = tmp_path / "run"
    # with the progress bar on: nothing but the one line reaches stderr
    assert main(["train", "tictactoe", "--ray", "--run-dir", str(run_dir), "--steps", "1",
                 *SETS]) == 2
    assert _error_line(capfd) == f"zeroplay train: error: {RAY_MISSING}"
    assert not run_dir.exists()
