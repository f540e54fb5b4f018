"""Leaf evaluators for known-rules search: rollouts (pure MCTS), and rollout mixing with a
network evaluator (AlphaGo's V = (1 - lambda) v + lambda z).

A network evaluator is anything with the ``engine.types.Evaluator`` protocol (the networks
package provides one); the engine never imports networks.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .types import Evaluator

RolloutPolicy = Callable[[np.ndarray, np.ndarray, np.random.Generator], np.ndarray]
"""(legal_mask [K, A], observations [K, *shape], rng) -> actions [K]."""


class RolloutEvaluator:
    """Uniform priors and the outcome of random playouts to the end of the game (pure MCTS).

    Args:
      num_actions: A.
      num_rollouts: playouts per leaf, averaged.
      policy: a rollout policy; None plays uniformly random moves inside the game's compiled
        pool (fast). Any other policy is called once per move for all K playouts at once.
      game: needed with a custom policy (a scratch pool is made from it).
    """

    def __init__(self, num_actions: int, *, num_rollouts: int = 1,
                 policy: RolloutPolicy | None = None, game=None):
        if num_rollouts < 1:
            raise ValueError(f"num_rollouts must be >= 1, got {num_rollouts}")
        if policy is not None and game is None:
            raise ValueError("a custom rollout policy needs the game (RolloutEvaluator(game=...))")
        self.num_actions = num_actions
        self.num_rollouts = num_rollouts
        self.policy = policy
        self.game = game

    def evaluate(self, pool, slots, rng):
        logits = np.zeros((len(slots), self.num_actions), np.float32)
        total = np.zeros(len(slots))
        for _ in range(self.num_rollouts):
            if self.policy is None:
                total += pool.rollout(slots, rng)
            else:
                total += self._policy_rollout(pool, slots, rng)
        return logits, total / self.num_rollouts

    def _policy_rollout(self, pool, slots, rng):
        k = len(slots)
        scratch = self.game.new_pool(k)
        here = np.arange(k, dtype=np.int64)
        for i, slot in enumerate(slots.tolist()):
            scratch.set_state(i, pool.get_state(slot))
        start_player = scratch.current_player(here)
        single = self.game.num_players == 1
        value = np.zeros(k)
        discount = np.ones(k)
        live = start_player >= 0
        while live.any():
            idx = here[live]
            movers = scratch.current_player(idx)
            actions = np.asarray(self.policy(scratch.legal_mask(idx), scratch.observations(idx),
                                             rng), np.int64)
            reward, terminal = scratch.apply(idx, actions)
            if single:
                value[idx] += discount[idx] * reward
                discount[idx] *= self.game.discount
            else:
                # reward is the final return of the mover when the move ended the game
                sign = np.where(movers == start_player[idx], 1.0, -1.0)
                value[idx[terminal]] = (sign * reward)[terminal]
            live[idx[terminal]] = False
        return value


class MixedEvaluator:
    """Network priors; leaf value (1 - mix) * v + mix * z with z the rollout outcome.

    ``mix = 0`` is the pure network value (no rollouts are played); ``mix = 1`` pure rollouts
    (the network still gives the priors).
    """

    def __init__(self, network: Evaluator, rollouts: Evaluator, mix: float):
        if not 0.0 <= mix <= 1.0:
            raise ValueError(f"rollout mix lambda must be in [0, 1], got {mix}")
        self.network = network
        self.rollouts = rollouts
        self.mix = mix

    def evaluate(self, pool, slots, rng):
        logits, value = self.network.evaluate(pool, slots, rng)
        if self.mix == 0.0:
            return logits, value
        _, z = self.rollouts.evaluate(pool, slots, rng)
        return logits, (1.0 - self.mix) * np.asarray(value, np.float64) + self.mix * z
