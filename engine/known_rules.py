"""Known-rules search: the game's batched state pool as the search's step function (AlphaZero).

Every tree node owns one pool slot (slot = row * node_capacity + node), so stepping an edge is a
copy of the parent's slot into the child's and one batched apply; the game states never leave
the pool's arrays.
"""

from __future__ import annotations

import numpy as np

from .types import Evaluator, RootOutput, StepOutput

TERMINAL = -4  # the games' terminal-player sentinel (games.base.TERMINAL), by protocol


class KnownRulesModel:
    """A SearchModel over ``batch_size`` games with real rules and a leaf evaluator.

    Args:
      game: any object with the Game protocol (``num_actions``, ``num_players``, ``discount``,
        ``new_pool``).
      batch_size: B, the number of roots searched at once.
      node_capacity: nodes per tree (simulations + 1, more to keep subtrees between moves).
      evaluator: priors and values of leaves (engine.evaluators).
      rng: randomness of the evaluator (rollouts).
    """

    def __init__(self, game, batch_size: int, node_capacity: int, evaluator: Evaluator,
                 rng: np.random.Generator):
        if game.num_players > 2:
            raise ValueError(f"known-rules search supports 1 or 2 players; {game.name} has "
                             f"{game.num_players}")
        self.game = game
        self.batch_size = batch_size
        self.num_actions = game.num_actions
        self.node_capacity = node_capacity
        self.values_bounded = game.num_players == 2
        # A two-player game's terminals are the rules' own (MCTS-Solver proves on them); a
        # single-agent episode can end at a time limit (truncated: its value is not 0) and an
        # environment may be stochastic, so no proof is drawn there.
        self.exact_terminals = game.num_players == 2
        self.evaluator = evaluator
        self.rng = rng
        self.pool = game.new_pool(batch_size * node_capacity)

    def slots(self, rows: np.ndarray, nodes: np.ndarray | int = 0) -> np.ndarray:
        return np.asarray(rows, np.int64) * self.node_capacity + np.asarray(nodes, np.int64)

    def set_root(self, row: int, state) -> None:
        """Makes ``state`` the root of row ``row`` (a copy is kept)."""
        self.pool.set_state(int(row) * self.node_capacity, state)

    def root_state(self, row: int):
        return self.pool.get_state(int(row) * self.node_capacity)

    def root(self, rows: np.ndarray) -> RootOutput:
        slots = self.slots(rows)
        legal = self.pool.legal_mask(slots)
        logits = np.zeros((len(slots), self.num_actions), np.float32)
        value = np.zeros(len(slots))
        live = legal.any(axis=1)
        if live.any():
            logits[live], value[live] = self.evaluator.evaluate(self.pool, slots[live], self.rng)
        return RootOutput(prior_logits=logits, value=value, legal_mask=legal)

    def step(self, rows, nodes, actions, children) -> StepOutput:
        src = self.slots(rows, nodes)
        dst = self.slots(rows, children)
        mover = self.pool.current_player(src)
        self.pool.copy(src, dst)
        reward, terminal = self.pool.apply(dst, np.asarray(actions, np.int64))
        legal = self.pool.legal_mask(dst)
        if self.game.num_players == 2:
            same = self.pool.current_player(dst) == mover
            discount = np.where(same, 1.0, -1.0)
        else:
            discount = np.full(len(dst), float(self.game.discount))
        discount[terminal] = 0.0
        logits = np.zeros((len(dst), self.num_actions), np.float32)
        value = np.zeros(len(dst))
        live = ~terminal
        if live.any():
            logits[live], value[live] = self.evaluator.evaluate(self.pool, dst[live], self.rng)
        return StepOutput(reward=reward, discount=discount, prior_logits=logits, value=value,
                          legal_mask=legal, terminal=terminal)

    def reindex(self, rows, old_nodes, new_nodes) -> None:
        moved = old_nodes != new_nodes
        if moved.any():
            self.pool.copy(self.slots(rows[moved], old_nodes[moved]),
                           self.slots(rows[moved], new_nodes[moved]))
