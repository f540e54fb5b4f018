"""What the training loop asks of a self-play source, whichever backend runs its actors.

The Trainer makes a source with ``make_source`` and then, once per turn of its loop, calls
``allow`` and ``collect``; after each learning step ``publish``; at each log line
``resign_stats`` and ``metrics``; and ``close`` once, when the run ends (normally or not).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from selfplay.sources.actor import ResignStats
from selfplay.trajectory import Trajectory


@runtime_checkable
class SelfPlaySource(Protocol):
    """Where the learner's games come from: actors that play with the weights they are given.

    Backends: ``LocalSelfPlay`` (selfplay.sources.local), ``ProcessSelfPlay``
    (selfplay.sources.process), ``RaySelfPlay`` (selfplay.sources.ray)."""

    @property
    def resign_stats(self) -> ResignStats:
        """All the source's actors' resignation checks so far, summed (as each actor last
        reported them), from which the loop logs the false-positive rate."""
        ...

    def collect(self) -> list[Trajectory]:
        """The games that have finished since the last call, each whole (never a partial game),
        possibly none. A local source plays one move of its games here; a remote one waits a
        short while for games and returns what has arrived. Raises RuntimeError when the actors
        are gone for good (a dead process; on Ray, from ``publish`` too, an actor that died more
        than ``ray.max_restarts`` times)."""
        ...

    def publish(self, weights: dict, version: int) -> None:
        """Hands the learner's weights (a state dict, numbered ``version``) to the actors. An
        actor takes them once they are ``selfplay.weights_refresh_steps`` versions newer than
        its own; the caller may change ``weights`` afterwards (a source keeps its own copy)."""
        ...

    def allow(self, positions: int) -> None:
        """Lets self-play run until ``positions`` positions in all (counted from the source's
        start) have been shipped, so that ``learner.samples_per_position`` holds whichever of
        self-play and learning is faster. A remote actor may overshoot by the games it has on
        its boards (one move of them; one call of ``ray.moves_per_call`` moves on Ray); the
        local source takes no notice, since the loop itself alternates playing and learning."""
        ...

    def metrics(self) -> dict[str, float]:
        """What the backend measures, logged with the learner's figures: the actors' evaluation
        cache (``cache/*``) and, per backend, its own (``ray/*``); empty when there is nothing
        to say."""
        ...

    def close(self) -> None:
        """Stops the actors and frees what the source started (processes, Ray actors, a Ray
        of its own). Called once; the source is not used afterwards."""
        ...
