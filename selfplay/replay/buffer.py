"""Replay buffer of self-play games: a FIFO ring of preallocated numpy arrays, games kept whole
as contiguous segments.

The buffer is sized in positions, not games: when full, each new position overwrites the oldest
one. Every position keeps one row of each column of :data:`selfplay.replay.columns.COLUMNS`:
its observation, legal mask, policy target (visit distribution), value target to the end of its
game (the outcome, or the discounted return with its bootstrap, from the point of view of the
player to move), the player to move, the id of its game (games are numbered 0, 1, ... in the
order they are added), its move index and its game's length, and, for targets rebuilt later,
the action played, the reward of that step (for the player who acted), the search's root value
and how the game ended. A game's positions are contiguous in the ring and later positions are
newer, so the window forward from any held position is always whole:
:meth:`ReplayBuffer.windows` turns sampled positions into K-step unrolls with n-step value
targets (``selfplay.replay.windows``). Finished games go in with one vectorised copy per
array (:meth:`ReplayBuffer.add`, many games at once; :meth:`ReplayBuffer.add_game`, one;
:meth:`ReplayBuffer.add_trajectory`, a ``selfplay.trajectory.Trajectory``).

Sampling is with replacement, uniform, or proportional to ``priority ** priority_exponent``
(prioritised replay, ``selfplay.replay.sampling``).

Repeated positions (the same observation, mask and player in several games' slots) keep their
own targets by default ("apart"). With ``repeated_positions="averaged"`` every sampled position
carries the mean targets of all its held copies (value target, root value, and the policy
target over the copies that had the full search), kept as running sums by
``selfplay.replay.repeats.RepeatIndex``; ``"unique"`` also draws each distinct position equally often
(a uniform slot, kept with probability 1 / its copies), instead of as often as self-play
reached it.

:meth:`ReplayBuffer.save` writes an ``.npz`` atomically (temporary file, fsync, rename) and
:meth:`ReplayBuffer.load` restores everything, write position and counters included
(``selfplay.replay.file_format``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from selfplay.errors import ReplayError
from selfplay.replay import file_format, sampling
from selfplay.replay.columns import COLUMNS, RowFacts
from selfplay.replay.repeats import RepeatIndex
from selfplay.replay.rows import checked_rows
from selfplay.replay.sampling import Batch
from selfplay.replay.windows import Windows, next_actions, unroll
from selfplay.trajectory import ENDS  # how a game ended, stored as its index

TERMINATED = ENDS.index("terminated")

__all__ = ["ENDS", "REPEATED_POSITIONS", "Batch", "ReplayBuffer", "ReplayError", "Windows"]

REPEATED_POSITIONS = ("apart", "averaged", "unique")  # the targets and weight of repeated positions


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

        self.stored_shape = (self.observation_shape[1:] if self.frame_stack > 1
                             else self.observation_shape)  # one frame, or one observation
        self._facts = RowFacts(self.stored_shape, self.num_actions, self.observation_dtype)
        # One array per column, [capacity, *row shape], as self._<name> (e.g. self._values).
        for column in COLUMNS:
            setattr(self, "_" + column.name, column.allocate(self.capacity, self._facts))
        self._size = 0  # valid positions: slots [0, size)
        self._write_pos = 0  # the slot the next position goes to
        self._total_added = 0  # positions ever added
        self._games_added = 0  # games ever added (the next game id)
        self._max_priority = 1.0  # priority of new positions when none is given
        self._cdf: np.ndarray | None = None  # cumulative sampling weights, None when stale
        self._repeats = (None if repeated_positions == "apart"
                         else RepeatIndex(self.capacity, self.num_actions))

    def _columns(self) -> dict[str, np.ndarray]:
        """The column arrays by name, in the order of ``COLUMNS``."""
        return {column.name: getattr(self, "_" + column.name) for column in COLUMNS}

    # --- sizes ---------------------------------------------------------------------------

    def __len__(self) -> int:
        """Positions held now (at most the capacity)."""
        return self._size

    @property
    def total_added(self) -> int:
        """Positions ever added, including those since overwritten."""
        return self._total_added

    def ages(self, indices: np.ndarray) -> np.ndarray:
        """[N] int64: positions added after those at slots ``indices`` [N] (0 = the newest);
        the ring writes in order, so a slot's age is its distance behind the write position."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        return (self._write_pos - 1 - indices) % self.capacity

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
        arguments = {"observations": observations, "legal_masks": legal_masks,
                     "policies": policies, "values": values, "players": players,
                     "priorities": priorities, "actions": actions, "rewards": rewards,
                     "root_values": root_values, "full_search": full_search}
        rows, lengths = checked_rows(arguments, self._facts, game_lengths=game_lengths, ends=ends,
                                     first_game_id=self._games_added,
                                     max_priority=self._max_priority)
        t = len(rows["game_ids"])
        keep = min(t, self.capacity)  # more than the capacity at once: only the last ones stay
        start = (self._write_pos + t - keep) % self.capacity
        written = (start + np.arange(keep)) % self.capacity
        if self._repeats is not None:
            self._uncount(written[written < self._size])
        for name, target in self._columns().items():
            _ring_write(target, start, rows[name][t - keep:])
        if self._repeats is not None:
            self._count(written)
        self._write_pos = (self._write_pos + t) % self.capacity
        self._size = min(self._size + t, self.capacity)
        self._total_added += t
        self._games_added += len(lengths)
        self._max_priority = max(self._max_priority, float(rows["priorities"].max()))
        self._cdf = None
        return rows["game_ids"][np.cumsum(lengths) - lengths]

    def add_game(self, observations: np.ndarray, legal_masks: np.ndarray, policies: np.ndarray,
                 values: np.ndarray, players: np.ndarray, *,
                 priorities: np.ndarray | None = None) -> int:
        """Appends one finished game ([T, ...] arrays as in :meth:`add`); returns its id."""
        return int(self.add(observations, legal_masks, policies, values, players,
                            priorities=priorities)[0])

    def add_trajectory(self, trajectory, *, discount: float = 1.0) -> int:
        """Appends one ``selfplay.trajectory.Trajectory``; its value targets to the end are
        discounted by ``discount`` (the game's). Returns the game's id."""
        return int(self.add(
            trajectory.observations, trajectory.legal_masks, trajectory.policies,
            trajectory.values_to_end(discount), trajectory.players, actions=trajectory.actions,
            rewards=trajectory.rewards, root_values=trajectory.root_values,
            ends=[trajectory.end], full_search=trajectory.full_search_mask)[0])

    # --- sampling ------------------------------------------------------------------------

    def sample(self, batch_size: int, rng: np.random.Generator, *, end_fraction: float = 0.0,
               end_moves: int = 0) -> Batch:
        """Draws ``batch_size`` positions with replacement, uniformly or by priority. With
        ``end_fraction`` > 0 (uniform sampling only) that share of them comes from the last
        ``end_moves`` positions of the games that terminated (a K-step unroll from any of them,
        K >= end_moves, reaches the end), the rest uniformly from all."""
        if self._size == 0:
            raise ReplayError("cannot sample from an empty replay buffer")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if end_fraction > 0:
            if self.prioritized or self.repeated_positions == "unique":
                raise ValueError("end_fraction mixes uniform draws with draws near the ends; "
                                 "the buffer samples by priority or by distinct position")
            size = self._size
            ends = np.flatnonzero(
                (self._ends[:size] == TERMINATED)
                & (self._move_indices[:size] >= self._game_lengths[:size] - end_moves))
            indices, probabilities = sampling.draw_with_ends(size, ends, batch_size,
                                                             end_fraction, rng)
        elif self.prioritized:
            if self._cdf is None:
                self._cdf = sampling.cumulative_weights(self._priorities[: self._size],
                                                        self.priority_exponent)
            indices, probabilities = sampling.draw_by_priority(self._cdf, batch_size, rng)
        elif self.repeated_positions == "unique":
            indices, probabilities = sampling.draw_distinct(self._size, self._repeats, batch_size, rng)
        else:
            indices, probabilities = sampling.draw_uniform(self._size, batch_size, rng)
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
        """[N] the action played at the position after each slot's (-1 after a game's last)."""
        return next_actions(self._columns(), self._size, indices)

    def windows(self, indices: np.ndarray, *, unroll_steps: int,
                td_steps: int | np.ndarray | None,
                discount: float, rng: np.random.Generator,
                with_observations: bool = False, num_players: int = 1,
                root_value_mix: float = 0.0,
                bootstrap_values: Callable[[np.ndarray], np.ndarray] | None = None) -> Windows:
        """The K-step unroll windows starting at buffer slots ``indices`` [N].

        Value targets are n-step (``td_steps`` = n, one for all or [N], one per window; None =
        to the end of the game):
        ``G = sum_{j<n} discount^j s_j r_{t+j} + discount^n s_n root_value_{t+n}``, where s_j is
        +1 when the player to move at t + j is the one at t and -1 otherwise. Without a
        bootstrap inside the game it is the stored value to the end: a terminated game adds
        nothing after its last reward, a truncated or resigned one its stored bootstrap. This
        uses the identity ``G_t = G^n_t + discount^n s_n (G_{t+n} - root_value_{t+n})`` on the
        stored values to the end, so ``discount`` must be the one those were computed with.
        ``num_players`` (the game's) gives the point of view of the step after a truncated or
        resigned end. ``root_value_mix`` m makes each target inside the game
        ``(1 - m) G + m root_value`` (``learner.value_target_mix``). ``bootstrap_values``
        maps observations [M, *observation_shape] float32 to their values [M] (for the player
        to move), to bootstrap from in place of the stored root values
        (``muzero.fresh_bootstrap``); None = stored.
        """
        return unroll(self._columns(), indices, unroll_steps=unroll_steps, td_steps=td_steps,
                      discount=discount, rng=rng,
                      observations_at=self._observations_at if with_observations else None,
                      num_players=num_players, root_value_mix=root_value_mix,
                      bootstrap_values_at=(None if bootstrap_values is None else
                                           lambda slots: bootstrap_values(
                                               self._observations_at(slots))))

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

    def update_priorities(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Sets the priorities of slots ``indices`` (e.g. ``Batch.indices``) to ``priorities``.

        A slot overwritten since it was sampled gets the priority meant for its old position;
        with a FIFO window and prompt updates that is rare and harmless."""
        indices, priorities = sampling.checked_priorities(indices, priorities, self._size)
        self._priorities[indices] = priorities
        if len(priorities):
            self._max_priority = max(self._max_priority, float(priorities.max()))
        self._cdf = None

    # --- files ---------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Writes the buffer to ``path`` (an .npz) atomically; returns the path."""
        return file_format.save(self, path)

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
        return file_format.load(cls, path, observation_shape=observation_shape,
                                num_actions=num_actions, repeated_positions=repeated_positions)

    def _restore_counters(self, *, size: int, write_pos: int, total_added: int,
                          games_added: int, max_priority: float) -> None:
        """Sets the ring's counters of a loaded buffer whose columns hold ``size`` positions."""
        self._size, self._write_pos = size, write_pos
        self._total_added = total_added
        self._games_added = games_added
        self._max_priority = max_priority
        if self._repeats is not None:
            self._count(np.arange(size))


def _ring_write(target: np.ndarray, start: int, source: np.ndarray) -> None:
    """Copies ``source`` into ``target`` from slot ``start``, wrapping around (len(source) <= len(target))."""
    first = min(len(source), len(target) - start)
    target[start:start + first] = source[:first]
    target[: len(source) - first] = source[first:]
