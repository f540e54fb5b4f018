"""Self-play on a Ray cluster (``run.backend = "ray"``): the same ``SelfPlaySource`` face as
``local`` and ``process`` (selfplay.sources.protocol), with ``ray.actors`` actors.

Roles. Each ``SelfPlayActor`` is a Ray actor that owns B games (``selfplay.num_parallel_games``)
and plays them in lockstep exactly as the local actor does (it wraps ``LocalSelfPlay``). The
learner and the replay buffer stay in the driver process: finished games arrive once, whole, so
the buffer (and reanalyze, which needs it) has one owner and no second copy to keep in step.

Weights. ``publish`` makes one immutable object per version (one ``ray.put``); every call to an
actor carries the newest version's reference inside a list, so that Ray does not resolve it: an
actor fetches the weights only when its version is older. Old versions are freed when the last
reference to them goes.

Pull, not push. The driver keeps at most one call in flight per actor; a call plays
``ray.moves_per_call`` moves of the actor's games and returns the games that finished. A new call
goes out only while self-play is inside its allowance (``allow``, the ``samples_per_position``
throttle), so actors wait rather than run ahead and the object store holds at most one chunk of
games per actor. A call's weights are those of the version current when it left; ``publish``
waits for calls more than ``ray.max_weight_lag`` versions behind, which bounds the staleness of
every game that reaches the buffer.

Faults. Actors restart after a crash (``ray.max_restarts``; ``SIGKILL`` included), from their
constructor: the first call after a restart carries the newest weights, which the actor loads
before it plays a move. The games a dead actor had on its boards die with it: only finished games
ever leave an actor, so no partial game reaches the buffer. Restarts are counted
(``ray/actor_restarts``).

Importing this module imports Ray; nothing else in zeroplay does (``make_source`` imports it only
for ``run.backend = "ray"``).
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time

import numpy as np
import ray
import torch

from selfplay.sources.local import LocalSelfPlay
from selfplay.sources.metrics import merge_cache_metrics
from selfplay.sources.weights import cpu_weights
from selfplay.sources.actor import ResignStats
from selfplay.trajectory import Trajectory


class SelfPlayActor:
    """One self-play actor: B games in lockstep, as ``LocalSelfPlay`` plays them.

    Ray runs it as ``ray::SelfPlayActor`` with ``ray.actor_cpus`` CPUs and that many torch
    intra-op threads."""

    def __init__(self, game_name: str, game_options: dict, config, network_spec: dict,
                 weights: dict, version: int, seed: list[int], threads: int):
        import games
        from selfplay.model_io import network_from_spec

        torch.set_num_threads(threads)
        if ray.get_runtime_context().was_current_actor_reconstructed:
            # A restarted actor must not replay the games of its first life.
            seed = [*seed, time.time_ns() % (1 << 32), os.getpid()]
        game = games.make(game_name, **game_options)
        net = network_from_spec(network_spec)
        net.load_state_dict(weights)
        self.source = LocalSelfPlay(game, net, config, np.random.default_rng(seed), version)

    def play(self, version: int, weights: list, moves: int) -> dict:
        """Loads ``weights[0]`` (an ObjectRef of version ``version``) if this actor's weights
        are ``selfplay.weights_refresh_steps`` versions older, plays ``moves`` moves of all its
        games, and returns the games that finished with the version they were played with and
        this call's timing."""
        if version - self.source.version >= self.source.refresh_steps:
            self.source.publish(ray.get(weights[0]), version)
        start = time.perf_counter()
        finished: list[Trajectory] = []
        for _ in range(moves):
            finished.extend(self.source.collect())
        stats = self.source.resign_stats
        return {"trajectories": finished, "version": self.source.version,
                "seconds": time.perf_counter() - start,
                "would_resign": stats.would_resign, "false_positives": stats.false_positives,
                "metrics": self.source.metrics()}

    def pid(self) -> int:
        return os.getpid()


@dataclasses.dataclass
class _ActorState:
    handle: object
    call: object | None = None  # the ObjectRef of the call in flight
    call_version: int = 0  # the weights version the call in flight was sent with
    positions: int = 0  # positions of finished games received from this actor
    seconds: float = 0.0  # seconds this actor spent playing them
    restarts: int = 0
    down: bool = False  # died, and not yet heard from since (Ray is restarting it)
    retry_at: float = 0.0  # while down: no call before this time.monotonic()
    resign_stats: ResignStats = dataclasses.field(default_factory=ResignStats)
    metrics: dict = dataclasses.field(default_factory=dict)  # the actor's own, as last shipped


def connect(address: str | None, num_cpus: int | None = None) -> bool:
    """Joins the cluster at ``address`` ("auto" or "HOST:PORT"), or starts a local one with
    ``num_cpus`` (default: this machine's count) when ``address`` is None. Returns whether this
    call started Ray (and so owns its shutdown); an already initialised Ray is used as it is."""
    if ray.is_initialized():
        return False
    if address is None:
        # "local" starts a cluster of our own: without it Ray would join whatever RAY_ADDRESS or
        # the machine's last started cluster names (a test's, another run's), and refuse
        # num_cpus there.
        ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1,
                 include_dashboard=False, log_to_driver=False, configure_logging=False)
    else:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    return True


class RaySelfPlay:
    """``ray.actors`` SelfPlayActors behind the ``SelfPlaySource`` face (see the module docstring).

    Args:
      game_name, game_options: the game, as ``games.make`` takes it (actors build their own).
      net: the network whose weights the actors start from.
      network_spec: ``model_io.network_spec(net)``, from which actors rebuild it.
      config: the run's TrainConfig (its ``ray`` section says how many actors and where).
      seed: the run's self-play seed; actor i plays from ``[*seed, i]``.
      version: the weights version of ``net``.
    """

    def __init__(self, game_name: str, game_options: dict, net, network_spec: dict, config,
                 seed, version: int = 0):
        settings = config.ray
        self.owns_ray = connect(settings.address)
        self.moves_per_call = settings.moves_per_call
        self.max_weight_lag = settings.max_weight_lag
        self.max_restarts = settings.max_restarts
        self.version = version
        self.weights = ray.put(cpu_weights(net.state_dict()))
        # Ray re-runs a restarted actor's constructor with its first arguments: their object
        # must outlive every later version, or a restart would fail.
        self.first_weights = self.weights
        self.allowed = 0
        self.received = 0
        self.pending: list[Trajectory] = []  # results collected while publish waited
        self.lags: list[int] = []  # weight lag of each chunk since the last metrics()
        self.start = time.monotonic()
        # The object store's figure comes from a gRPC call that can take a while and would
        # swallow a Ctrl-C (gRPC turns it into a cancelled call): a daemon thread asks.
        self.store_bytes: int | None = None
        self._stop = threading.Event()
        threading.Thread(target=self._watch_store, daemon=True, name="object-store").start()
        # Actors search on the CPU whatever the learner's device (CPU-only nodes included).
        actor_config = dataclasses.replace(
            config, run=dataclasses.replace(config.run, device="cpu"))
        threads = max(1, round(settings.actor_cpus))
        remote = ray.remote(num_cpus=settings.actor_cpus, max_restarts=settings.max_restarts,
                            max_task_retries=0)(SelfPlayActor)
        seed = list(np.atleast_1d(seed).astype(int).tolist())
        self.actors = [
            _ActorState(remote.remote(game_name, game_options, actor_config, network_spec,
                                      self.weights, version, [*seed, i], threads),
                        call_version=version)
            for i in range(settings.actors)]

    # --- the source face -----------------------------------------------------------------------

    @property
    def resign_stats(self) -> ResignStats:
        """All actors' resignation checks together (each actor counts its own since its start)."""
        return ResignStats.total(a.resign_stats for a in self.actors)

    def allow(self, positions: int) -> None:
        self.allowed = int(positions)
        self._submit_idle()

    def collect(self) -> list[Trajectory]:
        """Finished games from the calls that have returned (waiting up to 50 ms for one)."""
        finished, self.pending = self.pending, []
        calls = [a.call for a in self.actors if a.call is not None]
        if calls:
            ready, _ = ray.wait(calls, num_returns=1, timeout=0.0 if finished else 0.05)
            if ready:  # and whatever else is ready by now
                ready, _ = ray.wait(calls, num_returns=len(calls), timeout=0)
            finished.extend(self._receive(ready))
        self._submit_idle()
        return finished

    def publish(self, weights: dict, version: int) -> None:
        """One immutable object for ``version``; the next calls carry it. Waits for the calls
        whose weights are more than ``max_weight_lag`` versions behind."""
        self.weights = ray.put(cpu_weights(weights))
        self.version = version
        while True:
            stale = [a.call for a in self.actors
                     if a.call is not None and version - a.call_version > self.max_weight_lag]
            if not stale:
                break
            ready, _ = ray.wait(stale, num_returns=1)
            self.pending.extend(self._receive(ready))
        self._submit_idle()

    def metrics(self) -> dict[str, float]:
        """Positions/s per actor and in total, weight lag, restarts, object-store bytes."""
        seconds = max(time.monotonic() - self.start, 1e-9)
        out: dict[str, float] = {
            "ray/positions_per_s": self.received / seconds,
            "ray/actor_restarts": float(sum(a.restarts for a in self.actors)),
        }
        for i, actor in enumerate(self.actors):
            out[f"ray/actor{i}_positions_per_s"] = actor.positions / max(actor.seconds, 1e-9)
        if self.lags:
            out["ray/weight_lag_mean"] = float(np.mean(self.lags))
            out["ray/weight_lag_max"] = float(max(self.lags))
            self.lags = []
        out.update(merge_cache_metrics([a.metrics for a in self.actors]))
        if self.store_bytes is not None:
            out["ray/object_store_bytes"] = float(self.store_bytes)
        return out

    def close(self) -> None:
        self._stop.set()
        for actor in self.actors:
            ray.kill(actor.handle, no_restart=True)
        self.actors = []
        self.weights = self.first_weights = None
        if self.owns_ray:
            ray.shutdown()

    # --- helpers -------------------------------------------------------------------------------

    def _watch_store(self) -> None:
        while not self._stop.is_set():
            used = object_store_bytes()
            if used is not None:
                self.store_bytes = used
            self._stop.wait(STORE_POLL_SECONDS)

    def _submit_idle(self) -> None:
        now = time.monotonic()
        for actor in self.actors:
            if actor.down and now < actor.retry_at:
                continue  # restarting: calls would fail at once
            if actor.call is None and self.received < self.allowed:
                actor.call = actor.handle.play.remote(self.version, [self.weights],
                                                      self.moves_per_call)
                actor.call_version = self.version

    def _receive(self, ready) -> list[Trajectory]:
        finished: list[Trajectory] = []
        by_call = {a.call: a for a in self.actors if a.call is not None}
        for ref in ready:
            actor = by_call[ref]
            actor.call = None
            try:
                result = ray.get(ref)
            except ray.exceptions.RayActorError as error:
                # The actor died mid-call: its games die with it (none was finished, or it
                # would have been returned). Ray restarts it; calls fail at once until it is
                # back (counted once), and the first that runs carries the newest weights.
                if not actor.down:
                    actor.down = True
                    actor.restarts += 1
                if 0 <= self.max_restarts < actor.restarts or isinstance(
                        error, ray.exceptions.ActorDiedError) and self.max_restarts == 0:
                    raise RuntimeError(f"a self-play actor died {actor.restarts} times, past "
                                       f"ray.max_restarts = {self.max_restarts}: {error}") from None
                actor.retry_at = time.monotonic() + RETRY_SECONDS
                continue
            actor.down = False
            chunk = result["trajectories"]
            positions = sum(len(t) for t in chunk)
            actor.positions += positions
            actor.seconds += result["seconds"]
            self.received += positions
            if chunk:
                self.lags.append(self.version - result["version"])
            actor.resign_stats = ResignStats(result["would_resign"], result["false_positives"])
            actor.metrics = result["metrics"]
            finished.extend(chunk)
        return finished


RETRY_SECONDS = 0.2  # between calls to an actor that Ray is restarting
STORE_POLL_SECONDS = 5.0  # between two readings of the object store's bytes in use


def object_store_bytes() -> int | None:
    """Bytes in use in the cluster's object stores (Ray's own ``ray memory`` figure), or None
    where this Ray does not say (the call is a private API)."""
    try:
        from ray._private.internal_api import get_memory_info_reply, get_state_from_address

        state = get_state_from_address(ray.get_runtime_context().gcs_address)
        reply = get_memory_info_reply(state, timeout_seconds=5.0)
        return int(reply.store_stats.object_store_bytes_used)
    except Exception:  # noqa: BLE001 - a metric, never a reason to stop training
        return None
