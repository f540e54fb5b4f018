"""Which slots a batch draws: uniformly, by priority, or each distinct position equally often.

All three draw with replacement and return, with the slots, each row's chance of being drawn
(for importance weights). Prioritised replay draws proportionally to
``priority ** priority_exponent`` (new positions get the largest priority seen so far, as in
Schaul et al.): a draw costs O(len) (a cumulative sum, cached by the buffer until priorities
change), which is fine at the sizes here; a sum tree would be the next step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfplay.errors import ReplayError
from selfplay.replay.repeats import RepeatIndex

__all__ = ["Batch", "checked_priorities", "cumulative_weights", "draw_by_priority",
           "draw_distinct", "draw_uniform", "draw_with_ends"]


@dataclass(frozen=True, eq=False)
class Batch:
    """``N`` positions drawn from a buffer (row i of every array is the same position)."""

    indices: np.ndarray  # [N] int64, buffer slots, for update_priorities
    observations: np.ndarray  # [N, *observation_shape] float32
    legal_masks: np.ndarray  # [N, A] bool, True = legal
    policies: np.ndarray  # [N, A] float32, policy targets (root visit distribution)
    values: np.ndarray  # [N] float32, value targets, from the player to move's point of view
    players: np.ndarray  # [N] int8, player to move
    game_ids: np.ndarray  # [N] int64, the game each position comes from
    move_indices: np.ndarray  # [N] int32, ply of the position in its game (0 = initial state)
    root_values: np.ndarray  # [N] float32, the search's value of the position, for the player to move
    full_search: np.ndarray  # [N] bool, the policy is a target (a full search; playout cap randomization)
    next_actions: np.ndarray  # [N] int64, the move played after this position's (the opponent's reply in a two-player game); -1 after the last move or where not recorded
    probabilities: np.ndarray  # [N] float64, chance each row had of being drawn (1/len if uniform), for importance weights


def draw_uniform(size: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """[n] slots drawn uniformly from ``[0, size)`` and their [n] probabilities."""
    return rng.integers(0, size, size=n), np.full(n, 1.0 / size)


def draw_with_ends(size: int, ends: np.ndarray, n: int, fraction: float,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """[n] slots: round(``fraction`` n) drawn uniformly from ``ends`` (the slots near a game's
    end, a subset of ``[0, size)``), the rest uniformly from all; with their [n] chances of being
    drawn under that mixture. Uniform alone where ``ends`` is empty."""
    if not len(ends):
        return draw_uniform(size, n, rng)
    m = int(round(fraction * n))
    slots = np.concatenate([rng.choice(ends, m), rng.integers(0, size, size=n - m)])
    near = np.zeros(size, bool)
    near[ends] = True
    chance = (1.0 - fraction) / size + np.where(near[slots], fraction / len(ends), 0.0)
    return slots, chance


def cumulative_weights(priorities: np.ndarray, exponent: float) -> np.ndarray:
    """[len] the cumulative sampling weights of ``priorities`` [len] (held slots)."""
    weights = priorities if exponent == 1.0 else np.power(priorities, exponent)
    cdf = np.cumsum(weights)
    if not cdf[-1] > 0:
        raise ReplayError("cannot sample by priority: every priority is zero")
    return cdf


def draw_by_priority(cdf: np.ndarray, n: int, rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray]:
    """[n] slots drawn with the weights whose cumulative sum is ``cdf`` [len], and their [n]
    probabilities."""
    total = cdf[-1]
    indices = np.searchsorted(cdf, rng.random(n) * total, side="right")
    indices = np.minimum(indices, len(cdf) - 1)
    weights = np.diff(cdf, prepend=0.0)
    return indices, weights[indices] / total


def draw_distinct(size: int, repeats: RepeatIndex, n: int, rng: np.random.Generator
                  ) -> tuple[np.ndarray, np.ndarray]:
    """[n] slots of ``[0, size)`` such that every distinct position held is equally likely, and
    their [n] probabilities: a uniform slot, kept with probability 1 / (its position's copies).
    About len / distinct draws per slot kept."""
    kept: list[np.ndarray] = []
    needed = n
    while needed > 0:
        candidates = rng.integers(0, size, size=2 * needed)
        accepted = candidates[rng.random(len(candidates)) * repeats.copies(candidates) < 1.0]
        kept.append(accepted[:needed])
        needed -= len(kept[-1])
    indices = np.concatenate(kept)
    return indices, 1.0 / (len(repeats) * repeats.copies(indices))


def checked_priorities(indices: np.ndarray, priorities: np.ndarray, size: int
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``indices`` [K] int64 and ``priorities`` [K] float64 for an update of a buffer holding
    ``size`` slots; ValueError where they do not fit."""
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    priorities = np.asarray(priorities, dtype=np.float64).reshape(-1)
    if indices.shape != priorities.shape:
        raise ValueError(f"{len(indices)} indices but {len(priorities)} priorities")
    if np.any((indices < 0) | (indices >= size)):
        raise ValueError(f"indices must lie in [0, {size})")
    if not np.isfinite(priorities).all() or np.any(priorities < 0):
        raise ValueError("priorities must be finite and >= 0")
    return indices, priorities
