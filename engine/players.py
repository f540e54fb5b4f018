"""Bots: something that picks a move for a state. Used by the arena, play and tests."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .evaluators import RolloutEvaluator
from .known_rules import KnownRulesModel
from .search import SearchOutput, search
from .types import Evaluator


@runtime_checkable
class Bot(Protocol):
    def step(self, state) -> int:
        """The action to play in ``state`` (not modified)."""

    def step_with_policy(self, state) -> tuple[int, np.ndarray]:
        """The action and the policy [A] it came from."""


class RandomBot:
    """Plays a uniformly random legal move."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def step_with_policy(self, state) -> tuple[int, np.ndarray]:
        legal = state.legal_actions_mask()
        policy = legal / legal.sum()
        return int(self.rng.choice(len(legal), p=policy)), policy

    def step(self, state) -> int:
        return self.step_with_policy(state)[0]


def search_states(game, states, evaluator: Evaluator | None = None, *, num_simulations: int,
                  rng: np.random.Generator, **search_kwargs) -> SearchOutput:
    """Searches a list of B positions of ``game`` at once with its known rules.

    ``evaluator`` defaults to random rollouts (pure MCTS). Keyword arguments go to
    ``engine.search`` (for analysis pass ``dirichlet_fraction=0``).
    """
    if evaluator is None:
        evaluator = RolloutEvaluator(game.num_actions)
    model = KnownRulesModel(game, len(states), num_simulations + 1, evaluator, rng)
    for row, state in enumerate(states):
        model.set_root(row, state)
    return search(model, num_simulations=num_simulations, rng=rng, **search_kwargs)


class MCTSBot:
    """Known-rules MCTS: pure MCTS with rollouts by default, or any evaluator (a network).

    Plays the most visited move (temperature 0) without root noise unless told otherwise.
    """

    def __init__(self, game, num_simulations: int, rng: np.random.Generator,
                 evaluator: Evaluator | None = None, **search_kwargs):
        self.game = game
        self.num_simulations = num_simulations
        self.rng = rng
        self.evaluator = evaluator or RolloutEvaluator(game.num_actions)
        self.search_kwargs = {"dirichlet_fraction": 0.0, "temperature": 0.0, **search_kwargs}
        self.last_output: SearchOutput | None = None

    def step_with_policy(self, state) -> tuple[int, np.ndarray]:
        out = search_states(self.game, [state], self.evaluator,
                            num_simulations=self.num_simulations, rng=self.rng,
                            **self.search_kwargs)
        self.last_output = out
        return int(out.action[0]), out.policy[0]

    def step(self, state) -> int:
        return self.step_with_policy(state)[0]
