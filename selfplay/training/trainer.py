"""The training loop: self-play, learning, checkpoints with the replay buffer, arena Elo for the
checkpoints (every one, or every ``run.arena_every_steps``), within a time or step budget.

Nothing to start by hand: ``train(...)`` (or ``zeroplay train GAME``) runs everything here. The
loop is a :class:`Trainer` whose parts read top to bottom in :meth:`Trainer.run`: resume, then
repeat (collect, learn, publish, checkpoint, rate), then a final checkpoint. Where self-play runs
is the backend's business (``selfplay.sources``), chosen by ``run.backend``; the run folder
(``run_folder``), the budget (``budget``) and the arena (``gating``) have modules of their own.
"""

from __future__ import annotations

import copy
import importlib.util
import signal
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np

import games
from selfplay import algorithms
from selfplay.checkpoint import latest_checkpoint, load_checkpoint
from selfplay.config import TrainConfig, apply_overrides, config_from_dict
from selfplay.model_io import build_network, network_spec, torch_device
from selfplay.replay.buffer import ReplayBuffer
from selfplay.sources import RAY_MISSING, make_source
from selfplay.training.budget import Budget, time_arena_search
from selfplay.training.gating import CheckpointArena
from selfplay.training.learner import Learner
from selfplay.training.report import (PhaseClock, Progress, SelfPlayTally, TrainSummary,
                                      progress_postfix, step_scalars)
from selfplay.training.stall import StallWatch
from selfplay.training.run_folder import (BUFFER_FILE, GAMES_FILE, METRICS_FILE,
                                          SELFPLAY_GAMES_KEPT, TRAINED_WEIGHTS_KEY, RunFolder,
                                          Snapshot)
from selfplay.trajectory import Trajectory

# The run folder's names stay importable from here, as they were before it had a module.
__all__ = ["BUFFER_FILE", "GAMES_FILE", "METRICS_FILE", "SELFPLAY_GAMES_KEPT",
           "TRAINED_WEIGHTS_KEY", "TrainSummary", "Trainer", "resumed_config", "train"]


class Trainer:
    """One training run in ``run_dir``: the roles (source of games, buffer, learner) and the
    bookkeeping around them (the run folder, the arena, the budget, progress).

    Args:
      game_name, game_options: the game, as ``games.make`` takes it.
      config: the run's TrainConfig.
      run_dir: checkpoints, buffer and logs.
      progress: show a progress bar.

    Threads: the Trainer leaves torch's intra-op thread count as the caller set it (the CLI sets
    it once); a self-play process uses the same count.
    """

    def __init__(self, game_name: str, config: TrainConfig, run_dir: str | Path, *,
                 game_options: dict | None = None, progress: bool = True):
        self.game_name = game_name
        self.game_options = dict(game_options or {})
        self.game = games.make(game_name, **self.game_options)
        self.config = config
        seed = config.run.seed
        self.algorithm = algorithms.get(config.run.algorithm)
        self.algorithm.check_game(self.game)
        self.net = build_network(self.game, config, seed=seed).to(torch_device(config.run.device))
        self.learner = Learner(self.net, config.learner, rng=np.random.default_rng([seed, 1]),
                               algorithm=self.algorithm, algorithm_config=config.muzero)
        self.buffer = _new_buffer(self.game, config)
        # The weights the actors play: the learner's, or under gating the last that passed.
        self.gate_net = copy.deepcopy(self.net).eval()
        self.folder = RunFolder(run_dir, config, game=self.game.name,
                                game_options=self.game_options, network_spec=network_spec(self.net))
        # Beside a self-play process the learner only waits for its games.
        self.selfplay_phase = ("self-play" if config.run.backend == "local"
                               else "waiting for self-play")
        self.clock = PhaseClock((self.selfplay_phase, "learning", "arena", "checkpoints"))
        self.progress = Progress(progress)
        self.budget = Budget(config.run.backend, probe=self._time_arena_search)
        self.arena = CheckpointArena(self.game, config, self.folder, self.budget, self.clock,
                                     note=self.progress.note)
        self.source = None  # self-play, while run() runs
        self.selfplay_lead = 0  # positions self-play may run ahead of the learner (fixed at start)
        self.selfplay = SelfPlayTally()
        self.owed_samples = 0.0  # samples the new positions paid for, not trained on yet
        self.learner_samples = 0
        self.last_metrics: dict = {}

    # --- the run, top to bottom ----------------------------------------------------------

    def run(self, *, minutes: float | None = None, steps: int | None = None,
            resume: bool = False, lock: bool = True) -> TrainSummary:
        """Trains until ``minutes`` of wall time (everything included) or ``steps`` training
        steps, whichever is given (default: 5 minutes). With ``lock`` (the default) the run
        holds its folder's writer lock, and a folder another run writes is refused.

        Raises:
          ValueError: a user mistake (found before the folder is made or anything written).
          RunWriteError: a write of the run folder failed; the folder takes no more writes.
        """
        if minutes is None and steps is None:
            minutes = 5.0
        self._check_backend()
        try:
            return self._run_in_folder(minutes, steps, resume, lock)
        finally:
            self.folder.unlock()

    def _run_in_folder(self, minutes: float | None, steps: int | None, resume: bool,
                       lock: bool) -> TrainSummary:
        """run() from the folder's opening (and lock) on."""
        elapsed_before = self._resume_or_refuse(resume, lock)
        self.budget.start(minutes=minutes, steps=steps, step=self.learner.step,
                          elapsed_before=elapsed_before)
        self._start_selfplay()  # before the bar and the logs: it can still be refused
        # Self-play seconds, so that the arena and checkpoints never count as a stall.
        stall = StallWatch(lambda: self.clock.seconds[self.selfplay_phase])
        try:
            self.folder.open_logs()
            self.progress.open(self.budget.total_seconds, steps)
            with _interrupt_flag() as interrupted:
                if not self.folder.history:
                    self._checkpoint()
                while not self._budget_spent():
                    if interrupted.is_set():  # a Ctrl-C whose KeyboardInterrupt was swallowed
                        raise KeyboardInterrupt
                    stall.observe(self._collect())  # stops a run whose games leave no position
                    if self._buffer_ready():
                        self._learn()
                    self._show_progress()
        finally:
            self.source.close()
            try:
                if not self.folder.failed:  # a failed write: the newest checkpoint stays
                    self._final_checkpoint()
            finally:
                self.progress.close()
                self.folder.close_logs()
        return self._summary()

    def _check_backend(self) -> None:
        """A backend's missing dependency is refused before anything is made or written."""
        if self.config.run.backend == "ray" and importlib.util.find_spec("ray") is None:
            raise ValueError(RAY_MISSING)

    def _resume_or_refuse(self, resume: bool, lock: bool = False) -> float:
        """Refuses a fresh run into a run's folder; with ``resume`` goes on from its newest
        checkpoint; with ``lock``, holding the folder's writer lock. Returns the wall
        seconds of the earlier runs (0 for a fresh run)."""
        resumed = self.folder.open(resume, lock=lock)
        if resumed is None:
            return 0.0
        self.learner.restore(resumed.checkpoint, resumed.trained_state, seed=self.config.run.seed)
        if resumed.buffer is not None:
            self.buffer = resumed.buffer
        self.arena.resume(resumed.arena_results, resumed.checkpoint.step)
        self.selfplay.positions_before = resumed.positions
        return resumed.elapsed_seconds

    def _start_selfplay(self) -> None:
        """Starts the source of games from the weights that play (and, when gating, the last
        that passed its gate)."""
        self.gate_net.load_state_dict(self.learner.play_state())
        # Self-play may run this many positions ahead of what the learner has consumed. Both
        # counts start with the source, so the lead is fixed now: recomputed from a growing
        # buffer it would shrink as fast as self-play fills it, and stall it short of
        # min_buffer_positions, where the learner waits for it.
        self.selfplay_lead = (max(self.config.learner.min_buffer_positions - len(self.buffer), 0)
                              + 16 * self.config.selfplay.num_parallel_games)
        self.source = make_source(self.config.run.backend, self.game_name, self.game_options,
                                  self.game, self.gate_net, self.config,
                                  seed=[self.config.run.seed, 2, self.learner.step],
                                  version=self.learner.version)

    # --- the phases ------------------------------------------------------------------------

    def _collect(self) -> list[Trajectory]:
        """Finished games from the source into the buffer (one move of all games, locally);
        returns them."""
        self.source.allow(self.selfplay_lead
                          + self.learner_samples / self.config.learner.samples_per_position)
        with self.clock(self.selfplay_phase):
            new_positions = 0
            finished = self.source.collect()
            for trajectory in finished:
                if len(trajectory):  # an empty game has no position (the stall watch sees it)
                    self.buffer.add_trajectory(trajectory, discount=self.game.discount)
                if self.game.num_players != 1:
                    self.folder.log_selfplay_game(self.learner.step, trajectory)
                self.selfplay.add(trajectory, self.game.num_players)
                new_positions += len(trajectory)
        if self._buffer_ready():
            self.owed_samples += self.config.learner.samples_per_position * new_positions
        return finished

    def _learn(self) -> None:
        """The training steps the new positions paid for; checkpoints on the way; publish."""
        config = self.config
        trained = False
        while self.owed_samples >= config.learner.batch_size and not self._budget_spent():
            with self.clock("learning"):
                self._train_step()
            trained = True
            if self.learner.step % config.run.checkpoint_every_steps == 0:
                self._checkpoint()
        if trained:
            weights = (self.gate_net.state_dict() if config.run.gating
                       else self.learner.play_state())
            self.source.publish(weights, self.learner.version)

    def _train_step(self) -> None:
        config, learner = self.config, self.learner
        self.last_metrics = learning_step(self.buffer, learner, game=self.game, config=config,
                                          budget_spent=self.budget.spent_share(learner.step))
        self.owed_samples -= config.learner.batch_size
        self.learner_samples += config.learner.batch_size
        if learner.step % config.run.log_every == 0:
            self._log_step()

    def _log_step(self) -> None:
        for scalars in step_scalars(selfplay=self.selfplay, buffer=self.buffer,
                                    learner=self.learner, source=self.source,
                                    last_metrics=self.last_metrics,
                                    seconds=max(self.budget.seconds(), 1e-9),
                                    elapsed_before=self.budget.elapsed_before):
            self.folder.log_scalars(self.learner.step, scalars)

    def _checkpoint(self) -> None:
        """Save, rate the new checkpoint in the arena, then drop what retention lets go."""
        self._save()
        if self.arena.due(self.learner.step):
            self._rate()
        self.folder.prune(self.arena.steps_to_keep())

    def _final_checkpoint(self) -> None:
        if not self.folder.history or self.folder.history[-1][0] != self.learner.step:
            self._save()
        if self.learner.step not in self.arena.rated_steps:
            self._rate()
        # The newest file holds all the arena results, for --resume.
        if len(self.arena.results) > self.folder.results_saved:
            self._save(buffer=False)
        self.folder.prune(self.arena.steps_to_keep())

    def _save(self, buffer: bool = True) -> None:
        with self.clock("checkpoints"):
            started = self.budget.seconds()
            learner = self.learner
            self.folder.save_checkpoint(Snapshot(
                step=learner.step, network_version=learner.version,
                model_state=learner.play_state(), optimizer_state=learner.optimizer_state(),
                trained_state=learner.trained_state(),
                elapsed_seconds=self.budget.elapsed(),
                positions=self.selfplay.total_positions,
                arena_results=tuple(self.arena.results)), buffer=self.buffer if buffer else None)
            self.budget.save_took(self.budget.seconds() - started)

    def _rate(self) -> None:
        """Rates the newest checkpoint; one that passes its gate is what the actors play."""
        if self.arena.rate(self.learner.step, self.selfplay.game_length):
            self.gate_net.load_state_dict(self.learner.play_state())

    # --- the budget ----------------------------------------------------------------------

    def _budget_spent(self) -> bool:
        return self.budget.spent(self.learner.step,
                                 lambda: self.arena.final_matches(self.learner.step),
                                 self.selfplay.game_length)

    def _buffer_ready(self) -> bool:
        return len(self.buffer) >= max(self.config.learner.min_buffer_positions, 1)

    def _time_arena_search(self) -> float:
        with self.clock("arena"):
            return time_arena_search(self.game, self.algorithm, self.gate_net, self.config,
                                     self.learner.step)

    # --- reporting -----------------------------------------------------------------------

    def _show_progress(self) -> None:
        budget, seconds = self.budget, max(self.budget.seconds(), 1e-9)
        done = self.learner.step - budget.start_step if budget.max_steps is not None else seconds
        self.progress.show(done, progress_postfix(
            selfplay=self.selfplay, buffer_positions=len(self.buffer),
            learning=self._buffer_ready(), seconds=seconds, step=self.learner.step,
            last_metrics=self.last_metrics))

    def _summary(self) -> TrainSummary:
        seconds, selfplay = self.budget.seconds(), self.selfplay
        return TrainSummary(
            game=self.game.name, steps=self.learner.step, network_version=self.learner.version,
            games=selfplay.games, positions=selfplay.positions, seconds=seconds,
            positions_per_second=selfplay.positions / seconds if seconds else 0.0,
            learner_samples_per_second=self.learner.samples_per_second,
            last_loss=self.last_metrics.get("loss"), checkpoint=str(self.folder.history[-1][1]),
            elo=self.arena.last_elo, phase_seconds=dict(self.clock.seconds),
            notes=tuple(self.arena.notes), mean_return=selfplay.mean_return,
            buffer_positions=len(self.buffer), buffer_bytes=self.buffer.nbytes)


def learning_step(buffer: ReplayBuffer, learner: Learner, *, game, config: TrainConfig,
                  budget_spent: float | None = None) -> dict:
    """One training step on a batch sampled from ``buffer``: the learner's algorithm builds the
    batch (with the learner's net, or its target network under
    ``muzero.reanalyze_target_steps``, for reanalyze), the learner trains on it, and prioritised
    replay takes the new value errors as priorities. Returns the step's metrics."""
    sample = buffer.sample(config.learner.batch_size, learner.rng,
                           end_fraction=config.muzero.end_window_fraction,
                           end_moves=config.muzero.unroll_steps)
    batch = learner.algorithm.make_batch(buffer, sample, learner.rng, game=game, config=config,
                                         net=learner.target_net(
                                             config.muzero.reanalyze_target_steps))
    metrics = learner.train_step(batch, budget_spent)
    if config.buffer.prioritized:
        buffer.update_priorities(sample.indices, learner.last_value_errors + 1e-3)
    return metrics


def _new_buffer(game, config: TrainConfig) -> ReplayBuffer:
    """An empty replay buffer for ``game`` as ``config.buffer`` sizes it."""
    return ReplayBuffer(config.buffer.capacity_positions, game.observation_shape,
                        game.num_actions, prioritized=config.buffer.prioritized,
                        priority_exponent=config.buffer.priority_exponent,
                        observation_dtype=game.observation_storage,
                        frame_stack=game.frame_stack,
                        repeated_positions=config.buffer.repeated_positions)


def resumed_config(run_dir: str | Path, overrides: list[str],
                   algorithm: str | None = None) -> TrainConfig:
    """The config a ``resume`` of ``run_dir`` goes on with: its last checkpoint's, with
    ``overrides`` (``section.key=value``) on top. A ValueError names what is wrong where the
    folder has no checkpoint or ``algorithm`` (when given) is not the run's."""
    last = latest_checkpoint(run_dir)
    if last is None:
        raise ValueError(f"--resume: no checkpoint in {str(run_dir)!r}")
    config = apply_overrides(config_from_dict(load_checkpoint(last).config), overrides)
    if algorithm is not None and algorithm != config.run.algorithm:
        raise ValueError(f"--resume continues the run's algorithm ({config.run.algorithm}); "
                         f"got --algo {algorithm}")
    return config


def train(game_name: str, config: TrainConfig, run_dir: str | Path, *,
          minutes: float | None = None, steps: int | None = None, resume: bool = False,
          progress: bool = True, game_options: dict | None = None,
          lock: bool = True) -> TrainSummary:
    """Learns ``game_name`` by self-play (``config.run.algorithm``: AlphaZero with the game's
    known rules, or MuZero with a learned model).

    Stops after ``minutes`` of wall time (the final checkpoint and arena included) or ``steps``
    training steps (whichever is given; the default is 5 minutes). With ``resume`` it continues
    from the last checkpoint in ``run_dir`` with its optimiser state and replay buffer. A
    checkpoint (and the buffer) is written every ``run.checkpoint_every_steps`` steps and at exit,
    atomically; ``run.keep_checkpoints`` / ``run.keep_every`` say which stay on disk. Without
    ``lock`` the run takes no writer lock on ``run_dir`` (``--no-lock``).
    """
    trainer = Trainer(game_name, config, run_dir, game_options=game_options, progress=progress)
    return trainer.run(minutes=minutes, steps=steps, resume=resume, lock=lock)


@contextmanager
def _interrupt_flag():
    """An event that SIGINT sets, besides raising KeyboardInterrupt as Python's own handler
    does. A `zeroplay train --ray` run in CI went on training 120 s after SIGINT: it had been
    started with SIGINT ignored (Python then sets no handler), or a C extension swallowed the
    exception. The handler is set over an inherited SIG_IGN, and the loop checks the event, so
    the run stops in both cases. Off the main thread, where handlers cannot be set, the event
    stays clear."""
    interrupted = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield interrupted
        return

    def on_sigint(signum, frame):
        interrupted.set()
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, previous)
