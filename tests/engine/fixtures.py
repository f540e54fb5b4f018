"""Hand-built worlds for search tests: an explicit game tree behind the SearchModel protocol."""

from __future__ import annotations

import numpy as np

from engine import RootOutput, StepOutput


class ExplicitTreeModel:
    """A SearchModel over a game tree written out by hand, the same tree in every row.

    ``nodes[name] = {"value": v, "logits": [...], "legal": [...], "edges": {a: (child, reward,
    discount)}}``; a node without edges is terminal. The root is "root".
    """

    def __init__(self, nodes: dict, num_actions: int, batch_size: int = 1,
                 values_bounded: bool = True, capacity: int = 64):
        self.nodes = nodes
        self.num_actions = num_actions
        self.batch_size = batch_size
        self.values_bounded = values_bounded
        self.where = np.full((batch_size, capacity), None, dtype=object)
        self.where[:, 0] = "root"
        self.steps = 0

    def _out(self, name):
        node = self.nodes[name]
        legal = np.array(node.get("legal", [a in node.get("edges", {})
                                            for a in range(self.num_actions)]), bool)
        logits = np.array(node.get("logits", [0.0] * self.num_actions), np.float32)
        return logits, float(node.get("value", 0.0)), legal, not node.get("edges")

    def root(self, rows):
        outs = [self._out(self.where[r, 0]) for r in rows]
        return RootOutput(prior_logits=np.stack([o[0] for o in outs]),
                          value=np.array([o[1] for o in outs]),
                          legal_mask=np.stack([o[2] for o in outs]))

    def step(self, rows, nodes, actions, children):
        self.steps += len(rows)
        rewards, discounts, logits, values, legals, terminals = [], [], [], [], [], []
        for r, n, a, c in zip(rows, nodes, actions, children):
            child, reward, discount = self.nodes[self.where[r, n]]["edges"][int(a)]
            self.where[r, c] = child
            lg, v, legal, terminal = self._out(child)
            rewards.append(reward)
            discounts.append(0.0 if terminal else discount)
            logits.append(lg)
            values.append(0.0 if terminal else v)
            legals.append(legal)
            terminals.append(terminal)
        return StepOutput(reward=np.array(rewards), discount=np.array(discounts),
                          prior_logits=np.stack(logits), value=np.array(values),
                          legal_mask=np.stack(legals), terminal=np.array(terminals))

    def reindex(self, rows, old_nodes, new_nodes):
        for r, o, n in zip(rows, old_nodes, new_nodes):
            self.where[r, n] = self.where[r, o]


def bandit(reward_0=1.0, reward_1=0.0):
    """One decision, two arms, each ending the episode with its reward (single agent)."""
    return {
        "root": {"value": 0.0, "edges": {0: ("arm0", reward_0, 1.0), 1: ("arm1", reward_1, 1.0)}},
        "arm0": {},
        "arm1": {},
    }


def three_move_game():
    """Two players. Player 0 moves L (0) or R (1); after L, player 1 moves l (0) or r (1);
    after R the game ends in a draw. Outcomes for player 0: L,l = +1; L,r = -1; R = 0.
    Minimax: R, value 0 for player 0. Rewards are for the player who moved."""
    return {
        "root": {"value": 0.0, "edges": {0: ("L", 0.0, -1.0), 1: ("R", 0.0, -1.0)}},
        "L": {"value": 0.0, "edges": {0: ("Ll", -1.0, -1.0), 1: ("Lr", 1.0, -1.0)}},
        "R": {},
        "Ll": {},
        "Lr": {},
    }


class LinearModel:
    """A learned-model stand-in with unbounded values: a latent [D] per node, one tanh layer per
    step, no terminals, all actions legal; seeded, numpy only (``bench/mcts.py`` times the
    search with it)."""

    values_bounded = False

    def __init__(self, batch_size: int = 3, num_actions: int = 5, capacity: int = 64,
                 dim: int = 8, seed: int = 0, *, scale: float = 0.5, discount: float = 0.9,
                 dtype=np.float64):
        rng = np.random.default_rng(seed)
        self.batch_size = batch_size
        self.num_actions = num_actions
        self.discount = discount
        self.w = rng.normal(0, scale, (dim, dim)).astype(dtype)
        self.embed = rng.normal(0, scale, (num_actions, dim)).astype(dtype)
        self.w_policy = rng.normal(0, scale, (dim, num_actions)).astype(dtype)
        self.w_value = rng.normal(0, scale, dim).astype(dtype)
        self.w_reward = rng.normal(0, scale, dim).astype(dtype)
        self.latent = np.zeros((batch_size, capacity, dim), dtype)  # [B, N, D]
        self.latent[:, 0] = rng.normal(0, 1, (batch_size, dim))

    def root(self, rows):
        h = self.latent[rows, 0]
        return RootOutput(prior_logits=h @ self.w_policy, value=np.tanh(h @ self.w_value),
                          legal_mask=np.ones((len(rows), self.num_actions), bool))

    def step(self, rows, nodes, actions, children):
        h = np.tanh(self.latent[rows, nodes] @ self.w + self.embed[actions])
        self.latent[rows, children] = h
        return StepOutput(reward=h @ self.w_reward, discount=np.full(len(rows), self.discount),
                          prior_logits=h @ self.w_policy, value=np.tanh(h @ self.w_value))

    def reindex(self, rows, old_nodes, new_nodes):
        self.latent[rows, new_nodes] = self.latent[rows, old_nodes]
