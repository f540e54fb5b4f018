"""Where the learner's games come from, by backend name (``run.backend``): ``local``, an actor in
the same process (interleaved), ``process``, an actor in a second process (self-play on one
core, learning on the other), or ``ray``, actors on a Ray cluster (``selfplay.ray_source``,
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
from selfplay.actor import Actor, ResignStats
from selfplay.errors import missing_package
from selfplay.trajectory import Trajectory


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


def _actor_process(game_name, game_options, config, network_spec, weights, seed, threads,
                   trajectories, weight_updates, allowed, stop):
    """Body of the self-play process: plays moves while allowed, ships finished games."""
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
    positions = 0
    while not stop.is_set():
        latest = None
        while True:  # keep only the newest weights
            try:
                latest = weight_updates.get_nowait()
            except queue.Empty:
                break
        if latest is not None:
            source.publish(*latest)
        if positions >= allowed.value:
            time.sleep(0.01)
            continue
        finished = source.collect()
        if finished:
            positions += sum(len(t) for t in finished)
            stats = source.resign_stats
            trajectories.put((finished, stats.would_resign, stats.false_positives,
                              source.metrics()))


class ProcessSelfPlay:
    """An actor in a child process (spawned: a clean interpreter, its own numba and torch).

    The child runs torch with ``threads`` intra-op threads (default: the creating process's
    count, which the CLI sets once)."""

    def __init__(self, game_name, game_options, net, network_spec, config, seed,
                 threads: int | None = None):
        context = mp.get_context("spawn")
        self.trajectories = context.Queue()
        self.weight_updates = context.Queue()
        self.allowed = context.Value("q", 0)
        self.stop = context.Event()
        self.resign_stats = ResignStats()
        self._metrics: dict[str, float] = {}  # the child's, as of its last shipment
        weights = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        self.process = context.Process(
            target=_actor_process, daemon=True,
            args=(game_name, game_options, config, network_spec, weights, seed,
                  threads or torch.get_num_threads(), self.trajectories, self.weight_updates,
                  self.allowed, self.stop))
        self.process.start()

    def collect(self) -> list[Trajectory]:
        finished: list[Trajectory] = []
        timeout = 0.05
        while True:
            try:
                batch, would_resign, false_positives, metrics = self.trajectories.get(
                    timeout=timeout)
            except queue.Empty:
                break
            self._metrics = metrics
            finished.extend(batch)
            self.resign_stats = ResignStats(would_resign, false_positives)
            timeout = 0.0 if finished else timeout
        if not finished and not self.process.is_alive():
            raise RuntimeError(f"the self-play process died (exit code {self.process.exitcode})")
        return finished

    def publish(self, weights: dict, version: int) -> None:
        self.weight_updates.put(({k: v.detach().cpu().clone() for k, v in weights.items()},
                                 version))

    def allow(self, positions: int) -> None:
        self.allowed.value = int(positions)

    def metrics(self) -> dict[str, float]:
        return dict(self._metrics)

    def close(self) -> None:
        self.stop.set()
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)


def cache_metrics(actor) -> dict[str, float]:
    """The actor's evaluation cache figures (``cache/*``), where its search model has one."""
    evaluator = getattr(actor.model, "evaluator", None)
    if not hasattr(evaluator, "hit_rate"):
        return {}
    return {"cache/hits": float(evaluator.hits), "cache/misses": float(evaluator.misses),
            "cache/hit_rate": evaluator.hit_rate}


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

        return ProcessSelfPlay(game_name, game_options, net, network_spec(net), config, seed=seed)
    if backend == "ray":
        from selfplay.model_io import network_spec

        try:
            from selfplay.ray_source import RaySelfPlay
        except ImportError as error:
            if missing_package(error, "ray"):
                raise ValueError(RAY_MISSING) from None
            raise
        return RaySelfPlay(game_name, game_options, net, network_spec(net), config, seed=seed,
                           version=version)
    raise ValueError(f"unknown run.backend {backend!r}; expected one of {', '.join(BACKENDS)}")
