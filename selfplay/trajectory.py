"""One trajectory record per episode, for every algorithm (docs/architecture.md#the-training-spine).

An actor writes a :class:`Trajectory` when a game ends; the replay buffer keeps it whole, so any
target can be rebuilt from it later: the outcome z (AlphaZero), n-step returns with bootstraps
and K-step unrolls (MuZero), reanalysed policies and values.

Points of view: ``rewards[t]`` is for the player who acted at step t (``players[t]``);
``root_values[t]`` and the value targets are for the player to move at t. In a two-player
zero-sum game a reward counts with the sign of whether the player who received it is the one to
move at t; single-player games have one player, so every sign is +1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ENDS = ("terminated", "truncated", "resigned")
BOOTSTRAPPED_ENDS = ("truncated", "resigned")  # the game goes on past the last step: final_value


@dataclass(frozen=True)
class Trajectory:
    """One finished episode, or a segment of one that goes on (``continues``), step by step (T
    steps: positions where a move was chosen)."""

    observations: np.ndarray  # [T, *observation_shape] float32, for the player to move; for stacked-frame games (game.frame_stack > 1) [T, H, W] uint8, the newest frame only
    legal_masks: np.ndarray  # [T, A] bool, True = legal
    actions: np.ndarray  # [T] int64, the moves played
    rewards: np.ndarray  # [T] float32, reward of step t for the player who acted: the game's own (a resignation adds none: its outcome is final_value)
    discounts: np.ndarray  # [T] float32, discount after step t: the game's, 0 where the step ended the episode by termination (not by truncation or resignation)
    players: np.ndarray  # [T] int64, the player to move
    policies: np.ndarray  # [T, A] float32, search policy targets
    root_values: np.ndarray  # [T] float32, search value for the player to move
    returns: np.ndarray  # [P] float64, final outcome per player (after a resignation too)
    end: str  # how the episode ended: one of ENDS
    final_value: float = 0.0  # value of the state after the last step, for the player who made the last move: the bootstrap of a truncated or resigned episode (a resignation's outcome for the last mover; 0 when terminated)
    full_search: np.ndarray | None = None  # [T] bool, the move had the full search and its policy is a target (playout cap randomization); None = every move
    continues: bool = False  # a segment of an episode that goes on (selfplay.segment_moves): the next segment is the next trajectory of its game; end "truncated", final_value the root value after it, returns those so far

    def __post_init__(self) -> None:
        if self.end not in ENDS:
            raise ValueError(f"end must be one of {', '.join(ENDS)}, got {self.end!r}")
        if self.continues and self.end != "truncated":
            raise ValueError(f"a segment that continues ends 'truncated', got {self.end!r}")

    @property
    def full_search_mask(self) -> np.ndarray:
        """[T] bool: the steps whose policies are training targets."""
        if self.full_search is None:
            return np.ones(len(self.actions), bool)
        return np.asarray(self.full_search, bool)

    @property
    def resigned(self) -> bool:
        return self.end == "resigned"

    @property
    def bootstraps(self) -> bool:
        """Whether the episode goes on past its last step, valued by ``final_value``: a truncated
        one, and a resigned one (the resigner had a move to make; no move won or ended it)."""
        return self.end in BOOTSTRAPPED_ENDS

    @property
    def value_targets(self) -> np.ndarray:
        """[T] float32: the outcome z for the player to move at each position (AlphaZero)."""
        return self.returns[self.players].astype(np.float32)

    def values_to_end(self, discount: float = 1.0) -> np.ndarray:
        """[T] float32: the discounted signed return from each step to the end of the episode,
        plus the discounted ``final_value`` where it bootstraps (truncated, resigned), for the
        player to move there.

        For a two-player board game (discount 1, the outcome as the last step's reward) this is
        ``value_targets``; the replay buffer derives n-step targets from it."""
        t = len(self.actions)
        out = np.zeros(t, np.float64)
        last_player = self.players[-1] if t else 0
        # G_t for the player to move at t; carried backwards in the last mover's point of view.
        running = self.final_value if self.bootstraps else 0.0
        for i in range(t - 1, -1, -1):
            running = self.rewards[i] * _sign(self.players[i], last_player) + discount * running
            out[i] = running * _sign(self.players[i], last_player)
        return out.astype(np.float32)

    def __len__(self) -> int:
        return len(self.actions)


def _sign(player: int, other: int) -> float:
    return 1.0 if player == other else -1.0
