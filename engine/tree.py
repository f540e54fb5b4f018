"""The batched search tree: a struct of preallocated arrays with an explicit batch dimension.

Node 0 of each row is its root; a node's index is the order in which it was created, so a parent
always has a smaller index than its children. Edge statistics live on the parent
(``children_*``, shape [B, N, A]); the value of an edge is
``Q(s, a) = children_reward[s, a] + children_discount[s, a] * node_value[child]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

UNEXPANDED = -1
"""children_index of an edge whose child has not been created."""


@dataclass
class Tree:
    """B search trees of capacity N nodes over A actions. Filled in place by search."""

    node_visits: np.ndarray  # [B, N] int32, 1 after expansion + one per simulation through it
    node_value: np.ndarray  # [B, N] float64, mean backed-up value (exact if proven), mover's view
    raw_value: np.ndarray  # [B, N] float64, the evaluator's value at expansion
    node_terminal: np.ndarray  # [B, N] bool, game over at this node (value 0, never expanded)
    node_proven: np.ndarray  # [B, N] bool, MCTS-Solver: node_value is the node's exact value
    parents: np.ndarray  # [B, N] int32, -1 at the root
    action_from_parent: np.ndarray  # [B, N] int32, -1 at the root
    children_index: np.ndarray  # [B, N, A] int32, UNEXPANDED where no child yet
    children_prior: np.ndarray  # [B, N, A] float64, prior probabilities (0 where illegal)
    children_reward: np.ndarray  # [B, N, A] float64, reward of the edge for the player acting
    children_discount: np.ndarray  # [B, N, A] float64, -1/+1 (two-player), gamma, 0 into a terminal
    legal: np.ndarray  # [B, N, A] bool, True = legal
    num_nodes: np.ndarray  # [B] int32, nodes in use per row (0 = empty row, root not evaluated)
    q_min_max: np.ndarray  # [B, 2] float64, min and max of Q seen in each tree (MuZero's MinMaxStats)

    @property
    def batch_size(self) -> int:
        return self.node_visits.shape[0]

    @property
    def capacity(self) -> int:
        return self.node_visits.shape[1]

    @property
    def num_actions(self) -> int:
        return self.children_index.shape[2]

    @staticmethod
    def empty(batch_size: int, capacity: int, num_actions: int) -> "Tree":
        b, n, a = batch_size, capacity, num_actions
        tree = Tree(
            node_visits=np.zeros((b, n), np.int32),
            node_value=np.zeros((b, n)),
            raw_value=np.zeros((b, n)),
            node_terminal=np.zeros((b, n), bool),
            node_proven=np.zeros((b, n), bool),
            parents=np.full((b, n), -1, np.int32),
            action_from_parent=np.full((b, n), -1, np.int32),
            children_index=np.full((b, n, a), UNEXPANDED, np.int32),
            children_prior=np.zeros((b, n, a)),
            children_reward=np.zeros((b, n, a)),
            children_discount=np.zeros((b, n, a)),
            legal=np.zeros((b, n, a), bool),
            num_nodes=np.zeros(b, np.int32),
            q_min_max=np.empty((b, 2)),
        )
        tree.q_min_max[:, 0] = np.inf
        tree.q_min_max[:, 1] = -np.inf
        return tree

    def arrays(self) -> tuple:
        """The tree's arrays as the kernels take them: a plain tuple in the order of this
        class's fields, which ``engine.kernels.TreeArrays`` names (the arrays, not copies)."""
        return (self.node_visits, self.node_value, self.raw_value, self.node_terminal,
                self.node_proven, self.parents, self.action_from_parent, self.children_index,
                self.children_prior, self.children_reward, self.children_discount, self.legal,
                self.num_nodes, self.q_min_max)

    def child_visits(self, node: int = 0) -> np.ndarray:
        """[B, A] int64: visit counts of the edges of ``node`` in every row."""
        index = self.children_index[:, node, :]
        visits = np.take_along_axis(self.node_visits, np.maximum(index, 0), axis=1)
        return np.where(index >= 0, visits, 0).astype(np.int64)

    def child_q(self, node: int = 0) -> np.ndarray:
        """[B, A] float64: Q of the edges of ``node`` (NaN where the child was never visited)."""
        index = self.children_index[:, node, :]
        value = np.take_along_axis(self.node_value, np.maximum(index, 0), axis=1)
        q = self.children_reward[:, node, :] + self.children_discount[:, node, :] * value
        return np.where(index >= 0, q, np.nan)

    def reset_rows(self, rows: np.ndarray) -> None:
        """Empties ``rows`` so that the next search evaluates their roots afresh."""
        self.node_visits[rows] = 0
        self.node_value[rows] = 0.0
        self.raw_value[rows] = 0.0
        self.node_terminal[rows] = False
        self.node_proven[rows] = False
        self.parents[rows] = -1
        self.action_from_parent[rows] = -1
        self.children_index[rows] = UNEXPANDED
        self.children_prior[rows] = 0.0
        self.children_reward[rows] = 0.0
        self.children_discount[rows] = 0.0
        self.legal[rows] = False
        self.num_nodes[rows] = 0
        self.q_min_max[rows, 0] = np.inf
        self.q_min_max[rows, 1] = -np.inf


def keep_subtree(tree: Tree, actions: np.ndarray, model, *, max_kept_nodes: int) -> Tree:
    """The subtrees under the roots' children ``actions`` [B], re-rooted, for the next search.

    Rows whose child was never expanded, or whose subtree holds more than ``max_kept_nodes``
    nodes, come back empty (their root is evaluated afresh). The model is told to move its
    embeddings the same way (``model.reindex``). Works in place and returns ``tree``.
    """
    actions = np.asarray(actions, np.int64)
    old_nodes, new_nodes, rows, kept = _subtree_mapping(
        tree.children_index, tree.num_nodes, actions, max_kept_nodes)
    # Move the model's embeddings first: the tree's gather below does not need the model.
    model.reindex(rows, old_nodes, new_nodes)
    _gather_subtree(tree.node_visits, tree.node_value, tree.raw_value, tree.node_terminal,
                    tree.node_proven, tree.parents, tree.action_from_parent, tree.children_index,
                    tree.children_prior, tree.children_reward, tree.children_discount,
                    tree.legal, tree.num_nodes, rows, old_nodes, new_nodes, kept)
    tree.reset_rows(np.flatnonzero(kept == 0))
    # Q bounds stay valid (the kept Qs are a subset of those seen), which keeps normalisation
    # stable across moves.
    return tree


@numba.njit(cache=True)
def _subtree_mapping(children_index, num_nodes, actions, max_kept):
    batch, capacity, num_actions = children_index.shape
    old_out = np.empty(batch * capacity, np.int64)
    new_out = np.empty(batch * capacity, np.int64)
    row_out = np.empty(batch * capacity, np.int64)
    kept = np.zeros(batch, np.int64)
    count = 0
    mark = np.zeros(capacity, np.bool_)
    for b in range(batch):
        if num_nodes[b] == 0:
            continue
        child = children_index[b, 0, actions[b]]
        if child < 0:
            continue
        mark[:] = False
        mark[child] = True
        size = 1
        # Children have larger indices than their parents, so one ascending pass marks the
        # whole subtree.
        for n in range(child, num_nodes[b]):
            if mark[n]:
                for a in range(num_actions):
                    c = children_index[b, n, a]
                    if c >= 0:
                        mark[c] = True
                        size += 1
        if size > max_kept:
            continue
        new = 0
        for n in range(child, num_nodes[b]):
            if mark[n]:
                old_out[count] = n
                new_out[count] = new
                row_out[count] = b
                count += 1
                new += 1
        kept[b] = new
    return old_out[:count], new_out[:count], row_out[:count], kept


@numba.njit(cache=True)
def _gather_subtree(node_visits, node_value, raw_value, node_terminal, node_proven, parents,
                    action_from_parent, children_index, children_prior, children_reward,
                    children_discount, legal, num_nodes, rows, old_nodes, new_nodes, kept):
    batch, capacity, num_actions = children_index.shape
    remap = np.full(capacity, -1, np.int64)
    start = 0
    while start < len(rows):
        b = rows[start]
        end = start
        while end < len(rows) and rows[end] == b:
            end += 1
        remap[:] = -1
        for k in range(start, end):
            remap[old_nodes[k]] = new_nodes[k]
        # Ascending order with new <= old makes the in-place gather safe.
        for k in range(start, end):
            o = old_nodes[k]
            n = new_nodes[k]
            node_visits[b, n] = node_visits[b, o]
            node_value[b, n] = node_value[b, o]
            raw_value[b, n] = raw_value[b, o]
            node_terminal[b, n] = node_terminal[b, o]
            node_proven[b, n] = node_proven[b, o]
            if n == 0:
                parents[b, n] = -1
                action_from_parent[b, n] = -1
            else:
                parents[b, n] = remap[parents[b, o]]
                action_from_parent[b, n] = action_from_parent[b, o]
            for a in range(num_actions):
                c = children_index[b, o, a]
                children_index[b, n, a] = remap[c] if c >= 0 else -1
                children_prior[b, n, a] = children_prior[b, o, a]
                children_reward[b, n, a] = children_reward[b, o, a]
                children_discount[b, n, a] = children_discount[b, o, a]
                legal[b, n, a] = legal[b, o, a]
        size = kept[b]
        for n in range(size, capacity):
            node_visits[b, n] = 0
            node_value[b, n] = 0.0
            raw_value[b, n] = 0.0
            node_terminal[b, n] = False
            node_proven[b, n] = False
            parents[b, n] = -1
            action_from_parent[b, n] = -1
            for a in range(num_actions):
                children_index[b, n, a] = -1
                children_prior[b, n, a] = 0.0
                children_reward[b, n, a] = 0.0
                children_discount[b, n, a] = 0.0
                legal[b, n, a] = False
        num_nodes[b] = size
        start = end
