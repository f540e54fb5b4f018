"""Replay buffer: FIFO window in positions, sampling distributions, save/load, bad files."""

from __future__ import annotations

import numpy as np
import pytest

from selfplay.replay import Batch, ReplayBuffer, ReplayError

OBS = (2, 3)
A = 4


def _game(game: int, length: int):
    """A game whose observations encode (game, move): obs[t] is filled with 100 * game + t."""
    moves = np.arange(length)
    obs = np.broadcast_to((100 * game + moves).astype(np.float32)[:, None, None], (length, *OBS)).copy()
    legal = np.zeros((length, A), dtype=bool)
    legal[:, (game + moves) % A] = True
    legal[:, 0] = True
    policies = legal / legal.sum(axis=1, keepdims=True)
    values = np.where(moves % 2 == 0, 1.0, -1.0).astype(np.float32) * (game % 2 * 2 - 1)
    players = moves % 2
    return obs, legal, policies, values, players


def _contents(buffer: ReplayBuffer) -> set[tuple[int, int]]:
    """(game id, move index) of every held position, read through a large sample."""
    batch = buffer.sample(100 * buffer.capacity, np.random.default_rng(0))
    pairs = set(zip(batch.game_ids.tolist(), batch.move_indices.tolist()))
    np.testing.assert_array_equal(batch.observations[:, 0, 0], 100 * batch.game_ids + batch.move_indices)
    return pairs


def test_fifo_window_in_positions():
    buffer = ReplayBuffer(10, OBS, A)
    assert len(buffer) == 0 and buffer.total_added == 0
    assert buffer.add_game(*_game(0, 4)) == 0
    assert buffer.add_game(*_game(1, 3)) == 1
    assert len(buffer) == 7
    assert buffer.add_game(*_game(2, 5)) == 2  # 12 positions: the two oldest are gone
    assert len(buffer) == 10 and buffer.total_added == 12 and buffer.games_added == 3
    expected = {(0, 2), (0, 3)} | {(1, t) for t in range(3)} | {(2, t) for t in range(5)}
    assert _contents(buffer) == expected
    buffer.add_game(*_game(3, 3))  # wraps again: game 0 and the first move of game 1 go
    assert _contents(buffer) == {(1, 1), (1, 2), (3, 0), (3, 1), (3, 2)} | {(2, t) for t in range(5)}


def test_game_longer_than_capacity_keeps_its_last_positions():
    buffer = ReplayBuffer(4, OBS, A)
    buffer.add_game(*_game(0, 3))
    buffer.add_game(*_game(1, 9))
    assert len(buffer) == 4 and buffer.total_added == 12
    assert _contents(buffer) == {(1, t) for t in range(5, 9)}
    buffer.add_game(*_game(2, 1))  # and the ring stays consistent afterwards
    assert _contents(buffer) == {(1, 6), (1, 7), (1, 8), (2, 0)}


def test_many_games_in_one_call():
    buffer = ReplayBuffer(100, OBS, A)
    buffer.add_game(*_game(0, 2))
    games = [_game(g, n) for g, n in [(1, 3), (2, 1), (3, 4)]]
    arrays = [np.concatenate(column) for column in zip(*games)]
    ids = buffer.add(*arrays, game_lengths=[3, 1, 4])
    np.testing.assert_array_equal(ids, [1, 2, 3])
    assert buffer.games_added == 4 and len(buffer) == 10
    assert _contents(buffer) == {(0, 0), (0, 1), (1, 0), (1, 1), (1, 2), (2, 0)} | {(3, t) for t in range(4)}


def test_batch_contents_and_shapes():
    buffer = ReplayBuffer(50, OBS, A)
    obs, legal, policies, values, players = _game(5, 6)
    buffer.add_game(obs, legal, policies, values, players)
    batch = buffer.sample(32, np.random.default_rng(1))
    assert isinstance(batch, Batch)
    assert batch.observations.shape == (32, *OBS) and batch.observations.dtype == np.float32
    assert batch.legal_masks.shape == (32, A) and batch.legal_masks.dtype == bool
    assert batch.policies.shape == (32, A) and batch.policies.dtype == np.float32
    assert batch.values.shape == batch.players.shape == batch.game_ids.shape == (32,)
    t = batch.move_indices
    np.testing.assert_array_equal(batch.legal_masks, legal[t])
    np.testing.assert_allclose(batch.policies, policies[t])
    np.testing.assert_array_equal(batch.values, values[t])
    np.testing.assert_array_equal(batch.players, players[t])
    np.testing.assert_allclose(batch.probabilities, 1 / 6)


def test_uniform_sampling_is_uniform_and_seeded():
    buffer = ReplayBuffer(8, OBS, A)
    buffer.add_game(*_game(0, 5))
    batch = buffer.sample(50_000, np.random.default_rng(7))
    frequencies = np.bincount(batch.indices, minlength=8) / 50_000
    np.testing.assert_allclose(frequencies[:5], 0.2, atol=0.01)
    assert frequencies[5:].sum() == 0  # never an empty slot
    again = buffer.sample(50_000, np.random.default_rng(7))
    np.testing.assert_array_equal(batch.indices, again.indices)


def test_prioritized_sampling_follows_priorities():
    buffer = ReplayBuffer(8, OBS, A, prioritized=True, priority_exponent=1.0)
    buffer.add_game(*_game(0, 4), priorities=np.array([1.0, 2.0, 3.0, 0.0]))
    batch = buffer.sample(60_000, np.random.default_rng(3))
    frequencies = np.bincount(batch.indices, minlength=4) / 60_000
    np.testing.assert_allclose(frequencies, [1 / 6, 2 / 6, 3 / 6, 0.0], atol=0.01)
    np.testing.assert_allclose(batch.probabilities, np.array([1, 2, 3, 0])[batch.indices] / 6)
    np.testing.assert_array_equal(batch.indices, buffer.sample(60_000, np.random.default_rng(3)).indices)

    buffer.update_priorities(np.array([0, 3]), np.array([4.0, 6.0]))  # now 4, 2, 3, 6
    frequencies = np.bincount(buffer.sample(60_000, np.random.default_rng(4)).indices, minlength=4) / 60_000
    np.testing.assert_allclose(frequencies, np.array([4, 2, 3, 6]) / 15, atol=0.01)

    buffer.add_game(*_game(1, 1))  # a new position gets the largest priority seen (6)
    batch = buffer.sample(10, np.random.default_rng(0))
    np.testing.assert_allclose(batch.probabilities, np.array([4, 2, 3, 6, 6])[batch.indices] / 21)


def test_priority_exponent():
    buffer = ReplayBuffer(4, OBS, A, prioritized=True, priority_exponent=0.5)
    buffer.add_game(*_game(0, 2), priorities=np.array([1.0, 9.0]))  # weights 1 and 3
    frequencies = np.bincount(buffer.sample(40_000, np.random.default_rng(5)).indices, minlength=2) / 40_000
    np.testing.assert_allclose(frequencies, [0.25, 0.75], atol=0.01)
    flat = ReplayBuffer(4, OBS, A, prioritized=True, priority_exponent=0.0)
    flat.add_game(*_game(0, 2), priorities=np.array([1.0, 9.0]))
    np.testing.assert_allclose(flat.sample(5, np.random.default_rng(0)).probabilities, 0.5)


def test_bad_positions_and_priorities():
    buffer = ReplayBuffer(10, OBS, A, prioritized=True)
    obs, legal, policies, values, players = _game(0, 3)
    with pytest.raises(ReplayError, match=r"observations must have shape \[3, 2, 3\]"):
        buffer.add_game(obs[:, :1], legal, policies, values, players)
    with pytest.raises(ReplayError, match="legal_masks must have shape"):
        buffer.add_game(obs, legal[:2], policies, values, players)
    with pytest.raises(ReplayError, match="must be bool"):
        buffer.add_game(obs, legal.astype(np.float32), policies, values, players)
    with pytest.raises(ReplayError, match="sum to 3"):
        buffer.add(obs, legal, policies, values, players, game_lengths=[1, 1])
    with pytest.raises(ReplayError, match="T >= 1"):
        buffer.add_game(obs[:0], legal[:0], policies[:0], values[:0], players[:0])
    with pytest.raises(ReplayError, match="finite"):
        buffer.add_game(obs, legal, policies, values * np.nan, players)
    with pytest.raises(ReplayError, match="empty"):
        buffer.sample(1, np.random.default_rng(0))
    assert len(buffer) == 0  # nothing half-added
    buffer.add_game(obs, legal, policies, values, players)
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        buffer.update_priorities(np.array([3]), np.array([1.0]))
    with pytest.raises(ValueError, match=">= 0"):
        buffer.update_priorities(np.array([0]), np.array([-1.0]))
    buffer.update_priorities(np.arange(3), np.zeros(3))
    with pytest.raises(ReplayError, match="every priority is zero"):
        buffer.sample(1, np.random.default_rng(0))


def test_compact_observation_dtype():
    buffer = ReplayBuffer(10, OBS, A, observation_dtype=np.uint8)
    buffer.add_game(*_game(1, 3))
    batch = buffer.sample(8, np.random.default_rng(0))
    assert batch.observations.dtype == np.float32
    np.testing.assert_array_equal(batch.observations[:, 0, 0], 100 + batch.move_indices)
    obs, *rest = _game(0, 2)
    with pytest.raises(ReplayError, match="not exactly representable as uint8"):
        buffer.add_game(obs + 0.5, *rest)


@pytest.mark.parametrize("prioritized", [False, True])
def test_save_load_round_trip(tmp_path, prioritized):
    buffer = ReplayBuffer(10, OBS, A, prioritized=prioritized, priority_exponent=0.7,
                          observation_dtype=np.float16)
    for g, n in [(0, 4), (1, 5), (2, 3)]:  # 12 positions: wrapped, write position 2
        buffer.add_game(*_game(g, n), priorities=np.arange(1.0, n + 1))
    path = buffer.save(tmp_path / "sub" / "replay.npz")
    assert path == tmp_path / "sub" / "replay.npz"
    assert [p.name for p in path.parent.iterdir()] == ["replay.npz"]  # no temporary file left
    loaded = ReplayBuffer.load(path, observation_shape=OBS, num_actions=A)
    assert (len(loaded), loaded.total_added, loaded.games_added) == (10, 12, 3)
    assert (loaded.capacity, loaded.prioritized, loaded.priority_exponent) == (10, prioritized, 0.7)
    assert loaded.observation_dtype == np.float16
    # the same future: adding and sampling give identical results in both
    for b in (buffer, loaded):
        b.add_game(*_game(3, 2))
    one, two = buffer.sample(64, np.random.default_rng(9)), loaded.sample(64, np.random.default_rng(9))
    for name in Batch.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    assert _contents(loaded) == _contents(buffer)


def test_save_of_a_partly_filled_buffer(tmp_path):
    buffer = ReplayBuffer(1000, OBS, A)
    buffer.add_game(*_game(0, 3))
    loaded = ReplayBuffer.load(buffer.save(tmp_path / "r.npz"))
    loaded.add_game(*_game(1, 2))
    assert len(loaded) == 5 and _contents(loaded) == {(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)}


def test_bad_files(tmp_path):
    with pytest.raises(ReplayError, match="not found"):
        ReplayBuffer.load(tmp_path / "missing.npz")
    buffer = ReplayBuffer(10, OBS, A)
    buffer.add_game(*_game(0, 4))
    good = buffer.save(tmp_path / "good.npz")
    with pytest.raises(ReplayError, match=r"shape \(2, 3\), expected \(3, 3\)"):
        ReplayBuffer.load(good, observation_shape=(3, 3))
    with pytest.raises(ReplayError, match="4 actions per position, expected 9"):
        ReplayBuffer.load(good, num_actions=9)

    data = good.read_bytes()
    cases = {
        "truncated.npz": data[: len(data) // 2],
        "garbage.npz": b"not an npz file" * 20,
        "empty.npz": b"",
        "damaged.npz": data[:300] + bytes(400) + data[700:],
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ReplayError) as info:
            ReplayBuffer.load(tmp_path / name)
        assert name in str(info.value) and "\n" not in str(info.value)

    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ReplayError, match="not a zeroplay replay buffer"):
        ReplayBuffer.load(other)
    arrays = dict(np.load(good))
    arrays["policies"] = arrays["policies"][:, :2]
    np.savez(tmp_path / "bad_array.npz", **arrays)
    with pytest.raises(ReplayError, match="policies is float32"):
        ReplayBuffer.load(tmp_path / "bad_array.npz")


def test_stacked_frames_are_stored_once_and_rebuilt_with_the_first_repeated(tmp_path):
    """Atari-style observations (the last F frames): the buffer keeps one uint8 frame per
    position and rebuilds each stack from its game's frames, the first repeated before it."""
    frames = 4
    buffer = ReplayBuffer(7, (frames, 2, 2), A, observation_dtype=np.uint8, frame_stack=frames)
    assert buffer._observations.shape == (7, 2, 2)  # one frame per position, not four

    def game(first, length):
        pixels = (first + np.arange(length, dtype=np.uint8))[:, None, None]
        obs = np.broadcast_to(pixels, (length, 2, 2)).copy()
        legal = np.ones((length, A), bool)
        return obs, legal, legal / A, np.zeros(length), np.zeros(length, np.int64)

    buffer.add_game(*game(10, 3))
    buffer.add_game(*game(50, 6))  # 9 positions in 7 slots: game 0's first two are gone
    batch = buffer.sample(200, np.random.default_rng(0))
    for obs, gid, move in zip(batch.observations, batch.game_ids, batch.move_indices):
        first = 10 if gid == 0 else 50
        oldest_held = 12 if gid == 0 else 50  # game 0 keeps only its last frame
        expected = [max(first + move - j, oldest_held) for j in (3, 2, 1, 0)]
        np.testing.assert_allclose(obs[:, 0, 0] * 255, expected, atol=1e-4)
    assert batch.observations.dtype == np.float32 and batch.observations.max() <= 1.0
    w = buffer.windows(np.array([3]), unroll_steps=2, td_steps=None, discount=1.0,
                       rng=np.random.default_rng(0), with_observations=True)
    np.testing.assert_allclose(w.observations[0, 1, :, 0, 0] * 255, [50, 50, 50, 51], atol=1e-4)
    loaded = ReplayBuffer.load(buffer.save(tmp_path / "frames.npz"))
    assert loaded.frame_stack == frames
    np.testing.assert_array_equal(loaded.sample(50, np.random.default_rng(1)).observations,
                                  buffer.sample(50, np.random.default_rng(1)).observations)
    with pytest.raises(ValueError, match="frame_stack 4 needs"):
        ReplayBuffer(7, (frames, 2, 2), A, frame_stack=frames)  # float32 frames


def test_the_package_names_its_public_face_and_the_old_path_still_imports():
    import selfplay.replay
    import selfplay.replay.buffer

    assert selfplay.replay.buffer.ReplayBuffer is selfplay.replay.ReplayBuffer is ReplayBuffer
    assert set(selfplay.replay.__all__) >= {"Batch", "ReplayBuffer", "ReplayError", "Windows"}
    assert all(hasattr(selfplay.replay, name) for name in selfplay.replay.__all__)


def test_the_column_table_is_what_a_buffer_allocates_and_saves(tmp_path):
    from selfplay.replay.columns import COLUMNS

    buffer = ReplayBuffer(6, OBS, A, observation_dtype=np.uint8)
    assert buffer.nbytes == sum(6 * np.prod(c.row_shape(buffer._facts), dtype=int)
                                * c.dtype_for(buffer._facts).itemsize for c in COLUMNS)
    buffer.add_game(*_game(0, 3))  # no actions, rewards or flags given: each column's fill
    assert buffer._actions[:3].tolist() == [-1] * 3 and buffer._full_search[:3].all()
    with np.load(buffer.save(tmp_path / "r.npz")) as data:
        assert data.files == ["meta", *(c.name for c in COLUMNS)]


def test_end_fraction_draws_that_share_from_the_last_moves_of_terminated_games():
    """muzero.end_window_fraction's draws: games of 8 (terminated), 6 (truncated) and 5
    (terminated) moves; with end_moves 2 the "ends" are game 0's moves 6, 7 and game 2's 3, 4
    (not game 1's: its episode went on)."""
    buffer = ReplayBuffer(100, OBS, A)
    games = [_game(g, n) for g, n in enumerate((8, 6, 5))]
    buffer.add(*(np.concatenate(parts) for parts in zip(*games)), game_lengths=[8, 6, 5],
               ends=["terminated", "truncated", "terminated"])
    batch = buffer.sample(20000, np.random.default_rng(0), end_fraction=0.5, end_moves=2)
    pairs = list(zip(batch.game_ids.tolist(), batch.move_indices.tolist()))
    ends = {(0, 6), (0, 7), (2, 3), (2, 4)}
    near = np.array([p in ends for p in pairs])
    assert near.mean() == pytest.approx(0.5 + 0.5 * 4 / 19, abs=0.01)
    # the chances given are the mixture's: (1 - f) / size, plus f / |ends| near an end
    np.testing.assert_allclose(batch.probabilities, np.where(near, 0.5 / 19 + 0.5 / 4, 0.5 / 19))
    assert {(1, 4), (1, 5)} <= set(pairs)  # game 1's last moves only among the uniform draws
    share_game1_end = np.mean([p in {(1, 4), (1, 5)} for p in pairs])
    assert share_game1_end == pytest.approx(0.5 * 2 / 19, abs=0.01)
    # no terminated game: uniform
    open_only = ReplayBuffer(100, OBS, A)
    open_only.add(*_game(0, 4), ends=["truncated"])
    open_only.add(*_game(1, 3), ends=["resigned"])
    flat = open_only.sample(10, np.random.default_rng(0), end_fraction=0.5, end_moves=2)
    np.testing.assert_allclose(flat.probabilities, 1 / 7)
    prioritized = ReplayBuffer(100, OBS, A, prioritized=True)
    prioritized.add_game(*_game(0, 4))
    with pytest.raises(ValueError, match="end_fraction"):
        prioritized.sample(4, np.random.default_rng(0), end_fraction=0.5, end_moves=2)
