"""MuZero through the training spine: seconds-long training runs on tic-tac-toe and CartPole,
its checkpoints through every verb, single-player evaluation, the loss's unroll, reanalyze, and
mismatched checkpoints refused with one line."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

import games
from selfplay.algorithms import muzero
from selfplay.checkpoint import load_checkpoint
from selfplay.cli import main
from selfplay.config import load_config
from selfplay.training.learner import Learner
from selfplay.model_io import algorithm_of, build_network
from selfplay.replay.buffer import ReplayBuffer
from selfplay.training.trainer import train
from selfplay.trajectory import ENDS
from tests.conftest import TINY_NET

TINY = ["selfplay.num_parallel_games=8", "search.num_simulations=4", *TINY_NET,
        "learner.batch_size=16",
        "learner.min_buffer_positions=40", "run.checkpoint_every_steps=5", "run.arena_games=2",
        "run.arena_simulations=4", "muzero.unroll_steps=3"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Tiny MuZero runs: {game: final checkpoint path}."""
    root = tmp_path_factory.mktemp("muzero")
    found = {}
    # connect4's run also trains EfficientZero's consistency loss (no default config does now);
    # CartPole's feeds the buffer in segments of 4 moves
    extra = {"connect4": ["muzero.consistency_weight=2"],
             "gym:CartPole-v1": ["selfplay.segment_moves=4"]}
    for game in ("tictactoe", "connect4", "gym:CartPole-v1"):
        config = load_config(game, None, [*TINY, "muzero.reanalyze_fraction=0.25",
                                          *extra.get(game, [])], algorithm="muzero")
        summary = train(game, config, root / game.replace(":", "_"), steps=6, progress=False)
        found[game] = Path(summary.checkpoint)
    return found


def test_training_runs_write_muzero_checkpoints(runs):
    for game, path in runs.items():
        checkpoint = load_checkpoint(path, expected_game=game)
        assert checkpoint.network_spec["kind"] == "muzero"
        assert checkpoint.config["run"]["algorithm"] == "muzero"
        assert checkpoint.step == 6
        assert algorithm_of(checkpoint) is muzero
    # CartPole's buffer holds segments of 4 moves (5 where the move after them ended the
    # episode), the cut ones bootstrapped
    buffer = np.load(runs["gym:CartPole-v1"].parent / "buffer.npz")
    assert buffer["game_lengths"].max() <= 5
    assert (buffer["ends"] == ENDS.index("truncated")).any()


def test_muzero_checkpoints_go_through_every_verb(runs, capsys, tmp_path):
    ttt = str(runs["tictactoe"])
    positions = tmp_path / "positions.txt"
    positions.write_text("\n0 4\n")
    assert main(["analyze", "tictactoe", "--checkpoint", ttt, "--sims", "8",
                 "--positions", str(positions)]) == 0
    results = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["actions"] for r in results] == [[], [0, 4]]
    assert all(r["visits"][a] == 0 for r in results for a in r["actions"])  # root mask
    assert all(sum(r["visits"]) > 0 for r in results)

    assert main(["arena", ttt, "random", "--game", "tictactoe", "--games", "4", "--sims", "4",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert sum(report["pairs"][0][k] for k in ("wins", "draws", "losses")) == 4

    assert main(["eval", "connect4", "--checkpoint", str(runs["connect4"]), "--sims", "4",
                 "--benchmark", "pons_L3_R1_end_easy", "--limit", "20", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["positions"] == 20

    from selfplay.commands.play import play_interactive

    moves = iter(["0", "1", "2", "3", "4", "5", "6", "7", "8"])
    game = games.make("tictactoe")
    assert play_interactive(game, ttt, num_simulations=4, human_first=True,
                            rng=np.random.default_rng(0), ask=lambda _: next(moves)) == 0


def test_eval_of_a_single_player_game_reports_episode_returns(runs, capsys):
    path = str(runs["gym:CartPole-v1"])
    assert main(["eval", "gym:CartPole-v1", "--checkpoint", path, "--episodes", "3", "--sims",
                 "4", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"episodes", "mean_return", "std_return", "returns", "search"}
    assert report["episodes"] == 3 and len(report["returns"]) == 3
    assert report["mean_return"] == pytest.approx(np.mean(report["returns"]))
    assert all(r >= 1 for r in report["returns"])  # CartPole pays 1 per step survived
    # same seed, same episodes
    assert main(["eval", "gym:CartPole-v1", "--checkpoint", path, "--episodes", "3", "--sims",
                 "4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == report


@pytest.mark.parametrize("argv, message", [
    (["analyze", "tictactoe", "--mix", "0.5"], "rollout mixing (--mix) needs an alphazero"),
    (["eval", "gym:CartPole-v1"], "needs --episodes N"),
    (["train", "tictactoe", "--algo", "alphazero", "--resume"], "continues the run's algorithm"),
])
def test_mismatched_uses_of_a_muzero_checkpoint_are_one_line_errors(runs, capfd, argv, message):
    path = runs["tictactoe"] if "tictactoe" in argv else runs["gym:CartPole-v1"]
    if argv[0] == "train":
        argv = [*argv, "--run-dir", str(path.parent), "--steps", "1"]
    else:
        argv = [*argv, "--checkpoint", str(path)]
    assert main(argv) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_the_unrolled_loss_trains_every_head_and_halves_the_dynamics_gradient():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, TINY, algorithm="muzero")
    net = build_network(game, config, seed=0)
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(500, game.observation_shape, game.num_actions)
    from selfplay.sources.actor import Actor

    actor = Actor(game, net, config.search, config.selfplay, rng, algorithm=muzero)
    while len(buffer) < 100:
        for t in actor.play_move():
            buffer.add_trajectory(t)
    sample = buffer.sample(32, rng)
    batch = muzero.make_batch(buffer, sample, rng, game=game, config=config)
    assert batch.actions.shape == (32, 3) and batch.policies.shape == (32, 4, 9)
    learner = Learner(net, config.learner, rng=rng, algorithm=muzero,
                      algorithm_config=config.muzero)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    first = learner.train_step(batch)
    for _ in range(20):
        last = learner.train_step(batch)
    assert last["loss"] < first["loss"]
    assert {"policy_loss", "value_loss", "reward_loss"} <= set(first)
    changed = {k.split(".")[0] for k, v in net.state_dict().items()
               if v.dtype.is_floating_point and not torch.equal(v, before[k])}
    assert {"representation", "dynamics", "prediction"} <= changed


def test_scale_gradient_halves_the_gradient_and_keeps_the_value():
    x = torch.tensor([2.0, -3.0], requires_grad=True)
    y = muzero._scale_gradient(x, 0.5)
    assert torch.equal(y, x.detach())
    y.sum().backward()
    assert torch.equal(x.grad, torch.tensor([0.5, 0.5]))


def test_reanalyze_rewrites_the_sampled_positions_with_the_newest_network():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, [*TINY, "muzero.reanalyze_fraction=0.5"],
                         algorithm="muzero")
    net = build_network(game, config, seed=0)
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(200, game.observation_shape, game.num_actions)
    state = game.new_initial_state()
    observations, legal = [], []
    for action in (0, 4, 8):
        observations.append(state.observation(state.current_player()))
        legal.append(state.legal_actions_mask())
        state.apply_action(action)
    stale = np.zeros((3, 9), np.float32)
    stale[:, 1] = 1.0  # a policy the search would never give
    buffer.add(np.stack(observations), np.stack(legal), stale, np.zeros(3), np.array([0, 1, 0]),
               actions=np.array([0, 4, 8]), rewards=np.zeros(3))
    sample = buffer.sample(4, rng)
    written = muzero.reanalyze(buffer, sample, net, game, config, rng)
    assert written == 2  # half of the 4 sampled rows (duplicates are rewritten each time)
    fresh = buffer.sample(200, np.random.default_rng(1)).policies
    changed = ~np.isclose(fresh, stale[0]).all(axis=1)
    assert changed.any()
    assert np.allclose(fresh.sum(axis=1), 1.0, atol=1e-5)


def test_alphazero_searches_cartpole_with_its_real_simulator(tmp_path):
    """Known-rules search on a Gymnasium game: the cloned simulator is the step function."""
    config = load_config("gym:CartPole-v1", None, [*TINY, "run.arena_games=0"])
    summary = train("gym:CartPole-v1", config, tmp_path, steps=3, progress=False)
    checkpoint = load_checkpoint(summary.checkpoint)
    assert checkpoint.network_spec["kind"] == "alphazero"
    assert summary.mean_return is not None and summary.mean_return >= 8  # CartPole: 1 per step
    # a resumed run counts its frames on from the first run's (the curve's x axis)
    first = load_checkpoint(summary.checkpoint).extra["positions"]
    assert first == summary.positions > 0
    again = train("gym:CartPole-v1", config, tmp_path, steps=2, resume=True, progress=False)
    assert load_checkpoint(again.checkpoint).extra["positions"] == first + again.positions


def test_a_game_whose_state_cannot_be_cloned_asks_for_muzero(monkeypatch, capfd, tmp_path):
    from games.adapters import gymnasium as gymnasium_game

    def refuse(self, steps=24):
        raise ValueError(f"{self.name}: a clone does not replay the same future; use --algo muzero")

    monkeypatch.setattr(gymnasium_game.GymnasiumGame, "check_cloneable", refuse)
    assert main(["train", "gym:CartPole-v1", "--steps", "1", "--run-dir", str(tmp_path)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("use --algo muzero")
    assert not list(tmp_path.iterdir())  # nothing written


def test_symmetry_augmentation_moves_a_whole_unroll_consistently():
    """connect4's mirror: the start position, its legal mask, every step's policy and next
    observation are mirrored, and the unrolled actions go to their mirror columns."""
    game = games.make("connect4")
    rng = np.random.default_rng(0)
    n, k = 64, 3
    batch = muzero.UnrollBatch(
        observations=rng.random((n, *game.observation_shape)).astype(np.float32),
        legal_masks=rng.random((n, 7)) > 0.3,
        actions=rng.integers(0, 7, size=(n, k)), values=rng.random((n, k + 1)),
        rewards=rng.random((n, k + 1)), policies=rng.random((n, k + 1, 7)).astype(np.float32),
        inside=np.ones((n, k + 1), bool),
        next_observations=rng.random((n, k + 1, *game.observation_shape)).astype(np.float32))
    out = muzero.augment(batch, game.symmetries, np.random.default_rng(1))
    mirrored = ~np.all(out.observations == batch.observations, axis=(1, 2, 3))
    assert 0 < mirrored.sum() < n
    m, same = mirrored, ~mirrored
    np.testing.assert_array_equal(out.observations[m], batch.observations[m][..., ::-1])
    np.testing.assert_array_equal(out.legal_masks[m], batch.legal_masks[m][:, ::-1])
    np.testing.assert_array_equal(out.policies[m], batch.policies[m][..., ::-1])
    np.testing.assert_array_equal(out.actions[m], 6 - batch.actions[m])
    np.testing.assert_array_equal(out.next_observations[m],
                                  batch.next_observations[m][..., ::-1])
    np.testing.assert_array_equal(out.actions[same], batch.actions[same])
    np.testing.assert_array_equal(out.values, batch.values)

    # make_batch applies it when the config asks: a game 3 2 4 ... comes out mirrored in some rows
    from selfplay.trajectory import Trajectory

    state, observations, moves = game.new_initial_state(), [], [3, 2, 4, 0]
    for move in moves:
        observations.append(state.observation(state.current_player()))
        state.apply_action(move)
    policies = np.eye(7, dtype=np.float32)[moves]
    buffer = ReplayBuffer(16, game.observation_shape, 7)
    buffer.add_trajectory(Trajectory(
        observations=np.asarray(observations), legal_masks=np.ones((4, 7), bool),
        actions=np.asarray(moves), rewards=np.zeros(4, np.float32),
        discounts=np.ones(4, np.float32), players=np.array([0, 1, 0, 1]), policies=policies,
        root_values=np.zeros(4, np.float32), returns=np.zeros(2), end="truncated"))
    for overrides, mirrors in ((["selfplay.augment_symmetries=true"], True), ([], False)):
        config = load_config("connect4", None, overrides, algorithm="muzero")
        sample = buffer.sample(32, np.random.default_rng(2))
        out = muzero.make_batch(buffer, sample, np.random.default_rng(3), game=game,
                                config=config)
        first = np.asarray(moves)[sample.move_indices]
        assert set(out.actions[:, 0][sample.move_indices < 3]) <= (
            set(first) | ({6 - a for a in first} if mirrors else set()))
        assert (out.policies[:, 0].argmax(1) != first).any() == mirrors


def test_board_games_learn_outcome_classes_and_connect4_sees_moves_as_columns():
    """muzero/board.json: supports over the value itself, loss / draw / win; connect4's dynamics
    gets the move's column, tic-tac-toe's its cell (docs/muzero.md#how-the-dynamics-sees-a-move)."""
    for name, encoding in (("connect4", "columns"), ("tictactoe", "spatial")):
        config = load_config(name, algorithm="muzero")
        net = build_network(games.make(name), config, seed=0)
        assert (net.value_transform, net.support_size, net.reward_support_size) == ("none", 1, 1)
        assert net.action_encoding == encoding
        assert config.muzero.mask_root_policy is False
    assert build_network(games.make("connect4"), load_config(
        "connect4", overrides=["muzero.action_encoding=onehot"], algorithm="muzero"),
        seed=0).action_encoding == "onehot"


def test_the_dynamics_depth_comes_from_its_key_and_else_from_network_blocks():
    game = games.make("connect4")

    def dynamics_blocks(*overrides):
        config = load_config("connect4", overrides=list(overrides), algorithm="muzero")
        net = build_network(game, config, seed=0)
        return sum(type(m).__name__ == "ResidualBlock" for m in net.dynamics.modules())

    assert dynamics_blocks() == 1  # muzero/connect4.json: 3 blocks in h, 1 in g
    assert dynamics_blocks("network.blocks=2", "muzero.dynamics_blocks=null") == 2
    assert dynamics_blocks("network.blocks=2", "muzero.dynamics_blocks=1") == 1


def test_the_stem_comes_from_its_key_and_a_checkpoint_keeps_it():
    board = games.make("connect4")  # a 6x7 board: plain unless the key says halve
    plain = build_network(board, load_config("connect4", algorithm="muzero"), seed=0)
    assert plain.stem == "plain" and plain.hidden_shape[1:] == (6, 7)
    halved = build_network(board, load_config("connect4", overrides=["muzero.stem=halve"],
                                              algorithm="muzero"), seed=0)
    assert halved.stem == "halve" and halved.hidden_shape[1:] == (3, 4)
    assert halved.action_encoding == "onehot"  # the 3x4 grid has no columns of the board's
    rebuilt = type(halved).from_spec(halved.spec())
    rebuilt.load_state_dict(halved.state_dict())
    assert rebuilt.hidden_shape == halved.hidden_shape
    flat = games.make("gym:CartPole-v1")  # flat observations: the key does not apply
    assert build_network(flat, load_config(flat.name, overrides=["muzero.stem=halve"],
                                           algorithm="muzero"), seed=0).stem == "plain"
    with pytest.raises(ValueError, match="stem"):
        load_config("connect4", overrides=["muzero.stem=quarter"], algorithm="muzero")


def test_head_channels_widen_the_value_and_reward_heads_and_a_checkpoint_keeps_them():
    import torch

    game = games.make("connect4")

    def head_widths(net):
        return [m.out_channels for head in (net.prediction.value, net.dynamics.reward)
                for m in head.modules() if isinstance(m, torch.nn.Conv2d)]

    assert head_widths(build_network(game, load_config("connect4", algorithm="muzero"),
                                     seed=0)) == [1, 1]  # AlphaGo Zero's value head
    wide = build_network(game, load_config("connect4", overrides=["muzero.head_channels=16"],
                                           algorithm="muzero"), seed=0)
    assert head_widths(wide) == [16, 16]
    rebuilt = type(wide).from_spec(wide.spec())
    assert head_widths(rebuilt) == [16, 16]
    rebuilt.load_state_dict(wide.state_dict())


def test_the_value_prefix_trains_its_lstm_on_prefix_targets_and_reports_each_steps_reward():
    game = games.make("gym:CartPole-v1")
    config = load_config(game.name, None, [*TINY, "muzero.value_prefix=8",
                                           "muzero.value_prefix_horizon=2",
                                           "learner.mixed_precision=off"], algorithm="muzero")
    net = build_network(game, config, seed=0)
    assert net.value_prefix == 8 and net.value_prefix_horizon == 2
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(500, game.observation_shape, game.num_actions)
    from selfplay.sources.actor import Actor

    actor = Actor(game, net, config.search, config.selfplay, rng, algorithm=muzero)
    while len(buffer) < 100:
        for t in actor.play_move():
            buffer.add_trajectory(t, discount=game.discount)
    batch = muzero.make_batch(buffer, buffer.sample(32, rng), rng, game=game, config=config)
    learner = Learner(net, config.learner, rng=rng, algorithm=muzero,
                      algorithm_config=config.muzero)
    # The per-step reward errors are of the prefixes' differences (reset after step 2), from
    # the weights the step starts from.
    with torch.no_grad():
        net.train()
        hidden = net.initial_inference(torch.from_numpy(batch.observations)).hidden
        first = net.recurrent_inference(hidden, torch.from_numpy(batch.actions[:, 0]))
        second = net.recurrent_inference(first.hidden, torch.from_numpy(batch.actions[:, 1]),
                                         first.lstm_state)
        third = net.recurrent_inference(second.hidden, torch.from_numpy(batch.actions[:, 2]))
    inside = batch.inside
    expected = [np.abs(r.numpy() - batch.rewards[:, k])[inside[:, k - 1]].mean() for k, r in
                ((1, first.reward_scalar), (2, second.reward_scalar - first.reward_scalar),
                 (3, third.reward_scalar))]
    lstm = {k: v.clone() for k, v in net.dynamics.reward.lstm.state_dict().items()}
    metrics = learner.train_step(batch)
    np.testing.assert_allclose([metrics[f"reward_error_k{k}"] for k in (1, 2, 3)], expected,
                               rtol=1e-4, atol=1e-5)
    assert all(not torch.equal(v, lstm[k]) for k, v in net.dynamics.reward.lstm.state_dict().items())
    for _ in range(20):
        last = learner.train_step(batch)
    assert last["reward_loss"] < metrics["reward_loss"]


def test_a_value_prefix_on_a_two_player_game_is_a_config_error():
    from selfplay.errors import ConfigError

    config = load_config("tictactoe", None, [*TINY, "muzero.value_prefix=8"], algorithm="muzero")
    with pytest.raises(ConfigError, match="value_prefix"):
        build_network(games.make("tictactoe"), config, seed=0)
