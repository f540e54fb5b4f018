"""Replay buffer of self-play games: a FIFO ring of preallocated numpy arrays, games kept whole
as contiguous segments.

The buffer is sized in positions, not games: when full, each new position overwrites the oldest
one. Every position keeps its observation, legal mask, policy target (visit distribution), value
target to the end of its game (the outcome, or the discounted return with its bootstrap, from the
point of view of the player to move), the player to move, the id of its game (games are numbered
0, 1, ... in the order they are added), its move index and its game's length, and, for targets
rebuilt later, the action played, the reward of that step (for the player who acted), the
search's root value and how the game ended. A game's positions are contiguous in the ring and
later positions are newer, so the window forward from any held position is always whole:
:meth:`ReplayBuffer.windows` turns sampled positions into K-step unrolls with n-step value
targets (AlphaZero is K = 0, n = to the end). Finished games go in with one vectorised copy per
array (:meth:`ReplayBuffer.add`, many games at once; :meth:`ReplayBuffer.add_game`, one;
:meth:`ReplayBuffer.add_trajectory`, a ``selfplay.training.trajectory.Trajectory``).

Sampling is with replacement, uniform, or proportional to ``priority ** priority_exponent``
(prioritised replay; new positions get the largest priority seen so far, as in Schaul et al.).
A prioritised draw costs O(len) (a cumulative sum, cached until priorities change), which is
fine at the sizes here; a sum tree would be the next step.

Repeated positions (the same observation, mask and player in several games' slots) keep their
own targets by default ("apart"). With ``repeated_positions="averaged"`` every sampled position
carries the mean targets of all its held copies (value target, root value, and the policy
target over the copies that had the full search), kept as running sums by
``selfplay.replay.repeats.RepeatIndex``; ``"unique"`` also draws each distinct position equally often
(a uniform slot, kept with probability 1 / its copies), instead of as often as self-play
reached it.

:meth:`ReplayBuffer.save` writes an ``.npz`` atomically (temporary file, fsync, rename) and
:meth:`ReplayBuffer.load` restores everything, write position and counters included.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from selfplay._io import atomic_write
from selfplay.errors import ReplayError
from selfplay.replay.repeats import RepeatIndex

__all__ = ["ENDS", "REPEATED_POSITIONS", "Batch", "ReplayBuffer", "ReplayError", "Windows"]

_FORMAT = "zeroplay_replay"  # marker in saved files
_FORMAT_VERSION = 3  # 2 added actions, rewards, root values, game lengths and ends; 3 the full-search flags; 1 and 2 still load
from selfplay.training.trajectory import ENDS  # how a game ended, stored as its index
_COMPACT_EXACT = (np.uint8, np.int8, np.int16, np.bool_)  # dtypes that must hold observations exactly
REPEATED_POSITIONS = ("apart", "averaged", "unique")  # the targets and weight of repeated positions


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


@dataclass(frozen=True, eq=False)
class Windows:
    """K-step unroll windows from N sampled positions (row i starts at ``Batch.indices[i]``).

    Step k of row i is the position k moves after the sampled one; steps past the end of its
    game are absorbing: ``inside`` False, reward 0, value 0, a uniform policy target and a random
    action."""

    actions: np.ndarray  # [N, K] int64, the action played at steps 0..K-1
    values: np.ndarray  # [N, K+1] float32, n-step value targets, for the player to move at step k
    rewards: np.ndarray  # [N, K+1] float32, reward of the step into step k (for the player who acted there); 0 at k = 0
    policies: np.ndarray  # [N, K+1, A] float32, policy targets
    inside: np.ndarray  # [N, K+1] bool, step k lies inside the game (not absorbing)
    full_search: np.ndarray  # [N, K+1] bool, step k lies inside and its policy is a target (playout cap randomization)
    observations: np.ndarray | None = None  # [N, K+1, *observation_shape] float32 when asked for (consistency loss); zeros past the end


class ReplayBuffer:
    """The most recent ``capacity_positions`` positions of self-play games.

    Args:
      capacity_positions: positions kept; older ones are overwritten first.
      observation_shape: shape of one observation (the game's ``observation_shape``).
      num_actions: the game's number of distinct actions A.
      prioritized: sample proportionally to ``priority ** priority_exponent`` (else uniformly).
      priority_exponent: alpha >= 0 (0 samples uniformly even when prioritized).
      observation_dtype: storage dtype of observations (float32; float16, uint8 or bool to save
        memory when the planes allow it: integer and bool dtypes must hold them exactly).
        Batches always return float32.
      frame_stack: F > 1 for observations made of the last F frames of a game (Atari): the
        buffer then stores each position's newest frame once (``observation_shape[1:]``, uint8)
        and rebuilds ``[F, H, W]`` observations, scaled to [0, 1], when sampled; frames before
        a game's first (or already overwritten) repeat its earliest one held.
      repeated_positions: "apart" (each copy of a position its own targets), "averaged" (every
        copy trained on the mean targets of all held copies) or "unique" (the mean targets,
        and each distinct position drawn equally often; not with ``prioritized``). Not with
        frame stacks.
    """

    def __init__(self, capacity_positions: int, observation_shape: tuple[int, ...], num_actions: int, *,
                 prioritized: bool = False, priority_exponent: float = 1.0,
                 observation_dtype: Any = np.float32, frame_stack: int = 1,
                 repeated_positions: str = "apart") -> None:
        if not isinstance(capacity_positions, (int, np.integer)) or capacity_positions < 1:
            raise ValueError(f"capacity_positions must be an integer >= 1, got {capacity_positions!r}")
        if not isinstance(num_actions, (int, np.integer)) or num_actions < 1:
            raise ValueError(f"num_actions must be an integer >= 1, got {num_actions!r}")
        if not np.isfinite(priority_exponent) or priority_exponent < 0:
            raise ValueError(f"priority_exponent must be finite and >= 0, got {priority_exponent!r}")
        self.capacity = int(capacity_positions)
        self.observation_shape = tuple(int(d) for d in observation_shape)
        self.num_actions = int(num_actions)
        self.prioritized = bool(prioritized)
        self.priority_exponent = float(priority_exponent)
        self.observation_dtype = np.dtype(observation_dtype)
        self.frame_stack = int(frame_stack)
        if self.frame_stack < 1 or (self.frame_stack > 1 and (
                len(self.observation_shape) != 3 or self.observation_shape[0] != self.frame_stack
                or self.observation_dtype != np.uint8)):
            raise ValueError(f"frame_stack {frame_stack} needs [frame_stack, H, W] observations "
                             f"stored as uint8, got {self.observation_shape} as "
                             f"{self.observation_dtype}")
        if self.observation_dtype.kind not in "fiub":
            raise ValueError(f"observation_dtype must be a float, integer or bool dtype, got {self.observation_dtype}")
        if repeated_positions not in REPEATED_POSITIONS:
            raise ValueError(f"repeated_positions must be one of {', '.join(REPEATED_POSITIONS)}, "
                             f"got {repeated_positions!r}")
        if repeated_positions != "apart" and self.frame_stack > 1:
            raise ValueError(f"repeated_positions {repeated_positions!r} needs whole observations "
                             f"in each slot, not frame stacks (frame_stack {self.frame_stack})")
        if repeated_positions == "unique" and self.prioritized:
            raise ValueError("repeated_positions 'unique' sets the sampling weights itself: "
                             "it cannot be combined with prioritized sampling")
        self.repeated_positions = repeated_positions

        c, a = self.capacity, self.num_actions
        self.stored_shape = (self.observation_shape[1:] if self.frame_stack > 1
                             else self.observation_shape)  # one frame, or one observation
        self._observations = np.zeros((c, *self.stored_shape), dtype=self.observation_dtype)
        self._legal_masks = np.zeros((c, a), dtype=bool)
        self._policies = np.zeros((c, a), dtype=np.float32)
        self._values = np.zeros(c, dtype=np.float32)
        self._players = np.zeros(c, dtype=np.int8)
        self._game_ids = np.zeros(c, dtype=np.int64)
        self._move_indices = np.zeros(c, dtype=np.int32)
        self._priorities = np.zeros(c, dtype=np.float64)
        self._actions = np.full(c, -1, dtype=np.int64)  # -1: not recorded (version 1 files)
        self._rewards = np.zeros(c, dtype=np.float32)
        self._root_values = np.zeros(c, dtype=np.float32)
        self._game_lengths = np.zeros(c, dtype=np.int32)
        self._ends = np.zeros(c, dtype=np.int8)  # index into ENDS
        self._full_search = np.ones(c, dtype=bool)  # the policy is a target (version 1-2 files: all)
        self._size = 0  # valid positions: slots [0, size)
        self._write_pos = 0  # the slot the next position goes to
        self._total_added = 0  # positions ever added
        self._games_added = 0  # games ever added (the next game id)
        self._max_priority = 1.0  # priority of new positions when none is given
        self._cdf: np.ndarray | None = None  # cumulative sampling weights, None when stale
        self._repeats = None if repeated_positions == "apart" else RepeatIndex(c, a)

    # --- sizes ---------------------------------------------------------------------------

    def __len__(self) -> int:
        """Positions held now (at most the capacity)."""
        return self._size

    @property
    def total_added(self) -> int:
        """Positions ever added, including those since overwritten."""
        return self._total_added

    @property
    def nbytes(self) -> int:
        """Bytes of the preallocated arrays (the buffer's whole memory, full or not)."""
        return sum(column.nbytes for column in self._columns().values())

    @property
    def games_added(self) -> int:
        """Games ever added; the next game gets this id."""
        return self._games_added

    # --- adding --------------------------------------------------------------------------

    def add(self, observations: np.ndarray, legal_masks: np.ndarray, policies: np.ndarray,
            values: np.ndarray, players: np.ndarray, *, game_lengths: Any = None,
            priorities: np.ndarray | None = None, actions: np.ndarray | None = None,
            rewards: np.ndarray | None = None, root_values: np.ndarray | None = None,
            ends: Any = None, full_search: np.ndarray | None = None) -> np.ndarray:
        """Appends the positions of one or more finished games, in order.

        Args:
          observations: [T, *observation_shape] the positions of the games, one after another.
          legal_masks: [T, A] bool.
          policies: [T, A] policy targets.
          values: [T] value targets to the end of each game (the outcome z for board games; the
            discounted return plus its bootstrap for single-player games), from the point of
            view of the player to move. :meth:`windows` builds n-step targets from them, so
            they must use the discount that :meth:`windows` is given.
          players: [T] int player to move.
          game_lengths: [G] positions per game, summing to T (default: one game of T positions).
          priorities: [T] >= 0, or None for the largest priority seen so far.
          actions: [T] the actions played (default: not recorded, -1).
          rewards: [T] reward of each step for the player who acted (default 0).
          root_values: [T] the search's value of each position (default: ``values``).
          ends: [G] how each game ended, names from ``ENDS`` (default "terminated").
          full_search: [T] bool, the positions whose policies are targets (default all).

        Returns:
          [G] int64: the ids given to the games.
        """
        observations = np.asarray(observations)
        if observations.ndim == 0 or len(observations) == 0:
            raise ReplayError(f"observations must be [T, {', '.join(map(str, self.stored_shape))}] "
                              f"with T >= 1 positions, got {_shape(observations.shape)}")
        t = len(observations)
        expected = {
            "observations": (observations, (t, *self.stored_shape)),
            "legal_masks": (np.asarray(legal_masks), (t, self.num_actions)),
            "policies": (np.asarray(policies), (t, self.num_actions)),
            "values": (np.asarray(values), (t,)),
            "players": (np.asarray(players), (t,)),
        }
        if priorities is not None:
            expected["priorities"] = (np.asarray(priorities, dtype=np.float64), (t,))
        for name, given in (("actions", actions), ("rewards", rewards),
                            ("root_values", root_values), ("full_search", full_search)):
            if given is not None:
                expected[name] = (np.asarray(given), (t,))
        for name, (array, shape) in expected.items():
            if array.shape != shape:
                raise ReplayError(f"{name} must have shape {_shape(shape)} for {t} positions, "
                                  f"got {_shape(array.shape)}")
        legal = expected["legal_masks"][0]
        if legal.dtype != bool:
            raise ReplayError(f"legal_masks must be bool (True = legal), got {legal.dtype}")
        lengths = np.array([t] if game_lengths is None else game_lengths, dtype=np.int64).reshape(-1)
        if lengths.sum() != t or np.any(lengths < 1):
            raise ReplayError(f"game_lengths must be >= 1 each and sum to {t} positions, got {lengths.tolist()}")
        policy = expected["policies"][0].astype(np.float32, copy=False)
        value = expected["values"][0].astype(np.float32, copy=False)
        if not (np.isfinite(policy).all() and np.isfinite(value).all()):
            raise ReplayError("policies and values must be finite")
        if priorities is not None:
            priority = expected["priorities"][0]
            if not np.isfinite(priority).all() or np.any(priority < 0):
                raise ReplayError("priorities must be finite and >= 0")
        else:
            priority = np.full(t, self._max_priority)
        obs = observations.astype(self.observation_dtype, copy=False)
        if self.observation_dtype.type in _COMPACT_EXACT and not np.array_equal(obs, observations):
            raise ReplayError(f"observations are not exactly representable as {self.observation_dtype}")

        end_names = ["terminated"] * len(lengths) if ends is None else list(ends)
        if len(end_names) != len(lengths) or any(e not in ENDS for e in end_names):
            raise ReplayError(f"ends must name how each of the {len(lengths)} games ended "
                              f"({', '.join(ENDS)}), got {end_names!r}")
        extra = {name: expected[name][0]
                 for name in ("actions", "rewards", "root_values", "full_search")
                 if name in expected}
        if "full_search" in extra and extra["full_search"].dtype != bool:
            raise ReplayError(f"full_search must be bool, got {extra['full_search'].dtype}")
        for name in ("rewards", "root_values"):
            if name in extra and not np.isfinite(extra[name].astype(np.float64)).all():
                raise ReplayError(f"{name} must be finite")
        action_column = extra.get("actions", np.full(t, -1)).astype(np.int64)
        if np.any((action_column < -1) | (action_column >= self.num_actions)):
            raise ReplayError(f"actions must lie in [0, {self.num_actions})")
        game_ids = self._games_added + np.arange(len(lengths), dtype=np.int64)
        starts = np.cumsum(lengths) - lengths
        columns = [
            (self._observations, obs),
            (self._legal_masks, legal),
            (self._policies, policy),
            (self._values, value),
            (self._players, expected["players"][0].astype(np.int8)),
            (self._game_ids, np.repeat(game_ids, lengths)),
            (self._move_indices, (np.arange(t) - np.repeat(starts, lengths)).astype(np.int32)),
            (self._priorities, priority),
            (self._actions, action_column),
            (self._rewards, extra.get("rewards", np.zeros(t)).astype(np.float32)),
            (self._root_values, extra.get("root_values", value).astype(np.float32)),
            (self._game_lengths, np.repeat(lengths, lengths).astype(np.int32)),
            (self._ends, np.repeat([ENDS.index(e) for e in end_names], lengths).astype(np.int8)),
            (self._full_search, extra.get("full_search", np.ones(t, bool))),
        ]
        keep = min(t, self.capacity)  # more than the capacity at once: only the last ones stay
        start = (self._write_pos + t - keep) % self.capacity
        written = (start + np.arange(keep)) % self.capacity
        if self._repeats is not None:
            self._uncount(written[written < self._size])
        for target, source in columns:
            _ring_write(target, start, source[t - keep:])
        if self._repeats is not None:
            self._count(written)
        self._write_pos = (self._write_pos + t) % self.capacity
        self._size = min(self._size + t, self.capacity)
        self._total_added += t
        self._games_added += len(lengths)
        self._max_priority = max(self._max_priority, float(priority.max()))
        self._cdf = None
        return game_ids

    def add_game(self, observations: np.ndarray, legal_masks: np.ndarray, policies: np.ndarray,
                 values: np.ndarray, players: np.ndarray, *,
                 priorities: np.ndarray | None = None) -> int:
        """Appends one finished game ([T, ...] arrays as in :meth:`add`); returns its id."""
        return int(self.add(observations, legal_masks, policies, values, players,
                            priorities=priorities)[0])

    def add_trajectory(self, trajectory, *, discount: float = 1.0) -> int:
        """Appends one ``selfplay.training.trajectory.Trajectory``; its value targets to the end are
        discounted by ``discount`` (the game's). Returns the game's id."""
        return int(self.add(
            trajectory.observations, trajectory.legal_masks, trajectory.policies,
            trajectory.values_to_end(discount), trajectory.players, actions=trajectory.actions,
            rewards=trajectory.rewards, root_values=trajectory.root_values,
            ends=[trajectory.end], full_search=trajectory.full_search_mask)[0])

    # --- sampling ------------------------------------------------------------------------

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Draws ``batch_size`` positions with replacement, uniformly or by priority."""
        if self._size == 0:
            raise ReplayError("cannot sample from an empty replay buffer")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if self.prioritized:
            cdf = self._cumulative_weights()
            total = cdf[-1]
            indices = np.searchsorted(cdf, rng.random(batch_size) * total, side="right")
            indices = np.minimum(indices, self._size - 1)
            weights = np.diff(cdf, prepend=0.0)
            probabilities = weights[indices] / total
        elif self.repeated_positions == "unique":
            indices = self._draw_distinct(batch_size, rng)
            probabilities = 1.0 / (len(self._repeats) * self._repeats.copies(indices))
        else:
            indices = rng.integers(0, self._size, size=batch_size)
            probabilities = np.full(batch_size, 1.0 / self._size)
        indices = indices.astype(np.int64)
        if self._repeats is None:
            values, root_values = self._values[indices], self._root_values[indices]
            policies, full_search = self._policies[indices], self._full_search[indices]
        else:  # every copy's mean targets, read from the index instead of the slot
            values, root_values, policies, full_search = self._repeats.means(
                indices, self._policies[indices])
        return Batch(
            indices=indices,
            observations=self._observations_at(indices),
            legal_masks=self._legal_masks[indices],
            policies=policies,
            values=values,
            players=self._players[indices],
            game_ids=self._game_ids[indices],
            move_indices=self._move_indices[indices],
            root_values=root_values,
            full_search=full_search,
            next_actions=self._next_actions(indices),
            probabilities=probabilities,
        )

    def _draw_distinct(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """[n] slots such that every distinct position held is equally likely: a uniform slot,
        kept with probability 1 / (its position's copies). About len / distinct draws per slot
        kept."""
        kept: list[np.ndarray] = []
        needed = n
        while needed > 0:
            candidates = rng.integers(0, self._size, size=2 * needed)
            accepted = candidates[rng.random(len(candidates)) * self._repeats.copies(candidates) < 1.0]
            kept.append(accepted[:needed])
            needed -= len(kept[-1])
        return np.concatenate(kept)

    def _count(self, slots: np.ndarray) -> None:
        """Adds the positions at ``slots`` (as stored now) to the repeat index."""
        keys = [RepeatIndex.key(self._observations[s], self._legal_masks[s], self._players[s])
                for s in slots]
        self._repeats.insert(slots, keys, self._values[slots], self._root_values[slots],
                             self._policies[slots], self._full_search[slots])

    def _uncount(self, slots: np.ndarray) -> None:
        """Takes the positions at ``slots`` (as stored now) out of the repeat index."""
        self._repeats.remove(slots, self._values[slots], self._root_values[slots],
                             self._policies[slots], self._full_search[slots])

    def _next_actions(self, indices: np.ndarray) -> np.ndarray:
        """[N] the action played at the position after each slot's, in the same game (-1 for a
        game's last position): a game's positions lie in consecutive slots, and the later one
        is overwritten only after the earlier."""
        following = (indices + 1) % self.capacity
        inside = ((self._move_indices[indices] + 1 < self._game_lengths[indices])
                  & (following < self._size)
                  & (self._game_ids[following] == self._game_ids[indices]))
        return np.where(inside, self._actions[following], -1).astype(np.int64)

    def windows(self, indices: np.ndarray, *, unroll_steps: int, td_steps: int | None,
                discount: float, rng: np.random.Generator,
                with_observations: bool = False) -> Windows:
        """The K-step unroll windows starting at buffer slots ``indices`` [N].

        Value targets are n-step (``td_steps`` = n; None = to the end of the game):
        ``G = sum_{j<n} discount^j s_j r_{t+j} + discount^n s_n root_value_{t+n}``, where s_j is
        +1 when the player to move at t + j is the one at t and -1 otherwise. Without a
        bootstrap inside the game it is the stored value to the end: a terminated game adds
        nothing after its last reward, a truncated one its stored bootstrap. This uses the
        identity ``G_t = G^n_t + discount^n s_n (G_{t+n} - root_value_{t+n})`` on the stored
        values to the end, so ``discount`` must be the one those were computed with.
        """
        if unroll_steps < 0 or (td_steps is not None and td_steps < 1):
            raise ValueError(f"unroll_steps must be >= 0 and td_steps >= 1 or None, got "
                             f"{unroll_steps} and {td_steps}")
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        n, k1, a = len(indices), unroll_steps + 1, self.num_actions
        offsets = np.arange(k1)
        moves = self._move_indices[indices].astype(np.int64)[:, None] + offsets  # [N, K+1]
        lengths = self._game_lengths[indices].astype(np.int64)[:, None]
        inside = moves < lengths
        slots = (indices[:, None] + offsets) % self.capacity
        slots = np.where(inside, slots, indices[:, None])  # any valid slot; masked below

        values = self._values[slots].astype(np.float64)
        if td_steps is not None:
            boot_inside = moves + td_steps < lengths
            boot = np.where(boot_inside, (slots + td_steps) % self.capacity, slots)
            same = self._players[boot] == self._players[slots]
            sign = np.where(same, 1.0, -1.0)
            correction = discount ** td_steps * sign * (self._values[boot] - self._root_values[boot])
            values = values - np.where(boot_inside, correction, 0.0)
        # The step into k came from k - 1: its reward counts while k - 1 was inside the game,
        # which includes the last step, into the first absorbing position.
        came_from_inside = (offsets > 0) & (moves - 1 < lengths)
        previous = np.where(came_from_inside, (indices[:, None] + offsets - 1) % self.capacity,
                            indices[:, None])
        rewards = np.where(came_from_inside, self._rewards[previous], 0.0).astype(np.float32)
        # The first absorbing position after a truncated game still has a value: the bootstrap
        # the stored values carry, v_T = (G_{T-1} - r_{T-1}) / discount (single-player view).
        after_truncation = (came_from_inside & ~inside
                            & (self._ends[previous] == ENDS.index("truncated")) & (discount > 0))
        bootstrap = (self._values[previous] - self._rewards[previous]) / max(discount, 1e-12)
        values = np.where(inside, values, np.where(after_truncation, bootstrap, 0.0))
        values = values.astype(np.float32)
        policies = np.where(inside[..., None], self._policies[slots], np.float32(1.0 / a))
        random_actions = rng.integers(0, a, size=(n, unroll_steps))
        actions = np.where(inside[:, :unroll_steps], self._actions[slots[:, :unroll_steps]],
                           random_actions)
        actions = np.where(actions < 0, random_actions, actions)  # not recorded (old files)
        observations = None
        if with_observations:
            observations = self._observations_at(slots.reshape(-1)).reshape(
                n, k1, *self.observation_shape)
            observations[~inside] = 0.0
        return Windows(actions=actions.astype(np.int64), values=values, rewards=rewards,
                       policies=policies.astype(np.float32), inside=inside,
                       full_search=inside & self._full_search[slots],
                       observations=observations)

    def _observations_at(self, slots: np.ndarray) -> np.ndarray:
        """[K, *observation_shape] float32 observations of slots [K]: as stored, or (frame
        stacks) the newest F frames of each position's game, scaled to [0, 1]."""
        if self.frame_stack == 1:
            return self._observations[slots].astype(np.float32, copy=False)
        f = self.frame_stack
        out = np.empty((len(slots), *self.observation_shape), dtype=np.float32)
        current = slots
        game = self._game_ids[slots]
        for j in range(f):  # newest first; an earlier frame that is not the game's repeats
            if j:
                earlier = (current - 1) % self.capacity
                same = ((self._move_indices[current] > 0) & (earlier < self._size)
                        & (self._game_ids[earlier] == game))
                current = np.where(same, earlier, current)
            out[:, f - 1 - j] = self._observations[current]
        out *= np.float32(1.0 / 255.0)
        return out

    def update_targets(self, indices: np.ndarray, game_ids: np.ndarray, *,
                       policies: np.ndarray | None = None,
                       root_values: np.ndarray | None = None) -> int:
        """Writes reanalysed targets back: new policy targets [K, A] and / or root values [K]
        for the positions at slots ``indices`` [K] that still hold games ``game_ids`` [K] (a
        slot overwritten since it was read keeps its new game's targets). Returns how many
        positions were written."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        game_ids = np.asarray(game_ids, dtype=np.int64).reshape(-1)
        if len(indices) != len(game_ids) or np.any((indices < 0) | (indices >= self._size)):
            raise ValueError(f"indices must be [K] slots in [0, {self._size}) with one game id each")
        if policies is not None:
            policies = np.asarray(policies, dtype=np.float32)
            if policies.shape != (len(indices), self.num_actions) or not np.isfinite(policies).all():
                raise ValueError(f"policies must be finite [{len(indices)}, {self.num_actions}]")
        if root_values is not None:
            root_values = np.asarray(root_values, dtype=np.float32).reshape(-1)
            if root_values.shape != indices.shape or not np.isfinite(root_values).all():
                raise ValueError(f"root_values must be finite [{len(indices)}]")
        current = self._game_ids[indices] == game_ids
        changed = np.unique(indices[current])
        if self._repeats is not None:  # the means follow the new targets
            self._uncount(changed)
        if policies is not None:
            self._policies[indices[current]] = policies[current]
            self._full_search[indices[current]] = True  # a reanalysed policy is a full search's
        if root_values is not None:
            self._root_values[indices[current]] = root_values[current]
        if self._repeats is not None:
            self._count(changed)
        return int(current.sum())

    def _cumulative_weights(self) -> np.ndarray:
        if self._cdf is None:
            p = self._priorities[: self._size]
            weights = p if self.priority_exponent == 1.0 else np.power(p, self.priority_exponent)
            cdf = np.cumsum(weights)
            if not cdf[-1] > 0:
                raise ReplayError("cannot sample by priority: every priority is zero")
            self._cdf = cdf
        return self._cdf

    def update_priorities(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Sets the priorities of slots ``indices`` (e.g. ``Batch.indices``) to ``priorities``.

        A slot overwritten since it was sampled gets the priority meant for its old position;
        with a FIFO window and prompt updates that is rare and harmless."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        priorities = np.asarray(priorities, dtype=np.float64).reshape(-1)
        if indices.shape != priorities.shape:
            raise ValueError(f"{len(indices)} indices but {len(priorities)} priorities")
        if np.any((indices < 0) | (indices >= self._size)):
            raise ValueError(f"indices must lie in [0, {self._size})")
        if not np.isfinite(priorities).all() or np.any(priorities < 0):
            raise ValueError("priorities must be finite and >= 0")
        self._priorities[indices] = priorities
        if len(priorities):
            self._max_priority = max(self._max_priority, float(priorities.max()))
        self._cdf = None

    # --- files ---------------------------------------------------------------------------

    def _meta(self) -> dict:
        return {
            "format": _FORMAT, "version": _FORMAT_VERSION, "capacity": self.capacity,
            "observation_shape": list(self.observation_shape), "num_actions": self.num_actions,
            "observation_dtype": self.observation_dtype.str, "frame_stack": self.frame_stack,
            "prioritized": self.prioritized,
            "priority_exponent": self.priority_exponent, "size": self._size,
            "write_pos": self._write_pos, "total_added": self._total_added,
            "games_added": self._games_added, "max_priority": self._max_priority,
        }

    def _columns(self) -> dict[str, np.ndarray]:
        return {"observations": self._observations, "legal_masks": self._legal_masks,
                "policies": self._policies, "values": self._values, "players": self._players,
                "game_ids": self._game_ids, "move_indices": self._move_indices,
                "priorities": self._priorities, "actions": self._actions,
                "rewards": self._rewards, "root_values": self._root_values,
                "game_lengths": self._game_lengths, "ends": self._ends,
                "full_search": self._full_search}

    def save(self, path: str | Path) -> Path:
        """Writes the buffer to ``path`` (an .npz) atomically; returns the path."""
        arrays = {name: array[: self._size] for name, array in self._columns().items()}
        meta = np.array(json.dumps(self._meta()))
        return atomic_write(path, lambda f: np.savez(f, meta=meta, **arrays))

    @classmethod
    def load(cls, path: str | Path, *, observation_shape: tuple[int, ...] | None = None,
             num_actions: int | None = None, repeated_positions: str = "apart") -> "ReplayBuffer":
        """Reads a buffer written by :meth:`save`.

        Args:
          path: the .npz file.
          observation_shape, num_actions: if given, what the file must hold (the game's).
          repeated_positions: as in the constructor (a setting of the run, not of the file: the
            index of repeats is rebuilt from the positions held).

        Raises:
          ReplayError: the file is missing, corrupt, not a replay buffer, inconsistent, or
            for other shapes than the ones asked for.
        """
        path = Path(path)
        where = f"replay file {str(path)!r}"
        if not path.is_file():
            raise ReplayError(f"{where} not found")
        if not zipfile.is_zipfile(path):  # np.load would try to unpickle anything else
            raise ReplayError(f"{where} is not an .npz file ({path.stat().st_size} bytes, not a zip "
                              f"archive: corrupt, truncated or another format)")
        try:
            with np.load(path, allow_pickle=False) as data:
                if "meta" not in data.files:
                    raise ReplayError(f"{where} is not a zeroplay replay buffer (no metadata)")
                meta = json.loads(str(data["meta"]))
                if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                    raise ReplayError(f"{where} is not a zeroplay replay buffer")
                if meta.get("version") not in (1, 2, _FORMAT_VERSION):
                    raise ReplayError(f"{where} has format version {meta.get('version')!r}; "
                                      f"this zeroplay reads versions 1 to {_FORMAT_VERSION}")
                arrays = {name: data[name] for name in data.files if name != "meta"}
        except ReplayError:
            raise
        except Exception as e:  # zipfile.BadZipFile, EOFError, ValueError, OSError, ...
            raise ReplayError(f"{where} is corrupt or not an .npz file ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else ''})") from None

        try:
            shape = tuple(meta["observation_shape"])
            actions = int(meta["num_actions"])
            if observation_shape is not None and shape != tuple(observation_shape):
                raise ReplayError(f"{where} holds observations of shape {shape}, "
                                  f"expected {tuple(observation_shape)}")
            if num_actions is not None and actions != num_actions:
                raise ReplayError(f"{where} holds {actions} actions per position, expected {num_actions}")
            buffer = cls(meta["capacity"], shape, actions, prioritized=meta["prioritized"],
                         priority_exponent=meta["priority_exponent"],
                         observation_dtype=np.dtype(meta["observation_dtype"]),
                         frame_stack=int(meta.get("frame_stack", 1)),
                         repeated_positions=repeated_positions)
            size, write_pos = int(meta["size"]), int(meta["write_pos"])
            consistent = (0 <= size <= buffer.capacity and 0 <= write_pos < buffer.capacity
                          and (size == buffer.capacity or write_pos == size)
                          and meta["total_added"] >= size and meta["games_added"] >= 0)
            if not consistent:
                raise ReplayError(f"{where} has inconsistent counters (size {size}, write position "
                                  f"{write_pos}, capacity {buffer.capacity})")
            if meta["version"] == 1:
                arrays.update(_version_1_columns(arrays, size))
            if meta["version"] < 3:  # every position had the full search
                arrays["full_search"] = np.ones(size, dtype=bool)
            for name, target in buffer._columns().items():
                if name not in arrays:
                    raise ReplayError(f"{where} lacks the array {name!r}")
                source = arrays[name]
                if source.shape != (size, *target.shape[1:]) or source.dtype != target.dtype:
                    raise ReplayError(f"{where}: {name} is {source.dtype}{_shape(source.shape)}, "
                                      f"expected {target.dtype}{_shape((size, *target.shape[1:]))}")
                target[:size] = source
        except ReplayError:
            raise
        except (KeyError, TypeError, ValueError) as e:
            raise ReplayError(f"{where} has bad metadata ({type(e).__name__}: {e})") from None
        buffer._size, buffer._write_pos = size, write_pos
        buffer._total_added = int(meta["total_added"])
        buffer._games_added = int(meta["games_added"])
        buffer._max_priority = float(meta["max_priority"])
        if buffer._repeats is not None:
            buffer._count(np.arange(size))
        return buffer


def _version_1_columns(arrays: dict, size: int) -> dict[str, np.ndarray]:
    """What a version 1 file lacks: unknown actions (-1), zero rewards, root values taken to be
    the value targets, every game terminated, and each game's length read off its positions (a
    game whose first positions were overwritten still has its last one, the longest move)."""
    game_ids = arrays["game_ids"].astype(np.int64)
    moves = arrays["move_indices"].astype(np.int64)
    lengths = np.zeros(size, dtype=np.int32)
    if size:
        ids, inverse = np.unique(game_ids, return_inverse=True)
        longest = np.zeros(len(ids), dtype=np.int64)
        np.maximum.at(longest, inverse, moves + 1)
        lengths = longest[inverse].astype(np.int32)
    return {"actions": np.full(size, -1, dtype=np.int64),
            "rewards": np.zeros(size, dtype=np.float32),
            "root_values": arrays["values"].astype(np.float32),
            "game_lengths": lengths, "ends": np.zeros(size, dtype=np.int8)}


def _shape(shape: tuple) -> str:
    return "[" + ", ".join(str(d) for d in shape) + "]"


def _ring_write(target: np.ndarray, start: int, source: np.ndarray) -> None:
    """Copies ``source`` into ``target`` from slot ``start``, wrapping around (len(source) <= len(target))."""
    first = min(len(source), len(target) - start)
    target[start:start + first] = source[:first]
    target[: len(source) - first] = source[first:]
