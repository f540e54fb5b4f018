"""The training loop: self-play, learning, checkpoints with the replay buffer, arena Elo for the
checkpoints (every one, or every ``run.arena_every_steps``), within a time or step budget.

Nothing to start by hand: ``train(...)`` (or ``zeroplay train GAME``) runs everything here. The
loop is a :class:`Trainer` whose parts read top to bottom in :meth:`Trainer.run`: resume, then
repeat (collect, learn, publish, checkpoint, rate), then a final checkpoint. Where self-play runs
is the backend's business (``selfplay.sources.local``), chosen by ``run.backend``.

A ``minutes`` budget bounds the whole run, the final checkpoint and its arena included: the loop
stops early enough to leave them the time they are expected to take, and an arena that would not
fit is skipped with a message saying so.
"""

from __future__ import annotations

import collections
import copy
import json
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import games
from selfplay import algorithms
from selfplay.arena.players import load_player
from selfplay.arena.matches import ArenaTimeout, PairResult, play_match, random_openings, ratings
from selfplay.checkpoint import (checkpoint_path, latest_checkpoint, load_checkpoint,
                                 prune_checkpoints, save_checkpoint)
from selfplay.config import TrainConfig, config_to_dict
from selfplay.training.learner import Learner
from selfplay.model_io import build_network, network_spec, torch_device
from selfplay.replay.buffer import ReplayBuffer
from selfplay.sources import make_source

BUFFER_FILE = "buffer.npz"
RECENT_EPISODES = 100  # single-player runs report the mean return of the last this many episodes
METRICS_FILE = "metrics.jsonl"  # one JSON object per logged step (``step``, ``time``, scalars)
GAMES_FILE = "games.jsonl"  # the arena's games and sampled self-play games, for replay
SELFPLAY_GAMES_KEPT = 2  # self-play games kept in GAMES_FILE per checkpoint interval
ARENA_OPENING_PLIES = 2  # random opening moves per arena game pair, so deterministic nets differ
TRAINED_WEIGHTS_KEY = "trained_model_state"  # checkpoint extra: the net's own weights where model_state holds their average (learner.ema_decay)
CLOSE_RESERVE_SECONDS = {"local": 0.0, "process": 2.0, "ray": 5.0}  # stopping the source (joining its process, or the actors and a local Ray)


@dataclass(frozen=True)
class TrainSummary:
    """What a run did, for the summary line and for programs."""

    game: str
    steps: int
    network_version: int
    games: int
    positions: int
    seconds: float
    positions_per_second: float
    learner_samples_per_second: float
    last_loss: float | None
    checkpoint: str
    elo: float | None  # the last checkpoint's rating against the earlier ones (run's first = 0)
    phase_seconds: dict = field(default_factory=dict)  # wall seconds per phase of the loop
    notes: tuple[str, ...] = ()  # what the run chose to skip, and why (e.g. the final arena)
    mean_return: float | None = None  # single-player games: mean return of the last self-play episodes
    buffer_positions: int = 0  # positions held by the replay buffer at the end
    buffer_bytes: int = 0  # memory of the replay buffer's arrays (allocated whole at the start)

    def line(self) -> str:
        loss = "n/a" if self.last_loss is None else f"{self.last_loss:.3f}"
        elo = "" if self.elo is None else f", elo {self.elo:+.0f}"
        if self.mean_return is not None:
            elo += f", self-play return {self.mean_return:.1f}"
        phases = ", ".join(f"{name} {seconds:.0f} s" for name, seconds in self.phase_seconds.items())
        notes = "".join(f"; {note}" for note in self.notes)
        return (f"trained {self.game}: {self.steps} steps (network v{self.network_version}), "
                f"{self.games} games, {self.positions} positions in {self.seconds / 60:.1f} min "
                f"({self.positions_per_second:.0f} positions/s, learner "
                f"{self.learner_samples_per_second:.0f} samples/s), loss {loss}{elo}; "
                f"time: {phases}; buffer {self.buffer_positions} positions "
                f"({self.buffer_bytes / 2**20:.0f} MiB){notes}; checkpoint {self.checkpoint}")


class _Logger:
    """TensorBoard scalars when tensorboard is installed; a tqdm bar when asked for."""

    def __init__(self, run_dir: Path, progress: bool, total_seconds: float | None,
                 total_steps: int | None):
        self.writer = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(run_dir / "tb"))
        except ImportError:  # tensorboard is optional; scalars go to metrics.jsonl regardless
            pass
        self.metrics = open(run_dir / METRICS_FILE, "a", encoding="utf-8")
        self.games = open(run_dir / GAMES_FILE, "a", encoding="utf-8")
        self.bar = None
        if progress:
            from tqdm import tqdm

            if total_steps is not None:
                self.bar = tqdm(total=total_steps, unit="step", dynamic_ncols=True)
            else:
                self.bar = tqdm(total=round(total_seconds or 0), unit="s", dynamic_ncols=True,
                                bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f}s {postfix}")

    def scalars(self, step: int, values: dict) -> None:
        if self.writer is not None:
            for key, value in values.items():
                self.writer.add_scalar(key, value, step)
        record = {"step": step, "time": round(time.time(), 3), **values}  # wall time, for plots
        self.metrics.write(json.dumps(record) + "\n")
        self.metrics.flush()

    def keep_game(self, step: int, kind: str, game: str, record: dict) -> None:
        """One played game (``players``, ``actions``, ``returns``) into GAMES_FILE."""
        self.games.write(json.dumps({"kind": kind, "step": step, "game": game,
                                     "time": round(time.time(), 3), **record}) + "\n")
        self.games.flush()

    def note(self, text: str) -> None:
        """A message for the person watching (stderr, above the progress bar)."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def progress(self, done: float, postfix: dict) -> None:
        if self.bar is not None:
            self.bar.n = min(done, self.bar.total)
            self.bar.set_postfix(postfix, refresh=False)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close()
        self.metrics.close()
        self.games.close()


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


class _PhaseClock:
    """Wall seconds spent in each phase of the loop, for the summary line."""

    def __init__(self, names: tuple[str, ...]):
        self.seconds = {name: 0.0 for name in names}

    @contextmanager
    def __call__(self, name: str):
        start = time.monotonic()
        try:
            yield
        finally:
            self.seconds[name] += time.monotonic() - start


class Trainer:
    """One training run in ``run_dir``: the roles (source of games, buffer, learner) and the
    bookkeeping around them (checkpoints, arena, budget, logs).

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
        self.run_dir = Path(run_dir)
        self.progress = progress
        seed = config.run.seed
        self.algorithm = algorithms.get(config.run.algorithm)
        self.algorithm.check_game(self.game)
        self.net = build_network(self.game, config, seed=seed).to(torch_device(config.run.device))
        self.learner = Learner(self.net, config.learner, rng=np.random.default_rng([seed, 1]),
                               algorithm=self.algorithm, algorithm_config=config.muzero)
        self.buffer = ReplayBuffer(config.buffer.capacity_positions, self.game.observation_shape,
                                   self.game.num_actions, prioritized=config.buffer.prioritized,
                                   priority_exponent=config.buffer.priority_exponent,
                                   observation_dtype=self.game.observation_storage,
                                   frame_stack=self.game.frame_stack,
                                   repeated_positions=config.buffer.repeated_positions)
        self.history: list[tuple[int, Path]] = []  # (step, path) of the run's checkpoints
        self.results: list[PairResult] = []  # every arena match of the run
        self.elapsed_before = 0.0  # wall time of the earlier runs this one resumes
        self.positions_before = 0  # self-play positions (frames) of the earlier runs
        self.gate_net = None  # the weights the actors use when gating
        self.notes: list[str] = []
        # counters of this invocation
        self.games_played = self.positions = 0
        self.owed_samples = 0.0
        self.learner_samples = 0
        self.last_metrics: dict = {}
        self.last_elo: float | None = None
        self.rated_steps: set[int] = set()
        self.seconds_per_match: float | None = None  # measured by this run's arenas
        self.last_save_seconds = 1.0
        self.results_saved = 0  # arena results in the newest checkpoint file
        self.seconds_per_arena_move: float | None = None  # one arena search, timed once
        self.recent_returns: collections.deque = collections.deque(maxlen=RECENT_EPISODES)
        self.kept_selfplay_games = 0  # kept since the last checkpoint (SELFPLAY_GAMES_KEPT)

    # --- the run, top to bottom ----------------------------------------------------------

    def run(self, *, minutes: float | None = None, steps: int | None = None,
            resume: bool = False) -> TrainSummary:
        """Trains until ``minutes`` of wall time (everything included) or ``steps`` training
        steps, whichever is given (default: 5 minutes)."""
        if minutes is None and steps is None:
            minutes = 5.0
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._resume_or_refuse(resume)
        self.start = time.monotonic()
        self.deadline = None if minutes is None else self.start + minutes * 60
        self.max_steps = steps
        self.start_step = self.learner.step
        # Beside a self-play process the learner only waits for its games.
        self.selfplay_phase = ("self-play" if self.config.run.backend == "local"
                               else "waiting for self-play")
        self.clock = _PhaseClock((self.selfplay_phase, "learning", "arena", "checkpoints"))
        self.logger = _Logger(self.run_dir, self.progress,
                              None if minutes is None else minutes * 60, steps)
        # The weights the actors start from: the ones that play (and, when gating, the last
        # that passed its gate).
        self.gate_net = copy.deepcopy(self.net).eval()
        self.gate_net.load_state_dict(self.learner.play_state())
        seed, step = self.config.run.seed, self.learner.step
        self.arena_rng = np.random.default_rng([seed, 3, step])
        self.selfplay_lead = (max(self.config.learner.min_buffer_positions - len(self.buffer), 0)
                              + 16 * self.config.selfplay.num_parallel_games)
        self.source = make_source(self.config.run.backend, self.game_name, self.game_options,
                                  self.game, self.gate_net, self.config, seed=[seed, 2, step],
                                  version=self.learner.version)
        try:
            with _interrupt_flag() as interrupted:
                if not self.history:
                    self._checkpoint()
                while not self._budget_spent():
                    if interrupted.is_set():  # a Ctrl-C whose KeyboardInterrupt was swallowed
                        raise KeyboardInterrupt
                    self._collect()
                    if len(self.buffer) >= max(self.config.learner.min_buffer_positions, 1):
                        self._learn()
                    self._show_progress()
        finally:
            self.source.close()
            self._final_checkpoint()
            self.logger.close()
        return self._summary()

    def _resume_or_refuse(self, resume: bool) -> None:
        existing = latest_checkpoint(self.run_dir)
        if existing is not None and not resume:
            # A fresh run would overwrite this run's checkpoints and buffer.
            raise ValueError(f"{str(self.run_dir)!r} already holds a run (last checkpoint "
                             f"{existing.name}); pass --resume to continue it, or another --run-dir")
        if not resume:
            return
        if existing is None:
            raise ValueError(f"--resume: no checkpoint in {str(self.run_dir)!r}")
        checkpoint = load_checkpoint(existing, expected_game=self.game.name)
        if checkpoint.network_spec != network_spec(self.net):
            raise ValueError(f"--resume keeps the run's network "
                             f"({checkpoint.network_spec['kwargs']}); the config asks for "
                             f"{network_spec(self.net)['kwargs']}")
        extra = checkpoint.extra or {}
        # Under learner.ema_decay the checkpoint's weights are the average, which plays; the
        # net's own are kept beside them. A run that had no average starts one from its net.
        trained = extra.get(TRAINED_WEIGHTS_KEY)
        self.net.load_state_dict(checkpoint.model_state if trained is None else trained)
        self.learner.load_average(None if trained is None else checkpoint.model_state)
        if checkpoint.optimizer_state is not None:
            self.learner.load_optimizer_state(checkpoint.optimizer_state)
        self.learner.step = checkpoint.step
        self.learner.version = checkpoint.network_version
        buffer_path = self.run_dir / BUFFER_FILE
        if buffer_path.exists():
            self.buffer = ReplayBuffer.load(
                buffer_path, repeated_positions=self.config.buffer.repeated_positions)
        self.results = [PairResult(**r) for r in extra.get("arena_results", [])]
        self.results_saved = len(self.results)
        # Pruned checkpoints are gone from the disk; their results stay in self.results.
        self.history = [(s, self.run_dir / name) for s, name in extra.get("checkpoints", [])
                        if (self.run_dir / name).exists()]
        self.elapsed_before = float(extra.get("elapsed_seconds", 0.0))
        self.positions_before = int(extra.get("positions", _logged_frames(self.run_dir)))
        self.rated_steps = {s for s, _ in self.history}  # rated (or skipped) by the earlier run
        # A resumed run must not replay the first run's random numbers.
        self.learner.rng = np.random.default_rng([self.config.run.seed, 1, self.learner.step])

    def _collect(self) -> None:
        """Finished games from the source into the buffer (one move of all games, locally)."""
        # Self-play may run this many positions ahead of what the learner has consumed. Both
        # counts start with the source, so the lead is fixed then: recomputed from a growing
        # buffer it would shrink as fast as self-play fills it, and stall it short of
        # min_buffer_positions, where the learner waits for it.
        self.source.allow(self.selfplay_lead
                          + self.learner_samples / self.config.learner.samples_per_position)
        with self.clock(self.selfplay_phase):
            new_positions = 0
            for trajectory in self.source.collect():
                if len(trajectory):  # a resignation before the first move leaves no position
                    self.buffer.add_trajectory(trajectory, discount=self.game.discount)
                if self.game.num_players == 1:
                    self.recent_returns.append(float(trajectory.returns[0]))
                else:
                    self._keep_selfplay_game(trajectory)
                self.games_played += 1
                new_positions += len(trajectory)
        self.positions += new_positions
        if len(self.buffer) >= max(self.config.learner.min_buffer_positions, 1):
            self.owed_samples += self.config.learner.samples_per_position * new_positions

    def _keep_selfplay_game(self, trajectory) -> None:
        """The first few games of each checkpoint interval, for replay (a board game's
        self-play starts from the initial position)."""
        if self.kept_selfplay_games >= SELFPLAY_GAMES_KEPT or not len(trajectory):
            return
        self.kept_selfplay_games += 1
        self.logger.keep_game(self.learner.step, "selfplay", self.game.name, {
            "players": ["self-play", "self-play"], "actions": trajectory.actions.tolist(),
            "returns": [float(r) for r in trajectory.returns], "end": trajectory.end})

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
        sample = self.buffer.sample(config.learner.batch_size, learner.rng)
        batch = self.algorithm.make_batch(self.buffer, sample, learner.rng, game=self.game,
                                          config=config, net=self.net)
        self.last_metrics = learner.train_step(batch, self._budget_spent_share())
        if config.buffer.prioritized:
            self.buffer.update_priorities(sample.indices, learner.last_value_errors + 1e-3)
        self.owed_samples -= config.learner.batch_size
        self.learner_samples += config.learner.batch_size
        if learner.step % config.run.log_every == 0:
            seconds = max(time.monotonic() - self.start, 1e-9)
            if self.recent_returns:
                self.logger.scalars(learner.step, {
                    "selfplay/episode_return": self.mean_return,
                    "selfplay/frames": self.positions_before + self.positions,
                    "run/minutes": (self.elapsed_before + seconds) / 60})
            self.logger.scalars(learner.step, {"buffer/positions": len(self.buffer),
                                               "buffer/bytes": self.buffer.nbytes})
            self.logger.scalars(learner.step, {
                **{f"loss/{k}": v for k, v in self.last_metrics.items()},
                "selfplay/positions_per_s": self.positions / seconds,
                "selfplay/games": self.games_played,
                "learner/samples_per_s": learner.samples_per_second,
                "selfplay/resign_false_positive_rate": self.source.resign_stats.false_positive_rate,
                **self.source.metrics(),
            })

    def _checkpoint(self) -> None:
        """Save, rate the new checkpoint in the arena, then drop what retention lets go."""
        path = self._save()
        every = self.config.run.arena_every_steps
        if not every or self.learner.step % every == 0:
            self._rate(path)
        self._prune()
        self.kept_selfplay_games = 0

    def _final_checkpoint(self) -> None:
        if not self.history or self.history[-1][0] != self.learner.step:
            self._save()
        if self.learner.step not in self.rated_steps:
            self._rate(self.history[-1][1])
        if len(self.results) > self.results_saved:  # the newest file holds them all, for --resume
            self._save(buffer=False)
        self._prune()

    # --- the parts -----------------------------------------------------------------------

    def _save(self, buffer: bool = True) -> Path:
        with self.clock("checkpoints"):
            started = time.monotonic()
            path = checkpoint_path(self.run_dir, self.learner.step)
            if buffer:
                self.buffer.save(self.run_dir / BUFFER_FILE)
            if not self.history or self.history[-1][0] != self.learner.step:
                self.history.append((self.learner.step, path))
            trained = ({} if self.learner.average is None
                       else {TRAINED_WEIGHTS_KEY: self.net.state_dict()})
            save_checkpoint(
                path, model_state=self.learner.play_state(),
                optimizer_state=self.learner.optimizer_state(),
                config=config_to_dict(self.config), game=self.game.name,
                game_options=self.game_options, step=self.learner.step,
                network_version=self.learner.version, network_spec=network_spec(self.net),
                extra={"elapsed_seconds": self.elapsed_before + time.monotonic() - self.start,
                       "positions": self.positions_before + self.positions,
                       "arena_results": [r.__dict__ for r in self.results],
                       "checkpoints": [[s, p.name] for s, p in self.history],  # names in run_dir
                       **trained})
            self.results_saved = len(self.results)
            self.last_save_seconds = time.monotonic() - started
        return path

    def _rate(self, new_path: Path) -> None:
        """Rates the new checkpoint against the last one rated and the first, if the budget
        allows."""
        config = self.config
        self.rated_steps.add(self.learner.step)
        if config.run.arena_games == 0 or len(self.history) < 2 or self.game.num_players != 2:
            return  # matches need two players; single-player runs log their episode returns
        previous = self._last_rated(self.history[:-1])[1]
        opponents = sorted({previous, self.history[0][1]})
        needed = self._arena_estimate(len(opponents))
        left = self._seconds_left()
        if left is not None and needed is not None and needed > left:
            self._skip_arena(new_path, f"expected to take {needed:.0f} s, {max(left, 0):.0f} s "
                                       f"of the budget left")
            return
        sims = config.run.arena_simulations
        new_score = None
        with self.clock("arena"):
            started = time.monotonic()
            try:
                new_player = _checkpoint_player(self.game, new_path, sims, self.config)
                played, kept = [], []
                for opponent_path in opponents:
                    opponent = _checkpoint_player(self.game, opponent_path, sims, self.config)
                    played.append(play_match(self.game, new_player, opponent, config.run.arena_games,
                                             self.arena_rng, opening_plies=ARENA_OPENING_PLIES,
                                             deadline=self.deadline, games=kept))
            except ArenaTimeout:
                self._skip_arena(new_path, "the budget ran out during its games")
                return
            self.seconds_per_match = (time.monotonic() - started) / len(opponents)
        for record in kept:
            self.logger.keep_game(self.learner.step, "arena", self.game.name, record)
        for opponent_path, result in zip(opponents, played):
            self.results.append(result)
            if opponent_path == previous:
                new_score = result.score
        names = [self.history[0][1].name] + [p.name for _, p in self.history[1:]]
        logged = {"arena/score_vs_previous": new_score}
        try:
            fitted = ratings(self.results, names)
            index = fitted.names.index(new_path.name)
            elo = float(fitted.ratings[index])
            logged.update({"arena/elo": elo, "arena/elo_lower": float(fitted.lower[index]),
                           "arena/elo_upper": float(fitted.upper[index])})
        except ValueError:
            elo = None
        self.last_elo = elo
        self.logger.scalars(self.learner.step, logged)
        if config.run.gating and new_score is not None and new_score >= config.run.gating_threshold:
            self.gate_net.load_state_dict(self.learner.play_state())

    def _last_rated(self, history: list[tuple[int, Path]]) -> tuple[int, Path]:
        """The newest (step, path) of ``history`` that played an arena match, else the first (the
        arena's anchor). From the results, so a resumed run finds it too."""
        played = {r.first for r in self.results} | {r.second for r in self.results}
        return next((entry for entry in reversed(history) if entry[1].name in played),
                    self.history[0])

    def _skip_arena(self, path: Path, why: str) -> None:
        note = f"arena for {path.name} skipped: {why}"
        self.notes.append(note)
        self.logger.note(f"zeroplay train: {note}")
        self.logger.scalars(self.learner.step, {"arena/skipped": 1})

    def _prune(self) -> None:
        run = self.config.run
        # The arena's anchor and the checkpoint the next arena plays (the last one rated).
        opponents = (self.history[0][0], self._last_rated(self.history)[0]) if self.history else ()
        prune_checkpoints(self.run_dir, keep_last=run.keep_checkpoints, keep_every=run.keep_every,
                          keep_steps=opponents)

    # --- the budget ----------------------------------------------------------------------

    def _seconds_left(self) -> float | None:
        return None if self.deadline is None else self.deadline - time.monotonic()

    def _budget_spent_share(self) -> float | None:
        """How much of the run's budget is gone, 0 to 1 (the further of wall time and steps),
        counting a resumed run's earlier time and steps; None without a budget."""
        shares = []
        if self.deadline is not None:
            total = self.elapsed_before + (self.deadline - self.start)
            shares.append((self.elapsed_before + time.monotonic() - self.start) / total)
        if self.max_steps is not None:
            shares.append(self.learner.step / max(self.start_step + self.max_steps, 1))
        return min(max(shares), 1.0) if shares else None

    def _budget_spent(self) -> bool:
        if self.max_steps is not None and self.learner.step - self.start_step >= self.max_steps:
            return True
        left = self._seconds_left()
        return left is not None and left <= self._final_reserve()

    def _final_reserve(self) -> float:
        """Seconds to keep for what follows the loop: closing the source, the final save and
        its arena (when one would be played and can be estimated)."""
        reserve = CLOSE_RESERVE_SECONDS[self.config.run.backend] + 2 * self.last_save_seconds
        # Nothing trained since the last rated checkpoint: the run would end without an arena.
        new_weights = self.learner.step not in self.rated_steps
        two_players = self.game.num_players == 2
        if self.config.run.arena_games and self.history and new_weights and two_players:
            opponents = len({self._last_rated(self.history), self.history[0]})
            reserve += self._arena_estimate(opponents) or 0.0
        return reserve

    def _arena_estimate(self, matches: int) -> float | None:
        """Expected seconds of ``matches`` arena matches: as long as this run's last ones took,
        or, before any, a timed arena search times the searches a match makes."""
        if self.seconds_per_match is not None:
            return matches * self.seconds_per_match
        if self.games_played == 0:
            return None  # no game length to go by yet
        if self.seconds_per_arena_move is None:
            self.seconds_per_arena_move = self._time_arena_search()
        # A match plays its games in lockstep: one search per side per ply of its games (an
        # overestimate, as finished games drop out of the searches).
        game_length = self.positions / self.games_played
        return matches * 2 * game_length * self.seconds_per_arena_move

    def _time_arena_search(self) -> float:
        """Seconds of one arena search: half the arena's games (one side's) at its simulations,
        with the current network (best of two, the first may warm up). Each is a new player on
        new openings: a second search of the same positions would be answered from the first
        one's evaluation cache, and time a fraction of what a match's searches take."""
        run = self.config.run
        rng = np.random.default_rng([run.seed, 4, self.learner.step])  # not the arena's stream
        times = []
        with self.clock("arena"):
            for _ in range(2):
                player = self.algorithm.player(self.game, copy.deepcopy(self.gate_net),
                                               run.arena_simulations, name="probe",
                                               backend=self.config.search.inference_backend)
                states = random_openings(self.game, max(run.arena_games // 2, 1),
                                         ARENA_OPENING_PLIES, rng)
                started = time.monotonic()
                player.choose(states, rng)
                times.append(time.monotonic() - started)
        return min(times)

    # --- reporting -----------------------------------------------------------------------

    @property
    def mean_return(self) -> float | None:
        """Mean return of the last RECENT_EPISODES self-play episodes (single-player games)."""
        return float(np.mean(self.recent_returns)) if self.recent_returns else None

    def _show_progress(self) -> None:
        seconds = max(time.monotonic() - self.start, 1e-9)
        done = self.learner.step - self.start_step if self.max_steps is not None else seconds
        if len(self.buffer) < max(self.config.learner.min_buffer_positions, 1):
            self.logger.progress(done, {"games": self.games_played, "buffer": len(self.buffer)})
            return
        self.logger.progress(done, {
            "games": self.games_played, "pos/s": f"{self.positions / seconds:.0f}",
            "step": self.learner.step,
            "loss": f"{self.last_metrics.get('loss', float('nan')):.3f}"})

    def _summary(self) -> TrainSummary:
        seconds = time.monotonic() - self.start
        return TrainSummary(
            game=self.game.name, steps=self.learner.step, network_version=self.learner.version,
            games=self.games_played, positions=self.positions, seconds=seconds,
            positions_per_second=self.positions / seconds if seconds else 0.0,
            learner_samples_per_second=self.learner.samples_per_second,
            last_loss=self.last_metrics.get("loss"), checkpoint=str(self.history[-1][1]),
            elo=self.last_elo, phase_seconds=dict(self.clock.seconds), notes=tuple(self.notes),
            mean_return=self.mean_return, buffer_positions=len(self.buffer),
            buffer_bytes=self.buffer.nbytes)


def train(game_name: str, config: TrainConfig, run_dir: str | Path, *,
          minutes: float | None = None, steps: int | None = None, resume: bool = False,
          progress: bool = True, game_options: dict | None = None) -> TrainSummary:
    """Learns ``game_name`` by self-play (AlphaZero with the game's known rules).

    Stops after ``minutes`` of wall time (the final checkpoint and arena included) or ``steps``
    training steps (whichever is given; the default is 5 minutes). With ``resume`` it continues
    from the last checkpoint in ``run_dir`` with its optimiser state and replay buffer. A
    checkpoint (and the buffer) is written every ``run.checkpoint_every_steps`` steps and at exit,
    atomically; ``run.keep_checkpoints`` / ``run.keep_every`` say which stay on disk.
    """
    trainer = Trainer(game_name, config, run_dir, game_options=game_options, progress=progress)
    return trainer.run(minutes=minutes, steps=steps, resume=resume)


def _logged_frames(run_dir: Path) -> int:
    """The last ``selfplay/frames`` in a run's metrics.jsonl (checkpoints written before they
    kept the count), or 0."""
    frames = 0
    path = run_dir / METRICS_FILE
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                frames = int(json.loads(line).get("selfplay/frames", frames))
            except (ValueError, AttributeError):
                continue
    return frames


def _checkpoint_player(game, path: Path, simulations: int, config):
    """A checkpoint's player for the run's arena, on the run's device and inference backend."""
    return load_player(str(path), game, simulations, name=path.name, device=config.run.device,
                       backend=config.search.inference_backend)
