"""K-step windows forward from sampled positions, with n-step value targets.

A game's positions are contiguous in the buffer's ring and later positions are newer, so the
window forward from any held position is always whole: step k of a window starting at slot s
is slot ``(s + k) % capacity`` while it lies inside the game. AlphaZero is the case K = 0,
n = to the end. The functions here read the buffer's column arrays (``ReplayBuffer._columns``,
each ``[capacity, ...]``) and change nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from selfplay.trajectory import BOOTSTRAPPED_ENDS, ENDS

__all__ = ["Windows", "next_actions", "unroll"]

_BOOTSTRAPPED = [ENDS.index(end) for end in BOOTSTRAPPED_ENDS]  # as stored in the ends column


@dataclass(frozen=True, eq=False)
class Windows:
    """K-step unroll windows from N sampled positions (row i starts at ``Batch.indices[i]``).

    Step k of row i is the position k moves after the sampled one; steps past the end of its
    game are absorbing: ``inside`` False, reward 0, value 0, a uniform policy target and a random
    action. Past an open end (truncated, resigned, or a segment of an episode that goes on) only
    the first step is known, its value the end's bootstrap: the game went on unrecorded after
    it, so the steps beyond hold no real targets (``known`` False), only the absorbing zeros,
    which the learner skips under ``muzero.mask_past_open_end``."""

    actions: np.ndarray  # [N, K] int64, the action played at steps 0..K-1
    values: np.ndarray  # [N, K+1] float32, n-step value targets, for the player to move at step k
    rewards: np.ndarray  # [N, K+1] float32, reward of the step into step k (for the player who acted there); 0 at k = 0
    policies: np.ndarray  # [N, K+1, A] float32, policy targets
    inside: np.ndarray  # [N, K+1] bool, step k lies inside the game (not absorbing)
    full_search: np.ndarray  # [N, K+1] bool, step k lies inside and its policy is a target (playout cap randomization)
    known: np.ndarray  # [N, K+1] bool, step k's value and reward are targets: inside, the first step past the end, or any step past a terminated end
    observations: np.ndarray | None = None  # [N, K+1, *observation_shape] float32 when asked for (consistency loss); zeros past the end
    terminated: np.ndarray | None = None  # [N] bool, the window's game ended by termination (its steps past the end are the episode's end, not an open end's)


def unroll(columns: Mapping[str, np.ndarray], indices: np.ndarray, *, unroll_steps: int,
           td_steps: int | np.ndarray | None, discount: float, rng: np.random.Generator,
           observations_at: Callable[[np.ndarray], np.ndarray] | None = None,
           num_players: int = 1, root_value_mix: float = 0.0,
           bootstrap_values_at: Callable[[np.ndarray], np.ndarray] | None = None) -> Windows:
    """The K-step windows starting at slots ``indices`` [N] (see ``ReplayBuffer.windows``).

    Args:
      columns: the buffer's column arrays, by name.
      indices: [N] held slots.
      unroll_steps, td_steps, discount, rng: as in ``ReplayBuffer.windows`` (``td_steps`` one
        n for every window, or [N] ints, one per window).
      observations_at: the buffer's observations of slots [M] as [M, *observation_shape]
        float32, to return the windows' observations; None for none.
      num_players: the game's; with 2 the player to move after a game's last step is the
        opponent of its last mover (a learned model alternates turns).
      root_value_mix: m in ``(1 - m) G + m root_value`` at every step inside the game: the
        n-step (or to-the-end) return mixed with the search's stored value of the same position,
        as AlphaZero's ``learner.value_target_mix`` mixes z; 0 = the return alone.
      bootstrap_values_at: the values [M] (for the player to move) of slots [M] to bootstrap
        n-step targets from instead of the stored root values (``muzero.fresh_bootstrap``);
        asked once for the distinct bootstrap slots inside their games; None = stored.
    """
    if unroll_steps < 0 or (td_steps is not None and np.any(np.asarray(td_steps) < 1)):
        raise ValueError(f"unroll_steps must be >= 0 and td_steps >= 1 or None, got "
                         f"{unroll_steps} and {td_steps}")
    stored_values, root_values = columns["values"], columns["root_values"]
    stored_rewards, players = columns["rewards"], columns["players"]
    capacity = len(stored_values)
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    n, k1, a = len(indices), unroll_steps + 1, columns["policies"].shape[1]
    offsets = np.arange(k1)
    moves = columns["move_indices"][indices].astype(np.int64)[:, None] + offsets  # [N, K+1]
    lengths = columns["game_lengths"][indices].astype(np.int64)[:, None]
    inside = moves < lengths
    slots = (indices[:, None] + offsets) % capacity
    slots = np.where(inside, slots, indices[:, None])  # any valid slot; masked below

    values = stored_values[slots].astype(np.float64)
    if td_steps is not None:
        # one n for all, or window i's n for every step of its window
        td_steps = np.asarray(td_steps, dtype=np.int64).reshape(-1, 1)
        if len(td_steps) not in (1, n):
            raise ValueError(f"td_steps must be one int or [{n}] ints, got {len(td_steps)}")
        boot_inside = moves + td_steps < lengths
        boot = np.where(boot_inside, (slots + td_steps) % capacity, slots)
        same = players[boot] == players[slots]
        sign = np.where(same, 1.0, -1.0)
        bootstrap = root_values[boot]
        if bootstrap_values_at is not None and boot_inside.any():
            wanted, where = np.unique(boot[boot_inside], return_inverse=True)
            bootstrap = bootstrap.astype(np.float64)
            bootstrap[boot_inside] = np.asarray(bootstrap_values_at(wanted),
                                                np.float64).reshape(-1)[where.reshape(-1)]
        correction = discount ** td_steps * sign * (stored_values[boot] - bootstrap)
        values = values - np.where(boot_inside, correction, 0.0)
    if root_value_mix:
        values = (1.0 - root_value_mix) * values + root_value_mix * root_values[slots]
    # The step into k came from k - 1: its reward counts while k - 1 was inside the game,
    # which includes the last step, into the first absorbing position.
    came_from_inside = (offsets > 0) & (moves - 1 < lengths)
    previous = np.where(came_from_inside, (indices[:, None] + offsets - 1) % capacity,
                        indices[:, None])
    rewards = np.where(came_from_inside, stored_rewards[previous], 0.0).astype(np.float32)
    # The first position after a truncated or resigned game still has a value: the bootstrap
    # the stored values carry, (G_{T-1} - r_{T-1}) / discount, which is for the last mover; the
    # target at T is for the player to move there, the opponent in a two-player game (the
    # resigner: its loss). A resigned game in an old file has its outcome as the last reward,
    # so its bootstrap is 0 and it reads as written: a winning last move, then absorbing.
    # The end's kind is the game's, read at the window's start (every step of a window is one
    # game's).
    open_end = np.isin(columns["ends"][indices], _BOOTSTRAPPED)[:, None]
    after_open_end = came_from_inside & ~inside & open_end & (discount > 0)
    next_sign = -1.0 if num_players == 2 else 1.0
    bootstrap = (next_sign * (stored_values[previous] - stored_rewards[previous])
                 / max(discount, 1e-12))
    values = np.where(inside, values, np.where(after_open_end, bootstrap, 0.0))
    # A step is known while the step before it was inside (the first past the end included),
    # and past a terminated end, which is absorbing for good.
    known = inside | came_from_inside | ~open_end
    values = values.astype(np.float32)
    policies = np.where(inside[..., None], columns["policies"][slots], np.float32(1.0 / a))
    random_actions = rng.integers(0, a, size=(n, unroll_steps))
    actions = np.where(inside[:, :unroll_steps], columns["actions"][slots[:, :unroll_steps]],
                       random_actions)
    actions = np.where(actions < 0, random_actions, actions)  # not recorded (old files)
    observations = None
    if observations_at is not None:
        flat = observations_at(slots.reshape(-1))  # [N * (K+1), *observation_shape]
        observations = flat.reshape(n, k1, *flat.shape[1:])
        observations[~inside] = 0.0
    return Windows(actions=actions.astype(np.int64), values=values, rewards=rewards,
                   policies=policies.astype(np.float32), inside=inside,
                   full_search=inside & columns["full_search"][slots], known=known,
                   observations=observations, terminated=~open_end[:, 0])


def next_actions(columns: Mapping[str, np.ndarray], size: int, indices: np.ndarray) -> np.ndarray:
    """[N] the action played at the position after each slot's of ``indices`` [N], in the same
    game (-1 for a game's last position), in a buffer holding slots ``[0, size)``: a game's
    positions lie in consecutive slots, and the later one is overwritten only after the
    earlier."""
    move_indices, game_ids = columns["move_indices"], columns["game_ids"]
    following = (indices + 1) % len(game_ids)
    inside = ((move_indices[indices] + 1 < columns["game_lengths"][indices])
              & (following < size)
              & (game_ids[following] == game_ids[indices]))
    return np.where(inside, columns["actions"][following], -1).astype(np.int64)
