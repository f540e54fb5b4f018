"""Searches for the web page: one position at a time in a worker thread, watched while it runs.

A search here is ``zeroplay analyze``'s: the searcher comes from ``selfplay.arena.players`` and the
result from ``selfplay.commands.analyze.analyze_lines``, so a fixed-simulation request answers exactly what
``zeroplay analyze`` prints for the same position, seed and simulations. What this module adds:

- the search fills a tree made here (handed to ``engine.puct_search`` or ``engine.gumbel_search``
  through the searcher's search keywords, the same empty tree the search would make), so that another thread can read the
  root's visits, value and principal variation while it grows;
- a stop: the searcher's leaf evaluator (known rules) or its network's modules (a learned model)
  check an event at every simulation step and end the search with :class:`SearchStopped`.
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass

import numpy as np

from engine.tree import Tree
from selfplay.commands.analyze import analyze_lines

PV_PLIES = 12  # moves of the principal variation shown


class SearchStopped(Exception):
    """The page asked the running search to stop (or moved on to another request)."""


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


class _StopCheckEvaluator:
    """A known-rules leaf evaluator that ends the search once ``stop`` is set."""

    def __init__(self, inner, stop: threading.Event):
        self.inner = inner
        self.stop = stop

    def evaluate(self, pool, slots, rng):
        if self.stop.is_set():
            raise SearchStopped
        return self.inner.evaluate(pool, slots, rng)


def _stop_hooks(net, stop: threading.Event) -> list:
    """Forward pre-hooks that end a learned model's search once ``stop`` is set."""

    def check(module, args):
        if stop.is_set():
            raise SearchStopped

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
      lock: held while searching (a searcher's evaluator and its cache serve one search at a
        time).
    """

    def __init__(self, game, searcher, moves: list[int], num_simulations: int, seed: int,
                 lock: threading.Lock):
        self.game = game
        self.moves = list(moves)
        self.num_simulations = num_simulations
        self.seed = seed
        self.lock = lock
        self.stop_event = threading.Event()
        self.tree = Tree.empty(1, num_simulations + 1, game.num_actions)
        self.searcher = copy.copy(searcher)
        self.searcher.num_simulations = num_simulations
        self.searcher.search_kwargs = {**searcher.search_kwargs, "tree": self.tree}
        if hasattr(searcher, "evaluator"):
            self.searcher.evaluator = _StopCheckEvaluator(searcher.evaluator, self.stop_event)
        self.started: float | None = None
        self.finished: float | None = None

    def stop(self) -> None:
        self.stop_event.set()

    def run(self) -> dict | None:
        """The analysis ``zeroplay analyze`` prints for this position (a dict), or None when
        stopped first."""
        while not self.lock.acquire(timeout=0.05):
            if self.stop_event.is_set():
                return None
        hooks = []
        try:
            net = getattr(self.searcher, "net", None)
            if not hasattr(self.searcher, "evaluator") and net is not None:
                hooks = _stop_hooks(net, self.stop_event)
            evaluator = getattr(self.searcher, "evaluator", None)
            # A fresh evaluation cache, as in a fresh `zeroplay analyze`: the same evaluations
            # in the same batches, so the same seed gives the same visits.
            clear = getattr(getattr(evaluator, "inner", None), "clear", None)
            if clear is not None:
                clear()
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
            self.lock.release()

    def snapshot(self) -> Snapshot | None:
        """The search so far; None before it has started."""
        if self.started is None:
            return None
        visits, value, pv, simulations = read_root(self.tree)
        if self.game.num_players == 2:
            value = float(np.clip(value, -1.0, 1.0))
        end = self.finished if self.finished is not None else time.monotonic()
        return Snapshot(visits, value, pv, simulations, end - self.started)
