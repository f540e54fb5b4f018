"""Searches for the web page: one position at a time in a worker thread, watched while it runs.

A search here is ``zeroplay analyze``'s: the searcher comes from ``selfplay.arena.players`` and the
result from ``selfplay.commands.analyze.analyze_lines``, so a fixed-simulation request answers exactly what
``zeroplay analyze`` prints for the same position, seed and simulations. What this module adds:

- the search fills a tree made here (handed to ``engine.puct_search`` or ``engine.gumbel_search``
  through the searcher's search keywords, the same empty tree the search would make), so that another thread can read the
  root's visits, value and principal variation while it grows;
- a stop: the searcher's leaf evaluator (known rules) or its network's modules (a learned model)
  check an event at every simulation step and end the search with :class:`SearchStopped`;
- turns: at the same point an analysis asks its scheduler ticket whether to give its slot to a
  waiting search (selfplay/serve/scheduling.py);
- its own searcher: every search gets a copy of the loaded searcher with its own evaluation
  cache, so that searches of different pages run side by side over one loaded network (the
  tree and the state pool are made per search already; the network's weights are read only).
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass

import numpy as np

from engine.tree import Tree
from selfplay.commands.analyze import analyze_lines
from selfplay.serve.scheduling import SearchStopped, Ticket

__all__ = ["SearchJob", "SearchStopped", "Snapshot", "read_root"]

PV_PLIES = 12  # moves of the principal variation shown


@dataclass(frozen=True)
class Snapshot:
    """What a running (or finished) search shows: the root's statistics."""

    visits: list  # [A] int, visits of the root's edges
    value: float  # mean backed-up value for the player to move at the root
    pv: list  # principal variation: the most visited move, then the most visited reply, ...
    simulations: int  # simulations done
    seconds: float  # since the search started

    def message(self) -> dict:
        rate = self.simulations / self.seconds if self.seconds > 0 else 0.0
        return {"visits": self.visits, "value": round(self.value, 4), "pv": self.pv,
                "simulations": self.simulations, "sims_per_s": round(rate, 1)}


def read_root(tree: Tree, prior_weight: float = 0.5) -> tuple[list, float, list, int]:
    """Row 0's root edge visits [A], root value, principal variation and simulations, read
    from a tree that another thread may be filling (a torn read is off by a visit at most)."""
    visits = tree.child_visits(0)[0]
    simulations = max(int(tree.node_visits[0, 0]) - 1, 0)
    pv = []
    node = 0
    while len(pv) < PV_PLIES and int(tree.num_nodes[0]) > 0:
        children = tree.children_index[0, node]
        counts = np.where(children >= 0, tree.node_visits[0, np.maximum(children, 0)], 0)
        if counts.max() <= 0:
            break
        # the engine's choice at temperature 0: most visits, ties to the higher prior
        action = int(np.argmax(counts + prior_weight * tree.children_prior[0, node]))
        pv.append(action)
        node = int(children[action])
    return visits.tolist(), float(tree.node_value[0, 0]), pv, simulations


class _SharedForward:
    """A network's ``predict`` (torch or OpenVINO) shared by the searches of several pages, one
    forward pass at a time: OpenVINO's infer request serves one call, and torch's intra-op
    threads would oversubscribe the cores."""

    def __init__(self, inner, lock: threading.Lock):
        self.inner = inner
        self.net = inner.net
        self.num_actions = inner.num_actions
        self.lock = lock

    def predict(self, observations):
        with self.lock:
            return self.inner.predict(observations)


def _own_evaluator(evaluator, forward_lock: threading.Lock):
    """``evaluator`` for one search: a fresh cache (``CachedEvaluator``'s ``entries``) over the
    shared network, as a fresh ``zeroplay analyze`` has; rollouts keep no state and are shared."""
    from networks.evaluator import CachedEvaluator, ObservationEvaluator

    if isinstance(evaluator, CachedEvaluator):
        return CachedEvaluator(_SharedForward(evaluator.inner, forward_lock), evaluator.entries)
    if isinstance(evaluator, ObservationEvaluator):
        return _SharedForward(evaluator, forward_lock)
    return evaluator


class _CheckedEvaluator:
    """A known-rules leaf evaluator that ends the search once ``stop`` is set, and gives the
    ticket its turn check, before every simulation step."""

    def __init__(self, inner, stop: threading.Event, ticket: Ticket | None):
        self.inner = inner
        self.stop = stop
        self.ticket = ticket

    def evaluate(self, pool, slots, rng):
        _check(self.stop, self.ticket)
        return self.inner.evaluate(pool, slots, rng)


def _check(stop: threading.Event, ticket: Ticket | None) -> None:
    if stop.is_set():
        raise SearchStopped
    if ticket is not None:
        ticket.checkpoint()


def _check_hooks(net, stop: threading.Event, ticket: Ticket | None) -> list:
    """Forward pre-hooks that do a learned model's checks (stop, turn). The network is shared
    with other pages' searches, whose forward passes run the same hooks: each search's hooks
    act in its own thread only."""
    owner = threading.get_ident()

    def check(module, args):
        if threading.get_ident() == owner:
            _check(stop, ticket)

    return [module.register_forward_pre_hook(check) for module in net.children()]


class SearchJob:
    """One search of one position, run by :meth:`run` in a worker thread and watched with
    :meth:`snapshot` from another.

    Args:
      game: the game.
      searcher: what ``selfplay.arena.players.make_searcher`` returns (``search(states, rng)``, a
        ``num_simulations`` and ``search_kwargs``); not modified.
      moves: the position, as action ids from the initial state.
      num_simulations: simulations of this search.
      seed: ``zeroplay analyze --seed``.
      forward_lock: taken around each forward pass of the searcher's network, which the
        searches of other pages share (one lock per loaded network).
      urgent: an engine move (a person waits for it), which the scheduler serves first and
        never interrupts; an analysis takes turns.
      scheduler: where the search waits for a slot (selfplay/serve/scheduling.py); None
        searches at once (the server's warm-up).
    """

    def __init__(self, game, searcher, moves: list[int], num_simulations: int, seed: int,
                 forward_lock: threading.Lock, *, urgent: bool = False, scheduler=None):
        self.game = game
        self.moves = list(moves)
        self.num_simulations = num_simulations
        self.seed = seed
        self.stop_event = threading.Event()
        self.ticket = None if scheduler is None else \
            scheduler.ticket(urgent=urgent, stop=self.stop_event)
        self.tree = Tree.empty(1, num_simulations + 1, game.num_actions)
        self.searcher = copy.copy(searcher)
        self.searcher.num_simulations = num_simulations
        self.searcher.search_kwargs = {**searcher.search_kwargs, "tree": self.tree}
        if hasattr(searcher, "evaluator"):
            # A fresh evaluation cache, as in a fresh `zeroplay analyze`: the same evaluations
            # in the same batches, so the same seed gives the same visits.
            self.searcher.evaluator = _CheckedEvaluator(
                _own_evaluator(searcher.evaluator, forward_lock), self.stop_event, self.ticket)
        self.started: float | None = None
        self.finished: float | None = None

    def stop(self) -> None:
        self.stop_event.set()

    def waiting(self) -> bool:
        """Whether the search has had to wait for a slot and has not started yet."""
        return self.started is None and self.ticket is not None and self.ticket.waited.is_set()

    def run(self) -> dict | None:
        """The analysis ``zeroplay analyze`` prints for this position (a dict), or None when
        stopped first."""
        hooks = []
        try:
            if self.ticket is not None:
                self.ticket.acquire()
            net = getattr(self.searcher, "net", None)
            if not hasattr(self.searcher, "evaluator") and net is not None:
                hooks = _check_hooks(net, self.stop_event, self.ticket)
            self.started = time.monotonic()
            rng = np.random.default_rng(self.seed)
            line = " ".join(str(m) for m in self.moves)
            result = next(analyze_lines(self.game, [line], self.searcher, rng=rng))
            return result
        except SearchStopped:
            return None
        finally:
            self.finished = time.monotonic()
            for hook in hooks:
                hook.remove()
            if self.ticket is not None:
                self.ticket.release()

    def snapshot(self) -> Snapshot | None:
        """The search so far; None before it has started."""
        if self.started is None:
            return None
        visits, value, pv, simulations = read_root(self.tree)
        if self.game.num_players == 2:
            value = float(np.clip(value, -1.0, 1.0))
        end = self.finished if self.finished is not None else time.monotonic()
        return Snapshot(visits, value, pv, simulations, end - self.started)
