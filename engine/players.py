"""Players: something that chooses moves for a batch of positions. One protocol for the arena,
``zeroplay play``, evaluation, benchmarks and tests.

A player decides every position handed to it in one call (one batched search for
:class:`SearchPlayer`), so a match of many games in lockstep costs one call per turn.
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np

from .evaluators import RolloutEvaluator
from .known_rules import KnownRulesModel
from .gumbel import gumbel_search
from .puct import puct_search
from .search import SearchOutput
from .types import Evaluator


class State(Protocol):
    """What players need of a position (``games.base.State`` has it, and more)."""

    def legal_actions_mask(self) -> np.ndarray:
        """[A] bool, True = legal."""


@runtime_checkable
class Player(Protocol):
    """Chooses moves for many positions at once.

    Structural: anything with a ``name`` and this ``choose`` is a player (``games.minimax``'s
    ``MinimaxPlayer`` is one without importing the engine).
    """

    name: str

    def choose(self, states: Sequence[State], rng: np.random.Generator) -> np.ndarray:
        """The move for each of the K non-terminal ``states`` (not modified): [K] int64.

        Randomness comes from ``rng`` only, so the same seed gives the same moves.
        """


class RandomPlayer:
    """Plays a uniformly random legal move."""

    def __init__(self, name: str = "random"):
        self.name = name

    def choose(self, states: Sequence[State], rng: np.random.Generator) -> np.ndarray:
        actions = []
        for state in states:
            legal = np.flatnonzero(state.legal_actions_mask())
            actions.append(int(legal[rng.integers(len(legal))]))
        return np.asarray(actions, np.int64)


def search_states(game, states, evaluator: Evaluator | None = None, *, num_simulations: int,
                  rng: np.random.Generator, **search_kwargs) -> SearchOutput:
    """Searches a list of B positions of ``game`` at once with its known rules.

    ``evaluator`` defaults to random rollouts (pure MCTS). Keyword arguments go to
    ``engine.puct_search``, or with ``gumbel=True`` among them to ``engine.gumbel_search`` (see
    ``entry_point``); for analysis with PUCT pass ``dirichlet_fraction=0``.
    """
    if evaluator is None:
        evaluator = RolloutEvaluator(game.num_actions)
    model = KnownRulesModel(game, len(states), num_simulations + 1, evaluator, rng)
    for row, state in enumerate(states):
        model.set_root(row, state)
    search, knobs = entry_point(search_kwargs)
    return search(model, num_simulations=num_simulations, rng=rng, **knobs)


def entry_point(search_kwargs: dict) -> tuple[Callable[..., SearchOutput], dict]:
    """The entry point a dict of knobs chooses, and the knobs it takes: ``gumbel_search``
    where ``gumbel`` is true, else ``puct_search``, with ``gumbel`` itself left out. A knob of
    the other entry point stays in, so the call raises TypeError on it."""
    knobs = dict(search_kwargs)
    return (gumbel_search if knobs.pop("gumbel", False) else puct_search), knobs


PLAY_KNOBS = {"dirichlet_fraction": 0.0, "temperature": 0.0}
"""What players search with unless told otherwise: PUCT's knobs for play, not self-play. Gumbel
has neither (no root noise; its move is sequential halving's winner)."""


def play_knobs(search_kwargs: dict) -> dict:
    """A player's knobs as its entry point takes them: under ``gumbel=True`` without PUCT's
    play defaults (``PLAY_KNOBS`` at their default values)."""
    if not search_kwargs.get("gumbel"):
        return search_kwargs
    return {k: v for k, v in search_kwargs.items()
            if k not in PLAY_KNOBS or v != PLAY_KNOBS[k]}


class SearchPlayer:
    """Known-rules search with an evaluator: the most visited move, no root noise.

    Args:
      game: the game the positions belong to (the Game protocol).
      evaluator: leaf evaluation (a network's evaluator); None is pure MCTS with random
        rollouts.
      num_simulations: simulations per search.
      name: the player's name in match results and ratings.
      **search_kwargs: keyword knobs for ``search_states`` (``engine.puct_search``'s, or with
        ``gumbel=True`` ``engine.gumbel_search``'s); the defaults here are PUCT's
        ``dirichlet_fraction=0.0`` and ``temperature=0.0`` (play, not self-play), which a
        Gumbel player leaves out.
    """

    def __init__(self, game, evaluator: Evaluator | None, num_simulations: int,
                 name: str = "search", **search_kwargs):
        self.game = game
        self.evaluator = evaluator if evaluator is not None else RolloutEvaluator(game.num_actions)
        self.num_simulations = num_simulations
        self.name = name
        self.search_kwargs = {**PLAY_KNOBS, **search_kwargs}

    def search(self, states: Sequence[State], rng: np.random.Generator) -> SearchOutput:
        """The whole search over ``states`` (B roots), for analysis: visits, values, policy."""
        return search_states(self.game, states, self.evaluator,
                             num_simulations=self.num_simulations, rng=rng,
                             **play_knobs(self.search_kwargs))

    def choose(self, states: Sequence[State], rng: np.random.Generator) -> np.ndarray:
        if len(states) == 0:  # nothing to search (a batch of zero roots)
            return np.zeros(0, np.int64)
        return self.search(states, rng).action
