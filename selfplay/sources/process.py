"""The ``process`` backend: actors in child processes beside the learner, sharing one allowance
of positions (``run.selfplay_processes``; one by default: self-play on one core, learning on the
other)."""

from __future__ import annotations

import multiprocessing as mp
import queue
import signal
import time

import numpy as np
import torch

from selfplay.sources.local import LocalSelfPlay
from selfplay.sources.metrics import merge_cache_metrics
from selfplay.sources.weights import cpu_weights
from selfplay.sources.actor import ResignStats
from selfplay.trajectory import Trajectory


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

    On two cores the learner can wait for self-play much of the time, so a second actor
    process plays on while the learner waits; they then share the cores with it. Each child
    runs torch with ``threads`` intra-op threads (default: the creating process's count, which
    the CLI sets once)."""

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
        weights = cpu_weights(net.state_dict())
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
        weights = cpu_weights(weights)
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
