"""Target construction on small hand-built trajectories: n-step returns, bootstrap at truncation
and not at termination, two-player signs, absorbing steps past the end, AlphaZero's z as the
case K = 0, n = to the end, and the reanalyze write-back."""

import dataclasses

import numpy as np
import pytest

from selfplay.replay import ReplayBuffer
from selfplay.trajectory import Trajectory

A = 3
GAMMA = 0.5


def _trajectory(rewards, root_values, players, end="terminated", final_value=0.0, returns=None):
    t = len(rewards)
    return Trajectory(
        observations=np.arange(t, dtype=np.float32)[:, None] + 100.0,
        legal_masks=np.ones((t, A), bool), actions=np.arange(t, dtype=np.int64) % A,
        rewards=np.asarray(rewards, np.float32), discounts=np.full(t, GAMMA, np.float32),
        players=np.asarray(players, np.int64),
        policies=np.tile(np.eye(A, dtype=np.float32), (t // A + 1, 1))[:t],
        root_values=np.asarray(root_values, np.float32),
        returns=np.zeros(2) if returns is None else np.asarray(returns, np.float64),
        end=end, final_value=final_value)


def _windows(trajectory, *, discount, unroll_steps, td_steps, first=None):
    """Windows from every position of the trajectory (the only game in the buffer)."""
    buffer = ReplayBuffer(64, (1,), A)
    if first is not None:  # an earlier game, so the trajectory's slots do not start at 0
        buffer.add_trajectory(first, discount=discount)
    start = len(buffer)
    buffer.add_trajectory(trajectory, discount=discount)
    slots = np.arange(start, start + len(trajectory))
    return buffer.windows(slots, unroll_steps=unroll_steps, td_steps=td_steps, discount=discount,
                          rng=np.random.default_rng(0), with_observations=True)


SINGLE = dict(rewards=[1, 2, 3, 4], root_values=[10, 20, 30, 40], players=[0, 0, 0, 0])


def test_values_to_the_end_of_a_terminated_episode_are_discounted_returns():
    # G3 = 4, G2 = 3 + 0.5 * 4 = 5, G1 = 2 + 0.5 * 5 = 4.5, G0 = 1 + 0.5 * 4.5 = 3.25
    np.testing.assert_allclose(_trajectory(**SINGLE).values_to_end(GAMMA), [3.25, 4.5, 5, 4], atol=1e-6)


def test_n_step_targets_bootstrap_from_the_stored_root_value():
    w = _windows(_trajectory(**SINGLE), discount=GAMMA, unroll_steps=0, td_steps=2)
    # t0: 1 + 0.5 * 2 + 0.25 * root[2] = 9.5; t1: 2 + 0.5 * 3 + 0.25 * root[3] = 13.5;
    # t2, t3: the bootstrap would lie past the end of a terminated episode: returns only.
    np.testing.assert_allclose(w.values[:, 0], [9.5, 13.5, 5, 4], atol=1e-6)


def test_a_fresh_bootstrap_replaces_the_stored_root_value_at_the_bootstrap_position():
    """muzero.fresh_bootstrap: the same targets with the values asked for in place of the
    stored root values, asked once for the distinct bootstrap positions inside the game. The
    observation of position t is 100 + t; the fresh value of an observation o is -o."""
    asked = []

    def fresh(observations):
        asked.append(observations[:, 0].copy())
        return -observations[:, 0]

    trajectory = _trajectory(**SINGLE)
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(trajectory, discount=GAMMA)
    w = buffer.windows(np.arange(4), unroll_steps=1, td_steps=2, discount=GAMMA,
                       rng=np.random.default_rng(0), bootstrap_values=fresh)
    # t0: 1 + 0.5 * 2 + 0.25 * (-102) = -23.5; t1: 2 + 0.5 * 3 + 0.25 * (-103) = -22.25;
    # t2, t3: no bootstrap inside the game, the returns 5 and 4, as with stored values.
    np.testing.assert_allclose(w.values[:, 0], [-23.5, -22.25, 5, 4], atol=1e-6)
    np.testing.assert_allclose(w.values[:, 1], [-22.25, 5, 4, 0], atol=1e-6)
    assert len(asked) == 1 and sorted(asked[0]) == [102.0, 103.0]
    stored = buffer.windows(np.arange(4), unroll_steps=1, td_steps=2, discount=GAMMA,
                            rng=np.random.default_rng(0))
    np.testing.assert_allclose(stored.values[:, 0], [9.5, 13.5, 5, 4], atol=1e-6)


def test_muzero_batches_bootstrap_from_the_nets_values_in_eval_mode_under_fresh_bootstrap():
    import torch

    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    import games

    class ValueOfObservation(torch.nn.Module):
        """Stands in for a MuZero net: its value of an observation o is 2 o in eval mode."""

        def __init__(self):
            super().__init__()
            self.scale = torch.nn.Parameter(torch.tensor(2.0))
            self.modes = []

        def initial_inference(self, observations):
            self.modes.append(self.training)
            return type("Out", (), {"value_scalar": self.scale * observations[:, 0]})()

    trajectory = _trajectory(**SINGLE)
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(trajectory, discount=GAMMA)
    sample = buffer.sample(64, np.random.default_rng(0))
    game = games.make("gym:CartPole-v1")
    game.discount = GAMMA  # the discount the stored values were computed with
    net = ValueOfObservation().train()
    config = load_config("gym:CartPole-v1", None, ["muzero.unroll_steps=0", "muzero.td_steps=2",
                                                   "muzero.fresh_bootstrap=true"],
                         algorithm="muzero")
    batch = muzero.make_batch(buffer, sample, np.random.default_rng(0), game=game,
                              config=config, net=net)
    # t0: 1 + 0.5 * 2 + 0.25 * 2 * 102 = 53; t1: 2 + 1.5 + 0.25 * 206 = 55; t2, t3 as stored
    expected = np.array([53.0, 55.0, 5.0, 4.0])
    np.testing.assert_allclose(batch.values[:, 0], expected[sample.move_indices], atol=1e-4)
    assert net.modes == [False] and net.training  # evaluated in eval mode, then restored
    from selfplay.errors import ConfigError
    with pytest.raises(ConfigError, match="fresh_bootstrap = true refreshes the n-step bootstrap"):
        load_config("tictactoe", None, ["muzero.fresh_bootstrap=true"], algorithm="muzero")


def test_each_window_may_take_its_own_n():
    """EfficientZero's off-policy correction gives each sample its own n: window i's targets are
    those of a run with n = td_steps[i] (hand-computed above: n = 2 gives 9.5 and 13.5)."""
    trajectory = _trajectory(**SINGLE)
    w = _windows(trajectory, discount=GAMMA, unroll_steps=1, td_steps=np.array([2, 1, 2, 1]))
    for n in (1, 2):
        alone = _windows(trajectory, discount=GAMMA, unroll_steps=1, td_steps=n)
        rows = [0, 2] if n == 2 else [1, 3]
        np.testing.assert_allclose(w.values[rows], alone.values[rows], atol=1e-6)
    # t1 at n = 1: 2 + 0.5 * root[2] = 17
    assert w.values[1, 0] == pytest.approx(17.0)
    with pytest.raises(ValueError, match="td_steps"):
        _windows(trajectory, discount=GAMMA, unroll_steps=1, td_steps=np.array([2, 0, 2, 1]))
    with pytest.raises(ValueError, match="td_steps"):
        _windows(trajectory, discount=GAMMA, unroll_steps=1, td_steps=np.array([2, 2]))


def test_older_samples_bootstrap_sooner_under_the_off_policy_correction():
    from selfplay.algorithms.muzero import td_steps_by_age
    from selfplay.config import load_config

    def config(*overrides):
        return load_config("gym:CartPole-v1", None, list(overrides), algorithm="muzero").muzero

    ages = np.array([0, 99, 100, 250, 10_000])
    assert td_steps_by_age(config("muzero.td_steps=5"), ages) == 5  # off: one n for all
    np.testing.assert_array_equal(
        td_steps_by_age(config("muzero.td_steps=5", "muzero.td_steps_age_positions=100"), ages),
        [5, 5, 4, 3, 1])
    # the ages come from the ring: 0 for the newest position, across the wrap
    buffer = ReplayBuffer(4, (1,), A)
    buffer.add_trajectory(_trajectory(**SINGLE), discount=GAMMA)
    buffer.add_trajectory(dataclasses.replace(_trajectory(**SINGLE), end="terminated"),
                          discount=GAMMA)  # 8 positions into 4 slots: slot 3 is the newest
    np.testing.assert_array_equal(buffer.ages(np.array([3, 2, 1, 0])), [0, 1, 2, 3])
    with pytest.raises(Exception, match="td_steps_age_positions"):
        load_config("connect4", None, ["muzero.td_steps_age_positions=100"], algorithm="muzero")


def test_a_truncated_episode_bootstraps_and_a_terminated_one_does_not():
    truncated = _trajectory(**SINGLE, end="truncated", final_value=8.0)
    # G3 = 4 + 0.5 * 8 = 8, G2 = 3 + 0.5 * 8 = 7, G1 = 2 + 3.5 = 5.5, G0 = 1 + 2.75 = 3.75
    np.testing.assert_allclose(truncated.values_to_end(GAMMA), [3.75, 5.5, 7, 8], atol=1e-6)
    w = _windows(truncated, discount=GAMMA, unroll_steps=1, td_steps=2)
    np.testing.assert_allclose(w.values[:, 0], [9.5, 13.5, 7, 8], atol=1e-6)
    # the step past the end of a truncated episode is worth its bootstrap, 8
    np.testing.assert_allclose(w.values[3], [8, 8], atol=1e-6)
    terminated = _windows(_trajectory(**SINGLE), discount=GAMMA, unroll_steps=1, td_steps=2)
    np.testing.assert_allclose(terminated.values[3], [4, 0], atol=1e-6)


def test_two_player_signs_follow_the_player_to_move():
    # player 1 wins with the last move; rewards are for the player who acted
    game = _trajectory(rewards=[0, 0, 0, 1], root_values=[0.1, 0.2, 0.3, 0.4],
                       players=[0, 1, 0, 1], returns=[-1, 1])
    np.testing.assert_allclose(game.values_to_end(1.0), [-1, 1, -1, 1], atol=1e-6)
    np.testing.assert_allclose(game.values_to_end(1.0), game.value_targets, atol=1e-6)
    w = _windows(game, discount=1.0, unroll_steps=0, td_steps=1)
    # one step then the opponent's root value, with the opponent's sign
    np.testing.assert_allclose(w.values[:, 0], [-0.2, -0.3, -0.4, 1], atol=1e-6)
    w = _windows(game, discount=1.0, unroll_steps=0, td_steps=2)
    np.testing.assert_allclose(w.values[:, 0], [0.3, 0.4, -1, 1], atol=1e-6)


def test_the_step_after_a_truncated_two_player_game_is_the_opponents_view():
    # No winner after four moves; the search valued the position after them at 0.6 for player 1,
    # the last mover, so it is worth -0.6 to player 0, who would move next.
    game = _trajectory(rewards=[0, 0, 0, 0], root_values=[0.1, -0.2, 0.3, 0.6],
                       players=[0, 1, 0, 1], end="truncated", final_value=0.6)
    np.testing.assert_allclose(game.values_to_end(1.0), [-0.6, 0.6, -0.6, 0.6], atol=1e-6)
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(game, discount=1.0)
    w = buffer.windows(np.array([2, 3]), unroll_steps=2, td_steps=None, discount=1.0,
                       rng=np.random.default_rng(0), num_players=2)
    np.testing.assert_allclose(w.values, [[-0.6, 0.6, -0.6], [0.6, -0.6, 0]], atol=1e-6)
    # n-step targets bootstrapping past the end keep the same signs
    w = buffer.windows(np.array([2, 3]), unroll_steps=1, td_steps=1, discount=1.0,
                       rng=np.random.default_rng(0), num_players=2)
    np.testing.assert_allclose(w.values, [[-0.6, 0.6], [0.6, -0.6]], atol=1e-6)


def test_muzero_batches_of_a_truncated_two_player_game_alternate_at_the_end():
    """make_batch passes the game's player count to the windows."""
    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    import games

    board = games.make("tictactoe")
    config = load_config("tictactoe", None, ["muzero.unroll_steps=1", "muzero.td_steps=0",
                                             "selfplay.augment_symmetries=false"],
                         algorithm="muzero")
    game = _trajectory(rewards=[0, 0], root_values=[0.0, 0.5], players=[0, 1],
                       end="truncated", final_value=0.5)
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(game, discount=1.0)
    sample = buffer.sample(16, np.random.default_rng(0))
    batch = muzero.make_batch(buffer, sample, np.random.default_rng(0), game=board,
                              config=config)
    last = sample.move_indices == 1
    assert last.any()
    np.testing.assert_allclose(batch.values[last], [[0.5, -0.5]] * int(last.sum()), atol=1e-6)


def test_a_resigned_game_keeps_its_outcome_as_z():
    # player 0 resigned when it was to move after these three moves: player 1 (last mover) wins
    game = _trajectory(rewards=[0, 0, 1], root_values=[0, 0, 0], players=[0, 1, 0],
                       end="resigned", returns=[-1, 1])
    game = Trajectory(**{**game.__dict__, "players": np.array([1, 0, 1]),
                         "returns": np.array([-1.0, 1.0])})
    np.testing.assert_allclose(game.values_to_end(1.0), game.value_targets, atol=1e-6)


def test_unroll_windows_are_absorbing_past_the_end():
    earlier = _trajectory(rewards=[0] * 5, root_values=[0] * 5, players=[0] * 5)
    w = _windows(_trajectory(**SINGLE), discount=GAMMA, unroll_steps=3, td_steps=None,
                 first=earlier)
    row = w.inside[2]  # from t = 2: t2, t3 inside; t4 (terminal) and t5 absorbing
    np.testing.assert_array_equal(row, [True, True, False, False])
    # rewards: k = 0 none; the step t2 -> t3 (r2 = 3); t3 -> end (r3 = 4); nothing after
    np.testing.assert_allclose(w.rewards[2], [0, 3, 4, 0], atol=1e-6)
    np.testing.assert_allclose(w.values[2], [5, 4, 0, 0], atol=1e-6)
    np.testing.assert_allclose(w.policies[2, 2:], 1.0 / A)  # uniform past the end
    np.testing.assert_array_equal(w.actions[2, :2], [2, 0])  # the actions played at t2, t3
    assert ((w.actions >= 0) & (w.actions < A)).all()  # random ones past the end
    np.testing.assert_allclose(w.observations[2, :2, 0], [102, 103], atol=1e-6)
    np.testing.assert_allclose(w.observations[2, 2:], 0, atol=1e-6)


def test_past_an_open_end_only_the_first_step_holds_targets():
    """A truncated episode (or a segment of one that goes on) continues unrecorded: the step past
    its end is worth the bootstrap, the steps beyond are unknown; a terminated one's are all
    absorbing, all known."""
    truncated = _windows(_trajectory(**SINGLE, end="truncated", final_value=8.0),
                         discount=GAMMA, unroll_steps=3, td_steps=2)
    np.testing.assert_array_equal(truncated.inside[2], [True, True, False, False])
    np.testing.assert_array_equal(truncated.known[2], [True, True, True, False])
    np.testing.assert_array_equal(truncated.known[3], [True, True, False, False])
    np.testing.assert_array_equal(truncated.known[:2], True)  # inside to the end, then t4
    terminated = _windows(_trajectory(**SINGLE), discount=GAMMA, unroll_steps=3, td_steps=2)
    np.testing.assert_array_equal(terminated.known, True)


def test_muzero_batches_carry_the_known_steps_only_under_mask_past_open_end():
    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    import games

    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(_trajectory(**SINGLE, end="truncated", final_value=8.0),
                          discount=GAMMA)
    sample = buffer.sample(64, np.random.default_rng(0))
    game = games.make("gym:CartPole-v1")
    for overrides, masked in (([], False), (["muzero.mask_past_open_end=true"], True)):
        config = load_config("gym:CartPole-v1", None, ["muzero.unroll_steps=3", *overrides],
                             algorithm="muzero")
        batch = muzero.make_batch(buffer, sample, np.random.default_rng(0), game=game,
                                  config=config)
        if not masked:
            assert batch.known is None
            continue
        # from t = 2: t2, t3 inside, t4 the bootstrap, t5 unknown; from t = 3 two unknown
        expected = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 0], [1, 1, 0, 0]], bool)
        np.testing.assert_array_equal(batch.known, expected[sample.move_indices])


def test_windows_follow_a_game_across_the_ring_boundary():
    buffer = ReplayBuffer(6, (1,), A)
    buffer.add_trajectory(_trajectory(rewards=[0] * 4, root_values=[0] * 4, players=[0] * 4),
                          discount=GAMMA)
    buffer.add_trajectory(_trajectory(**SINGLE), discount=GAMMA)  # slots 4, 5, 0, 1
    w = buffer.windows(np.array([4]), unroll_steps=3, td_steps=2, discount=GAMMA,
                       rng=np.random.default_rng(0))
    np.testing.assert_allclose(w.values[0], [9.5, 13.5, 5, 4], atol=1e-6)
    np.testing.assert_allclose(w.rewards[0], [0, 1, 2, 3], atol=1e-6)


def test_alphazero_targets_are_the_case_k0_n_to_the_end():
    """The buffer's values to the end are z for real self-play games, resignations included."""
    import games
    from selfplay.sources.actor import Actor
    from selfplay.config import load_config
    from selfplay.model_io import build_network

    game = games.make("tictactoe")
    config = load_config("tictactoe", None, [
        "selfplay.num_parallel_games=8", "search.num_simulations=4", "network.channels=8",
        "network.hidden=16", "selfplay.resign_threshold=-0.05", "selfplay.resign_check_fraction=0.3",
        "search.rollout_mix=1.0"])  # rollout values: players resign mid-game when behind
    actor = Actor(game, build_network(game, config, seed=0), config.search, config.selfplay,
                  np.random.default_rng(0))
    finished = []
    while len(finished) < 40:
        finished += [t for t in actor.play_move() if len(t)]
    assert {t.end for t in finished} == {"terminated", "resigned"}
    buffer = ReplayBuffer(2000, game.observation_shape, game.num_actions)
    for t in finished:
        buffer.add_trajectory(t)
    z = np.concatenate([t.value_targets for t in finished])
    w = buffer.windows(np.arange(len(z)), unroll_steps=0, td_steps=None, discount=1.0,
                       rng=np.random.default_rng(0))
    np.testing.assert_array_equal(w.values[:, 0], z)
    np.testing.assert_array_equal(buffer.sample(64, np.random.default_rng(1)).values.shape, (64,))


def test_reanalyze_writes_fresh_targets_back_only_where_the_game_is_still_there():
    buffer = ReplayBuffer(6, (1,), A)
    buffer.add_trajectory(_trajectory(**SINGLE), discount=GAMMA)  # game 0 in slots 0..3
    new_policy = np.full((2, A), 1.0 / A, np.float32)
    written = buffer.update_targets(np.array([1, 2]), np.array([0, 0]), policies=new_policy,
                                    root_values=np.array([7.0, 9.0]))
    assert written == 2
    w = buffer.windows(np.array([0]), unroll_steps=2, td_steps=1, discount=GAMMA,
                       rng=np.random.default_rng(0))
    np.testing.assert_allclose(w.policies[0, 1], 1.0 / A, atol=1e-6)
    np.testing.assert_allclose(w.values[0, 0], 1 + GAMMA * 7.0)  # bootstraps from the new value
    buffer.add_trajectory(_trajectory(**SINGLE), discount=GAMMA)  # game 1 overwrites slots 0, 1
    assert buffer.update_targets(np.array([1, 2]), np.array([0, 0]),
                                 root_values=np.array([1.0, 1.0])) == 1  # slot 1 is game 1's now
    with pytest.raises(ValueError, match="policies must be finite"):
        buffer.update_targets(np.array([2]), np.array([0]), policies=np.zeros((2, A)))


def test_a_version_1_buffer_file_loads_with_its_outcomes_as_targets(tmp_path):
    """Runs saved before the spine resume: their buffer's z stays the AlphaZero target."""
    import json

    buffer = ReplayBuffer(8, (1,), A)
    buffer.add_trajectory(_trajectory(**SINGLE), discount=GAMMA)
    path = buffer.save(tmp_path / "b.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    meta["version"] = 1
    for name in ("actions", "rewards", "root_values", "game_lengths", "ends"):
        arrays.pop(name)
    np.savez(tmp_path / "v1.npz", meta=np.array(json.dumps(meta)), **arrays)
    old = ReplayBuffer.load(tmp_path / "v1.npz")
    w = old.windows(np.arange(4), unroll_steps=1, td_steps=None, discount=GAMMA,
                    rng=np.random.default_rng(0))
    np.testing.assert_allclose(w.values[:, 0], [3.25, 4.5, 5, 4], atol=1e-6)
    np.testing.assert_array_equal(w.inside[:, 1], [True, True, True, False])


def _alphazero_batch(trajectory, overrides, seed=0):
    """AlphaZero's training batch of every position of ``trajectory`` (the buffer's only game)."""
    from selfplay.algorithms import alphazero
    from selfplay.config import apply_overrides, default_config

    config = apply_overrides(default_config("tictactoe"),
                             ["selfplay.augment_symmetries=false", *overrides])
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(trajectory, discount=1.0)
    sample = buffer.sample(256, np.random.default_rng(seed))
    return sample, alphazero.make_batch(buffer, sample, np.random.default_rng(seed), game=None,
                                        config=config)


def test_value_target_mix_averages_the_outcome_and_the_root_value():
    """Player 1 wins; the search valued the positions 0.1 .. 0.4 (for the player to move)."""
    game = _trajectory(rewards=[0, 0, 0, 1], root_values=[0.1, 0.2, 0.3, 0.4],
                       players=[0, 1, 0, 1], returns=[-1, 1])
    z = np.array([-1, 1, -1, 1], np.float32)
    root = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    for mix, expected in ((0.0, z), (0.5, 0.5 * z + 0.5 * root), (1.0, root)):
        sample, batch = _alphazero_batch(game, [f"learner.value_target_mix={mix}"])
        np.testing.assert_allclose(batch.values, expected[sample.move_indices], atol=1e-6)
    assert sample.move_indices.min() == 0 and sample.move_indices.max() == 3


def test_muzero_value_target_mix_mixes_every_inside_step_and_leaves_the_absorbing_ones():
    """The same game for MuZero: each unrolled step inside the game gets (1 - m) z + m root
    value of its own position; steps past the end stay 0."""
    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    import games

    game = _trajectory(rewards=[0, 0, 0, 1], root_values=[0.1, 0.2, 0.3, 0.4],
                       players=[0, 1, 0, 1], returns=[-1, 1])
    z = np.array([-1, 1, -1, 1], np.float32)
    root = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(game, discount=1.0)
    sample = buffer.sample(64, np.random.default_rng(0))
    for mix in (0.0, 0.5):
        config = load_config("tictactoe", None, ["muzero.unroll_steps=2", "muzero.td_steps=0",
                                                 f"learner.value_target_mix={mix}",
                                                 "selfplay.augment_symmetries=false"],
                             algorithm="muzero")
        batch = muzero.make_batch(buffer, sample, np.random.default_rng(0),
                                  game=games.make("tictactoe"), config=config)
        steps = sample.move_indices[:, None] + np.arange(3)
        inside = steps < 4
        expected = np.where(inside, (1 - mix) * z[np.minimum(steps, 3)]
                            + mix * root[np.minimum(steps, 3)], 0.0)
        np.testing.assert_allclose(batch.values, expected, atol=1e-6)
    assert (~inside).any() and inside.all(axis=1).any()


def test_playout_cap_flags_reach_the_batch_and_only_full_searches_train_the_policy():
    import torch

    from selfplay.algorithms import alphazero

    full = np.array([True, False, True, False])
    game = dataclasses.replace(_trajectory(**SINGLE), full_search=full)
    sample, batch = _alphazero_batch(game, [])
    np.testing.assert_array_equal(sample.full_search, full[sample.move_indices])
    np.testing.assert_array_equal(batch.full_search, full[sample.move_indices])
    # Windows (MuZero) carry the flags per unroll step, False past the end.
    w = _windows(game, discount=GAMMA, unroll_steps=2, td_steps=2)
    np.testing.assert_array_equal(w.full_search, [[1, 0, 1], [0, 1, 0], [1, 0, 0], [0, 0, 0]])

    class Learner:  # what alphazero.loss needs of the learner
        tensor = staticmethod(lambda a, dtype=None: torch.as_tensor(np.asarray(a, dtype)))
        prepare_input = staticmethod(lambda x: x)
        autocast = staticmethod(lambda: torch.autocast("cpu", enabled=False))

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.logits = torch.nn.Linear(1, A)

        def forward(self, obs):
            return self.logits(obs / 100.0), torch.zeros(len(obs))

    net = Net()
    changed = dataclasses.replace(batch, policies=np.where(
        batch.full_search[:, None], batch.policies, np.float32(1.0 / A)))
    def loss(batch) -> float:
        return float(alphazero.loss(net, batch, Learner())[0].detach())

    assert loss(batch) == pytest.approx(loss(changed), abs=1e-7)  # fast rows do not count
    full_changed = dataclasses.replace(batch, policies=np.where(
        batch.full_search[:, None], np.float32(1.0 / A), batch.policies))
    assert abs(loss(full_changed) - loss(batch)) > 1e-3


def test_full_search_flags_survive_save_and_load_and_reanalysis_makes_a_target(tmp_path):
    full = np.array([True, False, True, False])
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(dataclasses.replace(_trajectory(**SINGLE), full_search=full),
                          discount=GAMMA)
    loaded = ReplayBuffer.load(buffer.save(tmp_path / "replay.npz"))
    np.testing.assert_array_equal(loaded.sample(64, np.random.default_rng(0)).full_search,
                                  full[loaded.sample(64, np.random.default_rng(0)).move_indices])
    loaded.update_targets(np.array([1]), np.array([0]), policies=np.full((1, A), 1.0 / A))
    windows = loaded.windows(np.array([0]), unroll_steps=3, td_steps=None, discount=GAMMA,
                             rng=np.random.default_rng(0))
    np.testing.assert_array_equal(windows.full_search, [[True, True, True, False]])


def test_next_actions_are_the_replies_within_each_game():
    buffer = ReplayBuffer(6, (1,), A)
    buffer.add_trajectory(_trajectory(**SINGLE), discount=GAMMA)  # actions 0 1 2 0, slots 0-3
    second = _trajectory(rewards=[0, 1], root_values=[0, 0], players=[0, 1], returns=[-1, 1])
    buffer.add_trajectory(second, discount=1.0)  # actions 0 1, slots 4-5
    np.testing.assert_array_equal(buffer._next_actions(np.arange(6)), [1, 2, 0, -1, 1, -1])
    buffer.add_trajectory(second, discount=1.0)  # overwrites slots 0-1 (the first game's start)
    np.testing.assert_array_equal(buffer._next_actions(np.arange(6)), [1, -1, 0, -1, 1, -1])


def test_replies_go_through_the_same_symmetry_as_the_position():
    import games
    from selfplay.algorithms.alphazero import TrainingBatch, augment

    game = games.make("connect4")
    n = 64
    rng = np.random.default_rng(0)
    policies = np.zeros((n, 7), np.float32)
    replies = rng.integers(0, 7, size=n)
    replies[:4] = -1
    policies[np.arange(n), np.maximum(replies, 0)] = 1.0  # the policy points at the reply
    batch = TrainingBatch(np.zeros((n, *game.observation_shape), np.float32),
                          np.ones((n, 7), bool), policies, np.zeros(n, np.float32),
                          replies=replies)
    out = augment(batch, game.symmetries, np.random.default_rng(1))
    moved = out.replies >= 0
    np.testing.assert_array_equal(out.replies[moved], out.policies[moved].argmax(axis=1))
    assert (out.replies[:4] == -1).all() and (out.replies != replies).any()


def _resigned_tictactoe(moves=(4, 0, 8), root_values=(0.1, -0.2, 0.9)):
    """A tic-tac-toe game as the actor records it when O, to move after X 4, O 0, X 8, resigns
    (X, the last mover, wins): the moves' records by hand, the end by the actor's ``_finish``."""
    import games
    from selfplay.config import load_config
    from selfplay.model_io import build_network
    from selfplay.sources.actor import Actor

    game = games.make("tictactoe")
    config = load_config("tictactoe", None, ["selfplay.num_parallel_games=1",
                                             "network.channels=8", "network.hidden=16"])
    actor = Actor(game, build_network(game, config, seed=0), config.search, config.selfplay,
                  np.random.default_rng(0))
    record, state = actor.records[0], game.new_initial_state()
    for move, value in zip(moves, root_values):
        player = state.current_player()
        entries = (state.observation(player), state.legal_actions_mask(), move,
                   np.eye(game.num_actions, dtype=np.float32)[move], value, player, True, 0.0,
                   float(game.discount))
        for field, entry in zip(("observations", "legal", "actions", "policies", "values",
                                 "players", "full_search", "rewards", "discounts"), entries):
            getattr(record, field).append(entry)
        state.apply_action(move)
    return game, actor._finish(0, resigned_player=state.current_player())


def test_alphazero_targets_of_a_resigned_game_are_its_outcome_z():
    """Every recorded position of a resigned game has z = the resignation's outcome for the
    player to move there: X (who moved at 0 and 2) wins, O (at 1) resigned."""
    from selfplay.algorithms import alphazero
    from selfplay.config import load_config

    board, trajectory = _resigned_tictactoe()
    assert trajectory.resigned and list(trajectory.players) == [0, 1, 0]
    np.testing.assert_array_equal(trajectory.returns, [1.0, -1.0])
    buffer = ReplayBuffer(64, board.observation_shape, board.num_actions)
    buffer.add_trajectory(trajectory)
    config = load_config("tictactoe", None, ["learner.value_target_mix=0",
                                             "selfplay.augment_symmetries=false"])
    sample = buffer.sample(32, np.random.default_rng(0))
    batch = alphazero.make_batch(buffer, sample, np.random.default_rng(0), game=board,
                                 config=config)
    np.testing.assert_array_equal(batch.values, np.array([1, -1, 1], np.float32)[sample.move_indices])
    np.testing.assert_array_equal(trajectory.value_targets, [1, -1, 1])


def test_a_resigned_game_has_no_winning_last_move_and_its_end_carries_the_resigners_loss():
    """The learned model's windows over a resigned game: X's last move earns the game's reward
    (0, not a win's 1), the step after it is the resigner's position with its loss (-1 for O,
    to move there), not an absorbing 0 of a game that ended; z before is unchanged."""
    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    board, trajectory = _resigned_tictactoe()
    buffer = ReplayBuffer(64, board.observation_shape, board.num_actions)
    buffer.add_trajectory(trajectory)
    # n to the end: O's loss; n = 1: X's root value at the last move, in O's view
    for td_steps, first_value in ((0, -1.0), (1, -0.9)):
        config = load_config("tictactoe", None, [
            "muzero.unroll_steps=2", f"muzero.td_steps={td_steps}",
            "selfplay.augment_symmetries=false"], algorithm="muzero")
        sample = buffer.sample(32, np.random.default_rng(0))
        batch = muzero.make_batch(buffer, sample, np.random.default_rng(0), game=board,
                                  config=config)
        rows = sample.move_indices == 1  # from O's move: O, X's last move, O's resignation
        assert rows.any()
        np.testing.assert_allclose(batch.rewards[rows], [[0, 0, 0]] * int(rows.sum()))
        np.testing.assert_allclose(batch.values[rows], [[first_value, 1, -1]] * int(rows.sum()),
                                   atol=1e-6)
        last = sample.move_indices == 2  # from X's last move: the resigner's loss at k = 1
        np.testing.assert_allclose(batch.values[last], [[1, -1, 0]] * int(last.sum()), atol=1e-6)
        np.testing.assert_allclose(batch.rewards[last], 0)


def test_a_resigned_game_in_an_old_file_reads_as_written(tmp_path):
    """Files from before the resignation's bootstrap hold its outcome as the last move's reward
    (final_value 0): they still load and unroll as they did, a winning last move then an
    absorbing end, with z unchanged."""
    old = _trajectory(rewards=[0, 0, 1], root_values=[0, 0, 0], players=[0, 1, 0],
                      end="resigned", returns=[1, -1])
    buffer = ReplayBuffer(64, (1,), A)
    buffer.add_trajectory(old, discount=1.0)
    loaded = ReplayBuffer.load(buffer.save(tmp_path / "old.npz"))
    w = loaded.windows(np.arange(3), unroll_steps=2, td_steps=None, discount=1.0,
                       rng=np.random.default_rng(0), num_players=2)
    np.testing.assert_allclose(w.values[:, 0], [1, -1, 1], atol=1e-6)
    np.testing.assert_allclose(w.rewards[1], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(w.values[1], [-1, 1, 0], atol=1e-6)
    np.testing.assert_allclose(w.values[2], [1, 0, 0], atol=1e-6)


def test_value_prefix_targets_sum_the_rewards_since_each_reset_and_hold_past_the_end():
    """EfficientZero's value prefix from a hand-built trajectory's windows: rewards 1, 0, 2, 5
    (then the game ends), unrolled 6 steps from its first position with the LSTM reset every 3
    steps: the step into k's prefix sums the rewards of the steps since the last reset; past the
    end (rewards 0) it holds."""
    import torch

    from selfplay.algorithms.muzero import value_prefix_targets

    windows = _windows(_trajectory([1.0, 0.0, 2.0, 5.0], [0.0] * 4, [0] * 4), discount=GAMMA,
                       unroll_steps=6, td_steps=2)
    rewards = torch.from_numpy(windows.rewards[:1])
    assert rewards[0].tolist() == [0.0, 1.0, 0.0, 2.0, 5.0, 0.0, 0.0]
    assert value_prefix_targets(rewards, 3)[0].tolist() == [0.0, 1.0, 1.0, 3.0, 5.0, 5.0, 5.0]
    assert value_prefix_targets(rewards, 6)[0].tolist() == [0.0, 1.0, 1.0, 3.0, 8.0, 8.0, 8.0]
    # A horizon of 1 is MuZero's per-step reward.
    assert torch.equal(value_prefix_targets(rewards, 1), rewards)


def test_muzero_batches_carry_end_targets_under_the_end_head():
    """muzero.end_loss_weight > 0: a terminated episode's steps past its end are ended (every
    step a fact); a truncated one's are not ended, and only its first step past the end (which
    went on) is a fact."""
    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    import games

    game = games.make("gym:CartPole-v1")
    on = load_config("gym:CartPole-v1", None, ["muzero.unroll_steps=3",
                                               "muzero.end_loss_weight=1"], algorithm="muzero")
    for end, ended_from_2, known_from_2 in (("terminated", [0, 0, 1, 1], [1, 1, 1, 1]),
                                            ("truncated", [0, 0, 0, 0], [1, 1, 1, 0])):
        buffer = ReplayBuffer(64, (1,), A)
        buffer.add_trajectory(_trajectory(**SINGLE, end=end, final_value=8.0), discount=GAMMA)
        sample = buffer.sample(64, np.random.default_rng(0))
        batch = muzero.make_batch(buffer, sample, np.random.default_rng(0), game=game, config=on)
        rows = sample.move_indices == 2  # from t = 2: t2, t3 inside, then past the end at t4
        assert rows.any()
        np.testing.assert_array_equal(batch.ended[rows], np.array([ended_from_2] * rows.sum(), bool))
        np.testing.assert_array_equal(batch.ended_known[rows],
                                      np.array([known_from_2] * rows.sum(), bool))
    off = load_config("gym:CartPole-v1", None, ["muzero.unroll_steps=3"], algorithm="muzero")
    batch = muzero.make_batch(buffer, sample, np.random.default_rng(0), game=game, config=off)
    assert batch.ended is None and batch.ended_known is None
