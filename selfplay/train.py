"""The local training loop (the embedded default): self-play and learning interleaved in one
process, checkpoints with the replay buffer every interval, arena Elo for each checkpoint.

Nothing to start by hand: ``train(...)`` (or ``zeroplay train GAME``) runs everything here.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import games
from selfplay.agents import load_network_evaluator
from selfplay.arena import PairResult, SearchPlayer, play_match, ratings
from selfplay.checkpoint import checkpoint_path, latest_checkpoint, load_checkpoint, save_checkpoint
from selfplay.config import TrainConfig, config_to_dict
from selfplay.learner import Learner, TrainingBatch
from selfplay.model_io import build_network, network_spec
from selfplay.replay import ReplayBuffer
from selfplay.sources import LocalSelfPlay, ProcessSelfPlay

BUFFER_FILE = "buffer.npz"
ARENA_OPENING_PLIES = 2  # random opening moves per arena game pair, so deterministic nets differ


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

    def line(self) -> str:
        loss = "n/a" if self.last_loss is None else f"{self.last_loss:.3f}"
        elo = "" if self.elo is None else f", elo {self.elo:+.0f}"
        return (f"trained {self.game}: {self.steps} steps (network v{self.network_version}), "
                f"{self.games} games, {self.positions} positions in {self.seconds / 60:.1f} min "
                f"({self.positions_per_second:.0f} positions/s, learner "
                f"{self.learner_samples_per_second:.0f} samples/s), loss {loss}{elo}; "
                f"checkpoint {self.checkpoint}")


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
        self.metrics = open(run_dir / "metrics.jsonl", "a", encoding="utf-8")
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
        self.metrics.write(json.dumps({"step": step, **values}) + "\n")
        self.metrics.flush()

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


def _to_batch(sample, buffer_size: int, prioritized: bool) -> TrainingBatch:
    weights = None
    if prioritized:
        # Importance weights 1 / (N P(i)), normalised by the largest (beta = 1: full correction).
        weights = 1.0 / (buffer_size * sample.probabilities)
        weights = (weights / weights.max()).astype(np.float32)
    return TrainingBatch(observations=sample.observations, legal_masks=sample.legal_masks,
                         policies=sample.policies, values=sample.values, weights=weights)


def train(game_name: str, config: TrainConfig, run_dir: str | Path, *,
          minutes: float | None = None, steps: int | None = None, resume: bool = False,
          progress: bool = True, game_options: dict | None = None) -> TrainSummary:
    """Learns ``game_name`` from scratch by self-play (AlphaZero with the game's known rules).

    Stops after ``minutes`` of wall time or ``steps`` training steps (whichever is given; the
    default is 5 minutes). With ``resume`` it continues from the last checkpoint in ``run_dir``
    with its optimiser state and replay buffer. A checkpoint (and the buffer) is written every
    ``run.checkpoint_every_steps`` steps and at exit, atomically.
    """
    if minutes is None and steps is None:
        minutes = 5.0
    game_options = dict(game_options or {})
    game = games.make(game_name, **game_options)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    seed = config.run.seed
    torch.set_num_threads(1)  # small nets: one intra-op thread is fastest (DESIGN.md)

    net = build_network(game, config.network, seed=seed)
    learner = Learner(net, config.learner,
                      symmetries=game.symmetries if config.selfplay.augment_symmetries else (),
                      rng=np.random.default_rng([seed, 1]))
    buffer = ReplayBuffer(config.buffer.capacity_positions, game.observation_shape,
                          game.num_actions, prioritized=config.buffer.prioritized,
                          priority_exponent=config.buffer.priority_exponent)
    history: list[tuple[int, Path]] = []  # (step, path) of this run's checkpoints
    results: list[PairResult] = []
    elapsed_before = 0.0  # wall time of the earlier runs this one resumes
    existing = latest_checkpoint(run_dir)
    if existing is not None and not resume:
        # A fresh run would overwrite this run's checkpoints and buffer.
        raise ValueError(f"{str(run_dir)!r} already holds a run (last checkpoint "
                         f"{existing.name}); pass --resume to continue it, or another --run-dir")
    if resume:
        last = latest_checkpoint(run_dir)
        if last is None:
            raise ValueError(f"--resume: no checkpoint in {str(run_dir)!r}")
        checkpoint = load_checkpoint(last, expected_game=game.name)
        if checkpoint.network_spec != network_spec(net):
            raise ValueError(f"--resume keeps the run's network "
                             f"({checkpoint.network_spec['kwargs']}); the config asks for "
                             f"{network_spec(net)['kwargs']}")
        net.load_state_dict(checkpoint.model_state)
        if checkpoint.optimizer_state is not None:
            learner.load_optimizer_state(checkpoint.optimizer_state)
        learner.step = checkpoint.step
        learner.version = checkpoint.network_version
        buffer_path = run_dir / BUFFER_FILE
        if buffer_path.exists():
            buffer = ReplayBuffer.load(buffer_path)
        extra = checkpoint.extra or {}
        results = [PairResult(**r) for r in extra.get("arena_results", [])]
        history = [(s, run_dir / name) for s, name in extra.get("checkpoints", [])
                   if (run_dir / name).exists()]
        elapsed_before = float(extra.get("elapsed_seconds", 0.0))
        # A resumed run must not replay the first run's random numbers.
        learner.rng = np.random.default_rng([seed, 1, learner.step])

    if config.run.processes == 2:
        source = ProcessSelfPlay(game_name, game_options, net, network_spec(net), config,
                                 seed=[seed, 2, learner.step])
    else:
        source = LocalSelfPlay(game, net, config, np.random.default_rng([seed, 2, learner.step]))
    # Self-play may run this many positions ahead of what the learner has consumed.
    lead = (max(config.learner.min_buffer_positions - len(buffer), 0)
            + 16 * config.selfplay.num_parallel_games)
    arena_rng = np.random.default_rng([seed, 3, learner.step])

    logger = _Logger(run_dir, progress, None if minutes is None else minutes * 60, steps)
    start = time.perf_counter()
    start_step = learner.step
    games_played = positions = 0
    owed_samples = 0.0
    learner_samples = 0  # samples trained on in this run (throttles a self-play process)
    last_metrics: dict = {}
    last_elo: float | None = None
    gate_net = copy.deepcopy(net).eval()  # the weights the actors use when gating

    def save(step_path: Path | None = None) -> Path:
        path = step_path or checkpoint_path(run_dir, learner.step)
        buffer.save(run_dir / BUFFER_FILE)
        if not history or history[-1][0] != learner.step:
            history.append((learner.step, path))
        save_checkpoint(
            path, model_state=net.state_dict(), optimizer_state=learner.optimizer_state(),
            config=config_to_dict(config), game=game.name, game_options=game_options,
            step=learner.step, network_version=learner.version, network_spec=network_spec(net),
            extra={"elapsed_seconds": elapsed_before + time.perf_counter() - start,
                   "arena_results": [r.__dict__ for r in results],
                   "checkpoints": [[s, p.name] for s, p in history]})  # names in run_dir
        return path

    def arena(new_path: Path) -> float | None:
        """Rates the new checkpoint against the previous and the first; returns its Elo."""
        nonlocal last_elo
        if config.run.arena_games == 0 or len(history) < 2:
            return None
        sims = config.run.arena_simulations
        opponents = {history[-2][1], history[0][1]}
        new_player = _checkpoint_player(game, new_path, sims)
        new_score = None
        for opponent_path in sorted(opponents):
            opponent = _checkpoint_player(game, opponent_path, sims)
            result = play_match(game, new_player, opponent, config.run.arena_games, arena_rng,
                                opening_plies=ARENA_OPENING_PLIES)
            results.append(result)
            if opponent_path == history[-2][1]:
                new_score = result.score
        names = [history[0][1].name] + [p.name for _, p in history[1:]]
        try:
            elo = ratings(results, names).rating(new_path.name)
        except ValueError:
            elo = None
        last_elo = elo
        logged = {"arena/score_vs_previous": new_score}
        if elo is not None:
            logged["arena/elo"] = elo
        logger.scalars(learner.step, logged)
        if config.run.gating and new_score is not None and new_score >= config.run.gating_threshold:
            gate_net.load_state_dict(net.state_dict())
        return elo

    def publish() -> None:
        weights = gate_net if config.run.gating else net
        source.publish(weights.state_dict(), learner.version)

    if not history:
        history.append((learner.step, save()))
    try:
        while True:
            elapsed = time.perf_counter() - start
            if minutes is not None and elapsed >= minutes * 60:
                break
            if steps is not None and learner.step - start_step >= steps:
                break
            source.allow(lead + learner_samples / config.learner.samples_per_position)
            new_positions = 0
            for trajectory in source.collect():
                buffer.add_game(
                    observations=trajectory.observations, legal_masks=trajectory.legal_masks,
                    policies=trajectory.policies, values=trajectory.value_targets,
                    players=trajectory.players)
                games_played += 1
                new_positions += len(trajectory)
            positions += new_positions
            if len(buffer) < max(config.learner.min_buffer_positions, 1):
                logger.progress(_done(learner.step - start_step, elapsed, steps),
                                {"games": games_played, "buffer": len(buffer)})
                continue
            owed_samples += config.learner.samples_per_position * new_positions
            trained = False
            while owed_samples >= config.learner.batch_size:
                if steps is not None and learner.step - start_step >= steps:
                    break
                if minutes is not None and time.perf_counter() - start >= minutes * 60:
                    break
                sample = buffer.sample(config.learner.batch_size, learner.rng)
                prioritized = config.buffer.prioritized
                last_metrics = learner.train_step(_to_batch(sample, len(buffer), prioritized),
                                                  augment_symmetries=config.selfplay.augment_symmetries)
                if prioritized:
                    buffer.update_priorities(sample.indices, learner.last_value_errors + 1e-3)
                owed_samples -= config.learner.batch_size
                learner_samples += config.learner.batch_size
                trained = True
                if learner.step % config.run.log_every == 0:
                    seconds = time.perf_counter() - start
                    logger.scalars(learner.step, {
                        **{f"loss/{k}": v for k, v in last_metrics.items()},
                        "selfplay/positions_per_s": positions / seconds,
                        "selfplay/games": games_played,
                        "learner/samples_per_s": learner.samples_per_second,
                        "selfplay/resign_false_positive_rate":
                            source.resign_stats.false_positive_rate,
                    })
                if learner.step % config.run.checkpoint_every_steps == 0:
                    arena(save())
            if trained:
                publish()
            seconds = time.perf_counter() - start
            logger.progress(_done(learner.step - start_step, seconds, steps), {
                "games": games_played, "pos/s": f"{positions / seconds:.0f}",
                "step": learner.step, "loss": f"{last_metrics.get('loss', float('nan')):.3f}"})
    finally:
        source.close()
        final = history[-1][1] if history and history[-1][0] == learner.step else None
        if final is None:
            final = save()
            arena(final)
        logger.close()
    seconds = time.perf_counter() - start
    return TrainSummary(
        game=game.name, steps=learner.step, network_version=learner.version,
        games=games_played, positions=positions, seconds=seconds,
        positions_per_second=positions / seconds if seconds else 0.0,
        learner_samples_per_second=learner.samples_per_second,
        last_loss=last_metrics.get("loss"), checkpoint=str(final), elo=last_elo)


def _done(step_count: int, elapsed: float, steps: int | None) -> float:
    return step_count if steps is not None else elapsed


def _checkpoint_player(game, path: Path, simulations: int) -> SearchPlayer:
    return SearchPlayer(game, load_network_evaluator(str(path), game), simulations,
                        name=path.name)
