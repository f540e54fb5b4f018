"""Repeated positions in a replay buffer: which slots hold the same position, and the mean of
their targets.

Board-game self-play plays the same openings again and again: in connect4 every game starts
from the empty board and most of the first few plies repeat across thousands of games. Each
copy carries one game's outcome (+1, 0 or -1) and one search's visit counts, so each is a
noisy target; their mean over every copy in the buffer is the estimate the network should fit.
Training on that mean is "position averaging" (Prasad's connect4 AlphaZero). With the mean,
sampling may also give every distinct position the same weight instead of weighting it by how
often self-play reached it.

:class:`RepeatIndex` keeps, for each distinct position held, how many slots hold it and the
running sums of their value targets, root values and (over the full-search copies) policy
targets, updated as slots are written and overwritten: a sample's mean costs O(1). A position is
its stored observation, legal mask and player to move, identified by a 128-bit BLAKE2 digest
of their bytes (a collision is not a practical concern at 2^-128 per pair).
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["RepeatIndex"]


class RepeatIndex:
    """Groups of buffer slots that hold the same position, with the sums of their targets.

    Args:
      capacity: the buffer's slots (there are never more groups than slots).
      num_actions: A, the width of a policy target.
    """

    def __init__(self, capacity: int, num_actions: int) -> None:
        self._group_of_key: dict[bytes, int] = {}
        self._key_of_group: list[bytes | None] = []
        self._free: list[int] = []  # groups freed for reuse; new ones are numbered on
        self._capacity = capacity
        self.slot_group = np.full(capacity, -1, dtype=np.int64)  # -1: the slot holds nothing
        # Per group, grown on demand (doubling): memory follows the distinct positions held,
        # not the slots (a wide game's policy sums at a million slots would be gigabytes).
        self.count = np.zeros(0, dtype=np.int64)  # slots per group
        self.full_count = np.zeros(0, dtype=np.int64)  # of which full searches
        self.value_sum = np.zeros(0, dtype=np.float64)
        self.root_value_sum = np.zeros(0, dtype=np.float64)
        self.policy_sum = np.zeros((0, num_actions), dtype=np.float64)

    def __len__(self) -> int:
        """Distinct positions held."""
        return len(self._group_of_key)

    @staticmethod
    def key(observation: np.ndarray, legal_mask: np.ndarray, player: int) -> bytes:
        """The identity of a position: a digest of its stored observation, mask and player."""
        digest = hashlib.blake2b(digest_size=16)
        digest.update(np.ascontiguousarray(observation).tobytes())
        digest.update(np.ascontiguousarray(legal_mask).tobytes())
        digest.update(int(player).to_bytes(1, "little", signed=True))
        return digest.digest()

    def insert(self, slots: np.ndarray, keys: list[bytes], values: np.ndarray,
               root_values: np.ndarray, policies: np.ndarray, full_search: np.ndarray) -> None:
        """Counts the positions now written at ``slots`` [K] (distinct, holding nothing counted):
        their keys [K] and, per slot, the targets as stored."""
        groups = np.empty(len(slots), dtype=np.int64)
        for i, key in enumerate(keys):
            group = self._group_of_key.get(key)
            if group is None:
                group = self._free.pop() if self._free else self._new_group()
                self._group_of_key[key] = group
                self._key_of_group[group] = key
            groups[i] = group
        self.slot_group[slots] = groups
        self._accumulate(groups, 1, values, root_values, policies, full_search)

    def _new_group(self) -> int:
        group = len(self._key_of_group)
        if group == len(self.count):
            size = min(self._capacity, max(1024, 2 * group))
            for name in ("count", "full_count", "value_sum", "root_value_sum", "policy_sum"):
                old = getattr(self, name)
                grown = np.zeros((size,) + old.shape[1:], dtype=old.dtype)
                grown[:group] = old
                setattr(self, name, grown)
        self._key_of_group.append(None)
        return group

    def remove(self, slots: np.ndarray, values: np.ndarray, root_values: np.ndarray,
               policies: np.ndarray, full_search: np.ndarray) -> None:
        """Uncounts the positions at distinct ``slots`` [K] (about to be overwritten or
        changed), given the targets they hold now. Slots that hold nothing counted are skipped."""
        held = self.slot_group[slots] >= 0
        slots = slots[held]
        groups = self.slot_group[slots]
        self._accumulate(groups, -1, values[held], root_values[held], policies[held],
                         full_search[held])
        self.slot_group[slots] = -1
        for group in np.unique(groups[self.count[groups] == 0]):
            # Exact zeros, so that float sums cannot drift across a group's lives.
            self.value_sum[group] = self.root_value_sum[group] = 0.0
            self.policy_sum[group] = 0.0
            del self._group_of_key[self._key_of_group[group]]
            self._key_of_group[group] = None
            self._free.append(int(group))

    def _accumulate(self, groups, sign, values, root_values, policies, full_search) -> None:
        np.add.at(self.count, groups, sign)
        np.add.at(self.value_sum, groups, sign * values.astype(np.float64))
        np.add.at(self.root_value_sum, groups, sign * root_values.astype(np.float64))
        full = full_search.astype(bool)
        np.add.at(self.full_count, groups[full], sign)
        np.add.at(self.policy_sum, groups[full], sign * policies[full].astype(np.float64))

    def means(self, slots: np.ndarray, policies: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For slots [N]: the mean value target [N], root value [N] and policy target [N, A]
        over every held copy of each slot's position, and [N] bool whether any copy had the
        full search (where none did, the slot's own policy, ``policies`` [N, A], stays)."""
        groups = self.slot_group[slots]
        count = self.count[groups]
        full = self.full_count[groups]
        mean_policy = self.policy_sum[groups] / np.maximum(full, 1)[:, None]
        policy = np.where((full > 0)[:, None], mean_policy, policies)
        return ((self.value_sum[groups] / count).astype(np.float32),
                (self.root_value_sum[groups] / count).astype(np.float32),
                policy.astype(np.float32), full > 0)

    def copies(self, slots: np.ndarray) -> np.ndarray:
        """[N] how many held slots share each slot's position."""
        return self.count[self.slot_group[slots]]
