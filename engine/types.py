"""Typed records at the engine's boundary, and the protocols it drives.

The search knows the world only through a :class:`SearchModel`: a batched root evaluation and a
batched step function. Embeddings (game states, latent tensors) stay inside the model, which is
handed node indices; nothing is copied per simulation that need not be.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

ILLEGAL_LOGIT = -1e9
"""Logit given to illegal actions: large and finite, so an all-illegal row yields no NaN."""


@dataclass(frozen=True)
class RootOutput:
    """Evaluation of B roots."""

    prior_logits: np.ndarray  # [B, A] float, illegal actions may hold anything (masked by search)
    value: np.ndarray  # [B] float, from the point of view of the player to move at the root
    legal_mask: np.ndarray  # [B, A] bool, True = legal


@dataclass(frozen=True)
class StepOutput:
    """Result of stepping K (row, node, action) edges; everything is per edge, in input order.

    ``reward`` is for the player who acted; ``discount`` multiplies the child's value into the
    parent's point of view: -1 across a turn of a two-player zero-sum game, +1 when the same
    player moves again, the environment's discount for single-agent games, 0 when the child is
    terminal (whose value must then be 0).
    """

    reward: np.ndarray  # [K] float
    discount: np.ndarray  # [K] float
    prior_logits: np.ndarray  # [K, A] float, at the child
    value: np.ndarray  # [K] float, at the child, from the point of view of the player to move there
    legal_mask: np.ndarray | None = None  # [K, A] bool at the child; None = every action legal
    terminal: np.ndarray | None = None  # [K] bool; None = no child is terminal


@runtime_checkable
class SearchModel(Protocol):
    """What search needs from the world: known rules or a learned model.

    Node indices are per row: node 0 of row b is row b's root. The model keeps the embedding of
    node (b, n) itself; ``step`` must store the child's embedding at (rows[k], children[k]).

    Optional: ``exact_terminals`` (bool, False when absent): the terminal flags and rewards that
    ``step`` reports are the game's own, so the search may prove values on them (MCTS-Solver,
    the entry points' ``solver``). Known rules of two-player games set it; a learned model has
    no terminals inside its tree.
    """

    batch_size: int
    num_actions: int
    values_bounded: bool  # True when values and returns lie in [-1, 1] (board games)

    def root(self, rows: np.ndarray) -> RootOutput:
        """Evaluates the roots of ``rows`` [K] int64 (their embeddings are node 0 of each row);
        every field of the output has K rows."""

    def step(self, rows: np.ndarray, nodes: np.ndarray, actions: np.ndarray,
             children: np.ndarray) -> StepOutput:
        """Steps ``actions[k]`` from node ``nodes[k]`` of row ``rows[k]``; stores the result at
        node ``children[k]``. All arrays are [K] int64."""

    def reindex(self, rows: np.ndarray, old_nodes: np.ndarray, new_nodes: np.ndarray) -> None:
        """Moves embeddings within rows: node ``new_nodes[k]`` of row ``rows[k]`` takes what node
        ``old_nodes[k]`` held (used to keep a subtree for the next search). Pairs are ordered so
        that a plain in-order gather is safe (``new_nodes[k] <= old_nodes[k]``)."""


@runtime_checkable
class Evaluator(Protocol):
    """Leaf evaluation for known-rules search: priors and a value per state slot."""

    def evaluate(self, pool, slots: np.ndarray, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Returns ``(prior_logits [K, A], value [K])`` for the states in ``pool`` at ``slots``
        (non-terminal), value from the point of view of the player to move there."""
