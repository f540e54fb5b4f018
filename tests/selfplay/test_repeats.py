"""Repeated positions in the replay buffer: mean targets over every held copy (checked against a
brute-force oracle through overwrites and reanalysis), uniform draws over distinct positions,
the index rebuilt on load, and the config's checks."""

from __future__ import annotations

import numpy as np
import pytest

from selfplay.config import ConfigError, load_config
from selfplay.replay import RepeatIndex, ReplayBuffer

OBS = (2, 2)
A = 3


def _random_games(rng, games: int, distinct: int = 5):
    """Games whose positions come from a few distinct ones (observation k filled with k, its
    mask and player fixed by k), with random targets: many repeats, as in self-play."""
    lengths = rng.integers(1, 6, size=games)
    t = int(lengths.sum())
    kinds = rng.integers(0, distinct, size=t)
    obs = np.broadcast_to(kinds[:, None, None].astype(np.float32), (t, *OBS)).copy()
    legal = np.ones((t, A), dtype=bool)
    legal[kinds % 2 == 1, 2] = False
    policies = rng.dirichlet(np.ones(A), size=t).astype(np.float32) * legal
    policies /= policies.sum(axis=1, keepdims=True)
    values = rng.choice([-1.0, 0.0, 1.0], size=t).astype(np.float32)
    root_values = rng.uniform(-1, 1, size=t).astype(np.float32)
    full = rng.random(t) < 0.6
    return dict(observations=obs, legal_masks=legal, policies=policies, values=values,
                players=(kinds % 3 == 0).astype(np.int8), game_lengths=lengths,
                root_values=root_values, full_search=full)


def _oracle(buffer: ReplayBuffer, slots: np.ndarray):
    """The mean targets of each slot's position over the held slots, computed from scratch."""
    held = np.arange(len(buffer))
    obs, legal = buffer._observations[held], buffer._legal_masks[held]
    players = buffer._players[held]
    values, roots, policies, full = [], [], [], []
    for s in slots:
        same = ((obs == buffer._observations[s]).all(axis=(1, 2))
                & (legal == buffer._legal_masks[s]).all(axis=1) & (players == buffer._players[s]))
        values.append(buffer._values[held][same].mean())
        roots.append(buffer._root_values[held][same].mean())
        searched = same & buffer._full_search[held]
        full.append(searched.any())
        policies.append(buffer._policies[held][searched].mean(axis=0) if searched.any()
                        else buffer._policies[s])
    return np.array(values), np.array(roots), np.array(policies), np.array(full)


def _check_against_oracle(buffer: ReplayBuffer, rng) -> None:
    batch = buffer.sample(64, rng)
    values, roots, policies, full = _oracle(buffer, batch.indices)
    np.testing.assert_allclose(batch.values, values, atol=1e-6)
    np.testing.assert_allclose(batch.root_values, roots, atol=1e-6)
    np.testing.assert_allclose(batch.policies, policies, atol=1e-6)
    np.testing.assert_array_equal(batch.full_search, full)


@pytest.mark.parametrize("mode", ["averaged", "unique"])
def test_sampled_targets_are_the_means_over_every_held_copy_through_overwrites_and_reanalysis(mode):
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(40, OBS, A, repeated_positions=mode)
    for round_ in range(30):  # the ring wraps many times: overwritten copies must leave
        buffer.add(**_random_games(rng, int(rng.integers(1, 4))))
        _check_against_oracle(buffer, rng)
        if round_ % 3 == 2:  # reanalysis rewrites some targets (a slot may come twice)
            batch = buffer.sample(10, rng)
            policies = rng.dirichlet(np.ones(A), size=10).astype(np.float32)
            buffer.update_targets(batch.indices, batch.game_ids, policies=policies,
                                  root_values=rng.uniform(-1, 1, size=10))
            _check_against_oracle(buffer, rng)
    assert len(buffer._repeats) <= 5
    assert buffer._repeats.count[buffer._repeats.slot_group[: len(buffer)]].min() >= 1


def test_apart_keeps_each_copys_own_targets():
    rng = np.random.default_rng(1)
    buffer = ReplayBuffer(40, OBS, A)
    buffer.add(**_random_games(rng, 8))
    batch = buffer.sample(64, rng)
    np.testing.assert_array_equal(batch.values, buffer._values[batch.indices])
    np.testing.assert_array_equal(batch.policies, buffer._policies[batch.indices])


def test_a_one_off_position_keeps_its_targets_and_a_fast_search_copy_borrows_the_full_ones():
    buffer = ReplayBuffer(10, OBS, A, repeated_positions="averaged")
    legal = np.ones((2, A), dtype=bool)
    same = np.zeros((2, *OBS), dtype=np.float32)
    # Two copies of one position: the first a fast search (no policy target), the second full.
    buffer.add(same, legal, np.array([[1, 0, 0], [0, 1, 0]], np.float32), np.array([1.0, -1.0]),
               np.zeros(2), game_lengths=[1, 1], full_search=np.array([False, True]))
    alone = np.ones((1, *OBS), dtype=np.float32)
    buffer.add(alone, legal[:1], np.array([[0, 0, 1]], np.float32), np.array([0.5]), np.zeros(1),
               full_search=np.array([False]))
    batch = buffer.sample(50, np.random.default_rng(0))
    first = batch.indices == 0
    np.testing.assert_allclose(batch.values[batch.indices < 2], 0.0)
    np.testing.assert_allclose(batch.policies[first], [[0, 1, 0]] * first.sum())
    assert batch.full_search[batch.indices < 2].all()
    third = batch.indices == 2
    assert third.any() and not batch.full_search[third].any()
    np.testing.assert_allclose(batch.values[third], 0.5)
    np.testing.assert_allclose(batch.policies[third], [[0, 0, 1]] * third.sum())


def test_unique_draws_every_distinct_position_equally_often():
    buffer = ReplayBuffer(100, OBS, A, repeated_positions="unique")
    kinds = np.array([0] * 70 + [1] * 20 + [2] * 9 + [3])  # one position held 70 times, one once
    obs = np.broadcast_to(kinds[:, None, None].astype(np.float32), (100, *OBS)).copy()
    buffer.add(obs, np.ones((100, A), bool), np.full((100, A), 1 / A, np.float32),
               np.zeros(100), np.zeros(100), game_lengths=[1] * 100)
    batch = buffer.sample(40_000, np.random.default_rng(0))
    shares = np.bincount(kinds[batch.indices], minlength=4) / 40_000
    np.testing.assert_allclose(shares, 0.25, atol=0.01)
    np.testing.assert_allclose(batch.probabilities, 1 / (4 * np.array([70, 20, 9, 1])[kinds[batch.indices]]))
    averaged = ReplayBuffer(100, OBS, A, repeated_positions="averaged")
    averaged.add(obs, np.ones((100, A), bool), np.full((100, A), 1 / A, np.float32),
                 np.zeros(100), np.zeros(100), game_lengths=[1] * 100)
    shares = np.bincount(kinds[averaged.sample(40_000, np.random.default_rng(0)).indices]) / 40_000
    np.testing.assert_allclose(shares, [0.7, 0.2, 0.09, 0.01], atol=0.01)  # as often as held


def test_the_index_is_rebuilt_on_load_and_the_setting_is_the_runs(tmp_path):
    rng = np.random.default_rng(2)
    buffer = ReplayBuffer(30, OBS, A, repeated_positions="averaged")
    for _ in range(12):
        buffer.add(**_random_games(rng, 2))
    path = buffer.save(tmp_path / "replay.npz")
    loaded = ReplayBuffer.load(path, repeated_positions="averaged")
    _check_against_oracle(loaded, np.random.default_rng(3))
    assert len(loaded._repeats) == len(buffer._repeats)
    plain = ReplayBuffer.load(path)  # the same file read apart: each copy its own targets
    batch = plain.sample(20, rng)
    np.testing.assert_array_equal(batch.values, plain._values[batch.indices])


def test_the_index_grows_with_the_distinct_positions_not_the_slots():
    rng = np.random.default_rng(3)
    index = RepeatIndex(capacity=1_000_000, num_actions=A)
    keys = [bytes([k % 256, k // 256]) for k in range(3000)]

    def write(slots, kinds):
        values = kinds.astype(np.float64) / 3000
        policies = rng.dirichlet(np.ones(A), size=len(slots))
        index.insert(slots, [keys[k] for k in kinds], values, values, policies,
                     np.ones(len(slots), dtype=bool))
        return values, policies

    # 5,000 slots over 3 positions: one small allocation, not a million rows.
    v3, p3 = write(np.arange(5000), np.arange(5000) % 3)
    assert len(index) == 3 and len(index.count) == 1024
    # 2,500 more distinct positions: grown past the first allocation, sums carried over.
    write(np.arange(5000, 7500), np.arange(3, 2503))
    assert len(index) == 2503 and len(index.count) == 4096
    means = index.means(np.arange(3), np.zeros((3, A)))
    np.testing.assert_allclose(means[0], [v3[k::3].mean() for k in range(3)], rtol=1e-6)
    np.testing.assert_allclose(means[2], [p3[k::3].mean(axis=0) for k in range(3)], rtol=1e-6)
    # Freed groups are reused before new ones are numbered.
    index.remove(np.arange(5000, 7500), np.zeros(2500), np.zeros(2500), np.zeros((2500, A)),
                 np.ones(2500, dtype=bool))
    write(np.arange(5000, 7000), np.arange(500, 2500))
    assert len(index) == 2003 and len(index._key_of_group) == 2503
    assert index.copies(np.array([0, 5000])).tolist() == [1667, 1]


def test_bad_combinations_are_refused():
    with pytest.raises(ValueError, match="repeated_positions must be one of apart, averaged, unique"):
        ReplayBuffer(10, OBS, A, repeated_positions="merged")
    with pytest.raises(ValueError, match="cannot be combined with prioritized"):
        ReplayBuffer(10, OBS, A, prioritized=True, repeated_positions="unique")
    with pytest.raises(ValueError, match="not frame stacks"):
        ReplayBuffer(10, (4, 2, 2), A, observation_dtype=np.uint8, frame_stack=4,
                     repeated_positions="averaged")
    with pytest.raises(ConfigError, match="with run.algorithm = 'muzero' use 'apart'"):
        load_config("tictactoe", None, ["run.algorithm=muzero", "buffer.repeated_positions=averaged"])
    with pytest.raises(ConfigError, match="cannot be combined with buffer.prioritized"):
        load_config("tictactoe", None, ["buffer.prioritized=true", "buffer.repeated_positions=unique"])
    with pytest.raises(ConfigError, match="buffer.repeated_positions must be one of"):
        load_config("tictactoe", None, ["buffer.repeated_positions=merged"])
