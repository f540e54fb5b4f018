"""Where the learner's games come from, by backend name (``run.backend``): ``local``, an actor in
the same process (interleaved), ``process``, actors in child processes (one by default:
self-play on one core, learning on the other), or ``ray``, actors on a Ray cluster (``selfplay.sources.ray``,
imported only then).

Both have one face: ``collect()`` returns finished trajectories, ``publish(weights, version)``
hands new weights to the actor, ``allow(positions)`` caps how far self-play may run ahead of the
learner (so that ``samples_per_position`` holds whichever side is faster), ``metrics()`` says
what the backend measures (logged with the learner's figures).
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import queue
import signal
import time

import numpy as np
import torch

from selfplay import algorithms
from selfplay.training.actor import Actor, ResignStats
from selfplay.errors import missing_package
from selfplay.training.trajectory import Trajectory


class LocalSelfPlay:
    """The actor runs inside ``collect``: one move of all its games per call."""

    def __init__(self, game, net, config, rng: np.random.Generator, version: int = 0):
        self.net = copy.deepcopy(net).eval()
        self.actor = Actor(game, self.net, config.search, config.selfplay, rng,
                           algorithm=algorithms.get(config.run.algorithm))
        self.version = version
        self.refresh_steps = config.selfplay.weights_refresh_steps

    @property
    def resign_stats(self) -> ResignStats:
        return self.actor.resign_stats

    def collect(self) -> list[Trajectory]:
        return self.actor.play_move()

    def publish(self, weights: dict, version: int) -> None:
        """Takes ``weights`` if they are ``selfplay.weights_refresh_steps`` versions newer."""
        if version - self.version >= self.refresh_steps:
            self.net.load_state_dict(weights)
            self.version = version

    def allow(self, positions: int) -> None:
        pass  # interleaved: the loop itself alternates self-play and learning

    def metrics(self) -> dict[str, float]:
        return cache_metrics(self.actor)

    def close(self) -> None:
        pass


def _actor_process(game_name, game_options, config, network_spec, weights, seed, threads, index,
                   trajectories, weight_updates, produced, allowed, stop):
    """Body of a self-play process: plays moves while the positions all the processes have
    shipped (``produced``) are fewer than ``allowed``; ships finished games tagged ``index``."""
    import games
    from selfplay.model_io import network_from_spec

    # Ctrl-C reaches the whole process group: the learner shuts this process down itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(threads)  # the learner's count: a spawned child starts at torch's default
    game = games.make(game_name, **game_options)
    net = network_from_spec(network_spec)
    net.load_state_dict(weights)
    net.to(config.run.device)
    source = LocalSelfPlay(game, net, config, np.random.default_rng(seed))
    while not stop.is_set():
        latest = None
        while True:  # keep only the newest weights
            try:
                latest = weight_updates.get_nowait()
            except queue.Empty:
                break
        if latest is not None:
            source.publish(*latest)
        if produced.value >= allowed.value:
            time.sleep(0.01)
            continue
        finished = source.collect()
        if finished:
            with produced.get_lock():
                produced.value += sum(len(t) for t in finished)
            stats = source.resign_stats
            trajectories.put((index, finished, stats.would_resign, stats.false_positives,
                              source.metrics()))


class ProcessSelfPlay:
    """Actors in ``processes`` child processes (spawned: clean interpreters, each with its own
    numba, torch, games and evaluation cache), sharing one allowance of positions.

    On two cores the learner can wait for self-play much of the time (connect4 at 32
    simulations a move: 38% of its training time; at its config's 16, about 6%), so a second
    actor process plays on while the learner waits; they then share the cores with it. Each
    child runs torch with ``threads`` intra-op threads (default: the creating process's count,
    which the CLI sets once)."""

    def __init__(self, game_name, game_options, net, network_spec, config, seed,
                 threads: int | None = None, processes: int = 1):
        context = mp.get_context("spawn")
        self.trajectories = context.Queue()
        self.weight_updates = [context.Queue() for _ in range(processes)]
        self.produced = context.Value("q", 0)
        self.allowed = context.Value("q", 0)
        self.stop = context.Event()
        self._stats = [ResignStats()] * processes  # each child's, as of its last shipment
        self._metrics: list[dict[str, float]] = [{} for _ in range(processes)]
        weights = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        seeds = list(np.atleast_1d(seed))
        self.processes = [
            context.Process(
                target=_actor_process, daemon=True,
                args=(game_name, game_options, config, network_spec, weights,
                      seed if index == 0 else [*seeds, index],
                      threads or torch.get_num_threads(), index, self.trajectories,
                      self.weight_updates[index], self.produced, self.allowed, self.stop))
            for index in range(processes)]
        for process in self.processes:
            process.start()

    @property
    def resign_stats(self) -> ResignStats:
        return ResignStats.total(self._stats)

    def collect(self) -> list[Trajectory]:
        finished: list[Trajectory] = []
        timeout = 0.05
        while True:
            try:
                index, batch, would_resign, false_positives, metrics = self.trajectories.get(
                    timeout=timeout)
            except queue.Empty:
                break
            self._metrics[index] = metrics
            self._stats[index] = ResignStats(would_resign, false_positives)
            finished.extend(batch)
            timeout = 0.0 if finished else timeout
        if not finished:
            for process in self.processes:
                if not process.is_alive():
                    raise RuntimeError(f"a self-play process died (exit code {process.exitcode})")
        return finished

    def publish(self, weights: dict, version: int) -> None:
        weights = {k: v.detach().cpu().clone() for k, v in weights.items()}
        for updates in self.weight_updates:
            updates.put((weights, version))

    def allow(self, positions: int) -> None:
        self.allowed.value = int(positions)

    def metrics(self) -> dict[str, float]:
        return merge_cache_metrics(self._metrics)

    def close(self) -> None:
        self.stop.set()
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=5)


def cache_metrics(actor) -> dict[str, float]:
    """The actor's evaluation cache figures (``cache/*``), where its search model has one."""
    evaluator = getattr(actor.model, "evaluator", None)
    if not hasattr(evaluator, "hit_rate"):
        return {}
    return {"cache/hits": float(evaluator.hits), "cache/misses": float(evaluator.misses),
            "cache/hit_rate": evaluator.hit_rate}


def merge_cache_metrics(parts: list[dict[str, float]]) -> dict[str, float]:
    """Several actors' ``cache_metrics`` as one: hits and misses summed, the hit rate of the sums."""
    if not any(parts):
        return {}
    hits = sum(p.get("cache/hits", 0.0) for p in parts)
    misses = sum(p.get("cache/misses", 0.0) for p in parts)
    return {"cache/hits": hits, "cache/misses": misses,
            "cache/hit_rate": hits / (hits + misses) if hits + misses else 0.0}


BACKENDS = ("local", "process", "ray")
RAY_MISSING = ("run.backend = ray (--ray) needs Ray, which is not installed: "
               "pip install 'zeroplay[ray]'")


def make_source(backend: str, game_name: str, game_options: dict, game, net, config, *, seed,
                version: int = 0):
    """The self-play source called ``backend``, starting from ``net``'s weights (version
    ``version``)."""
    if backend == "local":
        return LocalSelfPlay(game, net, config, np.random.default_rng(seed), version)
    if backend == "process":
        from selfplay.model_io import network_spec

        return ProcessSelfPlay(game_name, game_options, net, network_spec(net), config, seed=seed,
                               processes=config.run.selfplay_processes)
    if backend == "ray":
        from selfplay.model_io import network_spec

        try:
            from selfplay.sources.ray import RaySelfPlay
        except ImportError as error:
            if missing_package(error, "ray"):
                raise ValueError(RAY_MISSING) from None
            raise
        return RaySelfPlay(game_name, game_options, net, network_spec(net), config, seed=seed,
                           version=version)
    raise ValueError(f"unknown run.backend {backend!r}; expected one of {', '.join(BACKENDS)}")
