"""Self-play sources: where the actors run and how games and weights travel, by backend name
(``run.backend``):

- ``local``: an actor in the learner's process, interleaved with it (selfplay.sources.local);
- ``process``: actors in child processes (one by default: self-play on one core, learning on
  the other) (selfplay.sources.process);
- ``ray``: actors on a Ray cluster (selfplay.sources.ray, imported only for this backend, so
  that Ray stays an optional extra).

Every backend has the one face the training loop uses, ``SelfPlaySource``
(selfplay.sources.protocol); ``make_source`` builds the one a run names.
"""

from __future__ import annotations

import numpy as np

from selfplay.errors import missing_package
from selfplay.model_io import network_spec
from selfplay.sources.local import LocalSelfPlay
from selfplay.sources.process import ProcessSelfPlay
from selfplay.sources.protocol import SelfPlaySource

__all__ = ["BACKENDS", "RAY_MISSING", "LocalSelfPlay", "ProcessSelfPlay", "SelfPlaySource",
           "make_source"]

BACKENDS = ("local", "process", "ray")
RAY_MISSING = ("run.backend = ray (--ray) needs Ray, which is not installed: "
               "pip install 'zeroplay[ray]'")


def make_source(backend: str, game_name: str, game_options: dict, game, net, config, *, seed,
                version: int = 0) -> SelfPlaySource:
    """The self-play source called ``backend``, starting from ``net``'s weights (version
    ``version``)."""
    if backend == "local":
        return LocalSelfPlay(game, net, config, np.random.default_rng(seed), version)
    if backend == "process":
        return ProcessSelfPlay(game_name, game_options, net, network_spec(net), config, seed=seed,
                               processes=config.run.selfplay_processes)
    if backend == "ray":
        try:
            from selfplay.sources.ray import RaySelfPlay
        except ImportError as error:
            if missing_package(error, "ray"):
                raise ValueError(RAY_MISSING) from None
            raise
        return RaySelfPlay(game_name, game_options, net, network_spec(net), config, seed=seed,
                           version=version)
    raise ValueError(f"unknown run.backend {backend!r}; expected one of {', '.join(BACKENDS)}")
