"""A training run's folder, and the one place that writes it.

What a run folder holds::

    ckpt_<step>.pt   checkpoints (selfplay/checkpoint.py), written atomically; the newest lists
                     the run's checkpoints and carries its arena results, time and positions
    buffer.npz       the replay buffer as of the newest checkpoint
    metrics.jsonl    one JSON object per logged step (``step``, ``time``, scalars)
    games.jsonl      the arena's games and sampled self-play games, for replay (zeroplay serve)
    tb/              TensorBoard scalars, when tensorboard is installed
    train.lock       the one writer's lock (flock), with its pid, host and start time

A fresh run refuses a folder that already holds a run (it would overwrite its checkpoints and
buffer); ``--resume`` continues the newest checkpoint with its buffer. Retention
(``run.keep_checkpoints`` / ``run.keep_every``) prunes the checkpoints nobody needs.

One writer at a time: a training run holds an exclusive OS lock on ``train.lock`` for its whole
life, so a second one is refused, and the kernel drops the lock of a killed run. Readers (eval,
arena, play, serve) take no lock: every file they read is written atomically or appended by
whole lines. A write that fails with an OSError (full disk, read-only, permission, quota) is a
:class:`~selfplay._io.RunWriteError` saying what failed and the newest complete checkpoint, and
the folder takes no more writes.
"""

from __future__ import annotations

import json
import os
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from selfplay._io import RunWriteError, remove_temporaries
from selfplay.arena.matches import PairResult
from selfplay.checkpoint import (Checkpoint, checkpoint_path, latest_checkpoint, load_checkpoint,
                                 prune_checkpoints, save_checkpoint)
from selfplay.config import TrainConfig, config_to_dict
from selfplay.replay import file_format
from selfplay.replay.buffer import ReplayBuffer
from selfplay.training.folder_lock import LOCK_FILE, take_lock

__all__ = ["BUFFER_FILE", "GAMES_FILE", "LOCK_FILE", "METRICS_FILE", "SELFPLAY_GAMES_KEPT",
           "TRAINED_WEIGHTS_KEY", "Resumed", "RunFolder", "Snapshot"]

BUFFER_FILE = "buffer.npz"
METRICS_FILE = "metrics.jsonl"  # one JSON object per logged step (``step``, ``time``, scalars)
GAMES_FILE = "games.jsonl"  # the arena's games and sampled self-play games, for replay
SELFPLAY_GAMES_KEPT = 2  # self-play games kept in GAMES_FILE per checkpoint interval
TENSORBOARD_DIR = "tb"
TRAINED_WEIGHTS_KEY = "trained_model_state"  # checkpoint extra: the net's own weights where model_state holds their average (learner.ema_decay)


@dataclass(frozen=True)
class Snapshot:
    """What one checkpoint of the run holds besides the run's fixed facts (config, game,
    network spec)."""

    step: int
    network_version: int
    model_state: dict  # the weights that play (the average under learner.ema_decay)
    optimizer_state: dict
    trained_state: dict | None  # the net's own weights where model_state is their average
    elapsed_seconds: float  # wall time of the whole run, earlier runs it resumes included
    positions: int  # self-play positions (frames) of the whole run
    arena_results: tuple[PairResult, ...]  # every arena match of the run


@dataclass(frozen=True)
class Resumed:
    """What a resumed run takes from its folder."""

    checkpoint: Checkpoint  # the newest: weights, optimiser state, step, network version
    trained_state: dict | None  # as Snapshot.trained_state
    buffer: ReplayBuffer | None  # the saved replay buffer; None where the folder has none
    arena_results: list[PairResult]  # of the pruned checkpoints too
    elapsed_seconds: float
    positions: int


class RunFolder:
    """A run's folder: resume-or-refuse, checkpoints with the buffer, retention, logs.

    Args:
      path: the folder (made when the run opens it).
      config: the run's TrainConfig (kept in every checkpoint; its retention rules prune).
      game, game_options: the game's name and the options it was made with.
      network_spec: the network's plain description (``model_io.network_spec``); a resume with
        another one is refused.

    ``history`` lists the run's checkpoints, ``(step, path)`` by step, pruned ones included:
    their arena results still count in the ratings.
    """

    def __init__(self, path: str | Path, config: TrainConfig, *, game: str, game_options: dict,
                 network_spec: dict):
        self.path = Path(path)
        self.config = config
        self.game = game
        self.game_options = dict(game_options)
        self.network_spec = network_spec
        self.history: list[tuple[int, Path]] = []
        self.results_saved = 0  # arena results the newest checkpoint file holds
        self.selfplay_games_kept = 0  # in GAMES_FILE since the newest checkpoint
        self.failed = False  # a write failed: the folder takes no more
        self._logs: _Logs | None = None
        self._lock_fd: int | None = None

    # --- resume or refuse --------------------------------------------------------------------

    def open(self, resume: bool, *, lock: bool = False) -> Resumed | None:
        """Makes the folder; with ``resume`` reads its newest checkpoint and buffer, without it
        refuses a folder that holds a run. Writes nothing into the folder, unless ``lock``:
        then, once the folder is found fit (a refusal leaves it as it was), takes its writer
        lock (:meth:`lock`).

        Raises:
          ValueError: a fresh run into a run's folder, a resume without a checkpoint, a
            checkpoint of another game or network, a folder another process writes.
          RunWriteError: the lock file cannot be written.
        """
        resumed = self._read(resume)
        if lock:
            self.lock()
            try:
                if resumed is not None and latest_checkpoint(self.path) != resumed.checkpoint.path:
                    resumed = self._read(resume)  # a writer ended as this run read the folder
            except BaseException:
                self.unlock()
                raise
        return resumed

    def _read(self, resume: bool) -> Resumed | None:
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as error:  # a file in the way, a parent we may not write
            raise ValueError(f"cannot make the run folder {str(self.path)!r}: "
                             f"{error.strerror or error}") from None
        existing = latest_checkpoint(self.path)
        if existing is not None and not resume:
            # A fresh run would overwrite this run's checkpoints and buffer.
            raise ValueError(f"{str(self.path)!r} already holds a run (last checkpoint "
                             f"{existing.name}); pass --resume to continue it, or another --run-dir")
        if not resume:
            return None
        if existing is None:
            raise ValueError(f"--resume: no checkpoint in {str(self.path)!r}")
        checkpoint = load_checkpoint(existing, expected_game=self.game)
        if checkpoint.network_spec != self.network_spec:
            raise ValueError(f"--resume keeps the run's network; the config asks for another: "
                             f"{spec_differences(checkpoint.network_spec, self.network_spec)}")
        extra = checkpoint.extra or {}
        buffer_path = self.path / BUFFER_FILE
        buffer = None
        if buffer_path.exists():
            buffer = ReplayBuffer.load(buffer_path,
                                       repeated_positions=self.config.buffer.repeated_positions)
        results = [PairResult(**r) for r in extra.get("arena_results", [])]
        self.results_saved = len(results)
        # Pruned checkpoints are gone from the disk; their results stay in the results.
        self.history = [(s, self.path / name) for s, name in extra.get("checkpoints", [])
                        if (self.path / name).exists()]
        return Resumed(checkpoint=checkpoint, trained_state=extra.get(TRAINED_WEIGHTS_KEY),
                       buffer=buffer, arena_results=results,
                       elapsed_seconds=float(extra.get("elapsed_seconds", 0.0)),
                       positions=int(extra.get("positions", self._logged_frames())))

    def _logged_frames(self) -> int:
        """The last ``selfplay/frames`` in the metrics (checkpoints written before they kept
        the count), or 0."""
        frames = 0
        path = self.path / METRICS_FILE
        if path.exists():
            for line in path.read_text().splitlines():
                try:
                    frames = int(json.loads(line).get("selfplay/frames", frames))
                except (ValueError, AttributeError):
                    continue
        return frames

    # --- one writer --------------------------------------------------------------------------

    def lock(self) -> None:
        """Takes the folder's writer lock for this run (until :meth:`unlock` or the process's
        end) and removes the temporary files of writes killed outright.

        Raises:
          ValueError: another process holds the lock (naming it), or the filesystem has no
            working locks (``--no-lock`` trains there without).
          RunWriteError: the lock file cannot be written.
        """
        with self._writing(LOCK_FILE):
            self._lock_fd = take_lock(self.path)
            remove_temporaries(self.path)  # no other writer is here to be writing them

    def unlock(self) -> None:
        """Lets the writer lock go (closing its descriptor is what releases a flock)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    @contextmanager
    def _writing(self, what: str):
        """Turns an OSError of a write of ``what`` into a RunWriteError naming it, the newest
        complete checkpoint and --resume; the folder then takes no more writes."""
        try:
            yield
        except OSError as error:
            self.failed = True
            raise RunWriteError(self._write_failure(what, error)) from None

    def _write_failure(self, what: str, error: OSError) -> str:
        reason = f"[Errno {error.errno}] {error.strerror}" if error.strerror else str(error)
        try:
            newest = latest_checkpoint(self.path)
        except OSError:  # the folder itself is gone
            newest = None
        if newest is None:
            then = "no checkpoint was written; run the same command again"
        else:
            then = (f"the newest complete checkpoint is {newest.name}: `zeroplay train "
                    f"{self.game} --run-dir {self.path} --resume` continues from it")
        return (f"could not write {what} in {str(self.path)!r} ({reason}); {then} once the "
                f"cause is fixed")

    # --- checkpoints -------------------------------------------------------------------------

    def save_checkpoint(self, snapshot: Snapshot, buffer: ReplayBuffer | None = None) -> Path:
        """Writes the checkpoint of ``snapshot.step`` (atomically) and adds it to the history;
        with ``buffer``, the buffer file too, put in place only once the checkpoint is, so that
        the newest checkpoint always has its own buffer beside it.

        Raises:
          RunWriteError: a write failed; the folder is as it was before the call.
        """
        path = checkpoint_path(self.path, snapshot.step)
        history = list(self.history)
        if not history or history[-1][0] != snapshot.step:
            history.append((snapshot.step, path))
        trained = ({} if snapshot.trained_state is None
                   else {TRAINED_WEIGHTS_KEY: snapshot.trained_state})
        with self._writing(BUFFER_FILE):
            staged = None if buffer is None else file_format.stage(buffer, self.path / BUFFER_FILE)
        try:
            with self._writing(path.name):
                save_checkpoint(
                    path, model_state=snapshot.model_state,
                    optimizer_state=snapshot.optimizer_state, config=config_to_dict(self.config),
                    game=self.game, game_options=self.game_options, step=snapshot.step,
                    network_version=snapshot.network_version, network_spec=self.network_spec,
                    extra={"elapsed_seconds": snapshot.elapsed_seconds,
                           "positions": snapshot.positions,
                           "arena_results": [r.__dict__ for r in snapshot.arena_results],
                           "checkpoints": [[s, p.name] for s, p in history],  # names in the folder
                           **trained})
        except BaseException:
            if staged is not None:
                staged.discard()
            raise
        if staged is not None:
            with self._writing(BUFFER_FILE):
                staged.commit()
        self.history = history
        self.results_saved = len(snapshot.arena_results)
        self.selfplay_games_kept = 0
        return path

    def prune(self, keep_steps: tuple[int, ...]) -> None:
        """Deletes the checkpoints retention lets go; ``keep_steps`` are kept besides (the ones
        the next arena plays)."""
        run = self.config.run
        with self._writing("(deleting) old checkpoints"):
            prune_checkpoints(self.path, keep_last=run.keep_checkpoints,
                              keep_every=run.keep_every, keep_steps=keep_steps)

    # --- logs ----------------------------------------------------------------------------------

    def open_logs(self) -> None:
        """Opens the metrics and games logs for appending (and TensorBoard's)."""
        with self._writing("the logs (metrics.jsonl, games.jsonl, tb/)"):
            self._logs = _Logs(self.path)

    def log_scalars(self, step: int, values: dict) -> None:
        """One line of METRICS_FILE (with the wall time, for plots), and TensorBoard scalars."""
        logs = self._open_logs()
        if logs.writer is not None:
            # TensorBoard writes in a thread of its own, which keeps its error for the next
            # call: the flush brings it here, at the step it happened.
            with self._writing(f"TensorBoard's events ({TENSORBOARD_DIR}/)"):
                for key, value in values.items():
                    logs.writer.add_scalar(key, value, step)
                logs.writer.flush()
        record = {"step": step, "time": round(time.time(), 3), **values}
        with self._writing(METRICS_FILE):
            logs.metrics.write(json.dumps(record) + "\n")
            logs.metrics.flush()

    def log_game(self, step: int, kind: str, record: dict) -> None:
        """One played game (``players``, ``actions``, ``returns``) into GAMES_FILE."""
        logs = self._open_logs()
        with self._writing(GAMES_FILE):
            logs.games.write(json.dumps({"kind": kind, "step": step, "game": self.game,
                                         "time": round(time.time(), 3), **record}) + "\n")
            logs.games.flush()

    def log_selfplay_game(self, step: int, trajectory) -> None:
        """A two-player self-play game into GAMES_FILE, if it is one of the first
        SELFPLAY_GAMES_KEPT since the newest checkpoint (a board game's self-play starts from
        the initial position, so a few show how the net plays)."""
        if self.selfplay_games_kept >= SELFPLAY_GAMES_KEPT or not len(trajectory):
            return
        self.selfplay_games_kept += 1
        self.log_game(step, "selfplay", {
            "players": ["self-play", "self-play"], "actions": trajectory.actions.tolist(),
            "returns": [float(r) for r in trajectory.returns], "end": trajectory.end})

    def close_logs(self) -> None:
        """Closes the logs; after a failed write, quietly (its error is the one reported)."""
        if self._logs is None:
            return
        logs, self._logs = self._logs, None
        if self.failed:
            logs.close(quietly=True)
            return
        with self._writing("the logs (metrics.jsonl, games.jsonl, tb/)"):
            logs.close()

    def _open_logs(self) -> _Logs:
        if self._logs is None:
            raise RuntimeError(f"the logs of {str(self.path)!r} are not open (open_logs())")
        return self._logs


class _Logs:
    """The open log files of a run folder."""

    def __init__(self, path: Path):
        self.writer = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(path / TENSORBOARD_DIR))
            _quiet_writer_thread(self.writer)
        except ImportError:  # tensorboard is optional; scalars go to metrics.jsonl regardless
            pass
        self.metrics = _open_log(path / METRICS_FILE)
        self.games = _open_log(path / GAMES_FILE)

    def close(self, quietly: bool = False) -> None:
        """Closes every file; ``quietly`` goes on past (and drops) the errors of closing."""
        for close in ((self.writer.close if self.writer is not None else None),
                      self.metrics.close, self.games.close):
            try:
                if close is not None:
                    close()
            except OSError:
                if not quietly:
                    raise


def _open_log(path: Path):
    """``path`` opened for appending lines. A line that a failed write left half-written is
    ended first, so the next record is a line of its own (readers skip the half one)."""
    log = open(path, "a", encoding="utf-8")
    if log.tell() > 0:
        with open(path, "rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                log.write("\n")
                log.flush()
    return log


def _quiet_writer_thread(writer) -> None:
    """TensorBoard's writer thread keeps a failed write's error for the writer's next call
    (where log_scalars reports it as one line) and also prints it as a traceback as the thread
    dies; this leaves the traceback out. A TensorBoard without that thread is left alone."""
    worker = writer
    for name in ("file_writer", "event_writer", "_async_writer", "_worker"):
        worker = getattr(worker, name, None)
    if isinstance(worker, threading.Thread):
        worker._invoke_excepthook = lambda thread: None


_ABSENT = object()  # a spec key one side lacks


def spec_differences(run: dict, asked: dict) -> str:
    """The keys where two network specs (``{"kind": ..., "kwargs": {...}}``) differ, each as
    "key: the run's value, not the config's" ("absent" where one spec lacks the key), so that
    the one setting that changed stands out of a spec of twenty."""
    differing = ([] if run.get("kind") == asked.get("kind")
                 else [f"kind: {run.get('kind')!r}, not {asked.get('kind')!r}"])
    run_kwargs, asked_kwargs = run.get("kwargs", {}), asked.get("kwargs", {})
    for key in sorted(set(run_kwargs) | set(asked_kwargs)):
        mine, theirs = run_kwargs.get(key, _ABSENT), asked_kwargs.get(key, _ABSENT)
        if mine != theirs:
            differing.append(f"{key}: {'absent' if mine is _ABSENT else repr(mine)}, not "
                             f"{'absent' if theirs is _ABSENT else repr(theirs)}")
    return "; ".join(differing)
