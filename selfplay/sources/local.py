"""The ``local`` backend: the actor plays inside the learner's process, interleaved with it.

``LocalSelfPlay`` is also the actor that the other backends run elsewhere: each ``process`` child
and each Ray actor wraps one.
"""

from __future__ import annotations

import copy

import numpy as np

from selfplay import algorithms
from selfplay.sources.metrics import cache_metrics
from selfplay.sources.actor import Actor, ResignStats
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
