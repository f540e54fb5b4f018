"""Actor trajectories, resignation bookkeeping, learner steps and augmentation."""

import dataclasses
import json

import numpy as np
import pytest
import torch

import games
from networks import NetworkEvaluator
from selfplay.sources.actor import Actor
from selfplay.config import load_config
from tests.conftest import TINY_TRAIN
from selfplay.algorithms.alphazero import TrainingBatch, augment
from selfplay.training.learner import Learner, learning_rate
from selfplay.model_io import build_network


def _setup(game_name="tictactoe", overrides=()):
    game = games.make(game_name)
    config = load_config(game_name, None, ["selfplay.num_parallel_games=8",
                                           "search.num_simulations=8", *overrides])
    net = build_network(game, config, seed=0)
    return game, config, net


def _play_games(actor, count):
    finished = []
    while len(finished) < count:
        finished += actor.play_move()
    return finished


def test_actor_trajectories_are_consistent_games():
    game, config, net = _setup()
    actor = Actor(game, net, config.search, config.selfplay,
                  np.random.default_rng(0))
    for trajectory in _play_games(actor, 10):
        state = game.new_initial_state()
        for t, action in enumerate(trajectory.actions):
            assert trajectory.players[t] == state.current_player()
            np.testing.assert_array_equal(trajectory.legal_masks[t], state.legal_actions_mask())
            np.testing.assert_array_equal(trajectory.observations[t],
                                          state.observation(state.current_player()))
            assert trajectory.policies[t][~trajectory.legal_masks[t]].sum() == 0
            assert trajectory.policies[t].sum() == pytest.approx(1.0, abs=1e-5)
            state.apply_action(int(action))
        assert state.is_terminal()
        np.testing.assert_array_equal(trajectory.returns, state.returns())
        # z is the outcome for the player to move: alternating signs in a decisive game
        z = trajectory.value_targets
        assert (z == trajectory.returns[trajectory.players]).all()


def test_segments_of_a_long_episode_join_into_the_episode_whole_play_gives():
    """selfplay.segment_moves: the same seed plays the same CartPole episode; cut, its segments
    of 3 moves join into the whole episode, each bootstrapped from the root value of the
    position after it, and the self-play tally counts the episode once, at its end."""
    from selfplay.algorithms import muzero
    from selfplay.training.report import SelfPlayTally

    game = games.make("gym:CartPole-v1")
    config = load_config("gym:CartPole-v1", None, ["selfplay.num_parallel_games=1",
                                                   "search.num_simulations=4"],
                         algorithm="muzero")
    net = build_network(game, config, seed=0)

    def first_episode(segment_moves):
        actor = Actor(game, net, config.search,
                      dataclasses.replace(config.selfplay, segment_moves=segment_moves),
                      np.random.default_rng(3), algorithm=muzero)
        pieces = []
        while not pieces or pieces[-1].continues:
            pieces += actor.play_move()
        return pieces, actor

    (whole,), _ = first_episode(0)
    pieces, actor = first_episode(3)
    assert len(whole) >= 9 and not whole.continues
    assert [len(p) for p in pieces[:-1]] == [3] * (len(pieces) - 1) and len(pieces) >= 3
    for name in ("observations", "actions", "rewards", "root_values", "policies", "discounts"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in pieces]),
                                      getattr(whole, name))
    for piece, after in zip(pieces, pieces[1:]):
        assert piece.continues and piece.end == "truncated"
        assert piece.final_value == pytest.approx(float(after.root_values[0]))
    assert pieces[-1].end == whole.end and pieces[-1].returns == pytest.approx(whole.returns)
    assert actor.games_finished == 1
    tally = SelfPlayTally()
    for piece in pieces:
        tally.add(piece, num_players=1)
    assert (tally.games, tally.positions, tally.mean_return) == (1, len(whole),
                                                                 float(whole.returns[0]))
    with pytest.raises(ValueError, match="segment_moves = 10 cuts single-player episodes; "
                                         "tictactoe has 2 players"):
        ttt, ttt_config, ttt_net = _setup()
        Actor(ttt, ttt_net, ttt_config.search,
              dataclasses.replace(ttt_config.selfplay, segment_moves=10), np.random.default_rng(0))


def test_actor_is_deterministic_by_seed():
    game, config, net = _setup()

    def run():
        actor = Actor(game, net, config.search, config.selfplay,
                      np.random.default_rng(5))
        return [t.actions.tolist() for t in _play_games(actor, 8)]

    assert run() == run()


def test_resignation_ends_games_and_check_games_measure_false_positives():
    game, config, net = _setup(overrides=["selfplay.resign_threshold=0.99",
                                          "selfplay.resign_check_fraction=0.5"])
    actor = Actor(game, net, config.search, config.selfplay,
                  np.random.default_rng(0))
    finished = _play_games(actor, 30)
    resigned = [t for t in finished if t.resigned]
    assert resigned  # a threshold of 0.99 makes nearly every player resign at once
    for t in resigned:
        assert sorted(t.returns.tolist()) == [-1.0, 1.0]
    stats = actor.resign_stats
    played_out = [t for t in finished if not t.resigned]
    # every check game played out counts once at most, each false positive is one of them
    assert 0 < stats.would_resign <= len(played_out)
    assert 0 <= stats.false_positives <= stats.would_resign
    assert stats.false_positive_rate == stats.false_positives / stats.would_resign


def test_gumbel_resigns_on_the_chosen_moves_q_not_on_the_forced_visits_mean():
    """X to move wins at once (0 3 1 4: X plays 2). Gumbel's root value averages sequential
    halving's forced visits to the losing moves, far below the win; a player resigning on it
    would resign won games. The chosen move's Q is the win. (The solver, off here, would prove
    this root and make its value exact; unproven positions keep the bias.)"""
    from engine import gumbel_search
    from selfplay.sources.actor import resignation_values

    game, config, net = _setup(overrides=["search.gumbel=true", "search.num_simulations=16",
                                          "selfplay.resign_threshold=0.5",
                                          "selfplay.resign_check_fraction=0",
                                          "search.solver=false"])
    won = [0, 3, 1, 4]
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
    actor.roots.set_roots([game.state_from_actions(won) for _ in range(actor.batch_size)])
    out = gumbel_search(actor.model, num_simulations=16, rng=np.random.default_rng(1),
                        solver=False)
    assert (out.root_value < 0.5).all()  # what resignation read before: every game resigned
    assert (out.action == 2).all()
    np.testing.assert_allclose(resignation_values(out, gumbel=True), 1.0)
    np.testing.assert_array_equal(resignation_values(out, gumbel=False), out.root_value)

    actor.states = [game.state_from_actions(won) for _ in range(actor.batch_size)]
    finished = actor.play_move()
    assert len(finished) == actor.batch_size  # every X won with 2, nobody resigned
    assert all(t.end == "terminated" and t.actions.tolist() == [2] for t in finished)


def test_a_resigned_game_always_leaves_positions_and_trains_on(tmp_path, monkeypatch):
    """A player resigns only once it has a recorded position (docs/architecture.md#the-training-spine),
    so no game ends empty; every game is counted and its positions reach the buffer."""
    import selfplay.sources.actor as actor_module
    from selfplay.training.trainer import train

    lengths = []
    finish = actor_module.Actor._finish

    def recording_finish(self, *args, **kwargs):
        trajectory = finish(self, *args, **kwargs)
        lengths.append(len(trajectory))
        return trajectory

    monkeypatch.setattr(actor_module.Actor, "_finish", recording_finish)
    config = load_config("tictactoe", None, [
        *TINY_TRAIN, "selfplay.resign_threshold=0.99", "selfplay.resign_check_fraction=0.5"])
    summary = train("tictactoe", config, tmp_path / "run", steps=2, progress=False)
    assert lengths and 0 not in lengths  # no game ends before its first recorded move
    assert summary.games == len(lengths)  # and were counted
    assert summary.positions == sum(lengths) and summary.steps == 2


def test_playout_cap_randomization_flags_each_move_and_searches_fast_ones_briefly():
    """Full searches (8 simulations) are policy targets; fast ones (2 simulations, no noise)
    are flagged, and their visit shares are multiples of 1/2."""
    game, config, net = _setup(overrides=["selfplay.full_search_fraction=0.5",
                                          "selfplay.fast_simulations=2"])
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
    flags = np.concatenate([t.full_search for t in _play_games(actor, 16)])
    assert 0.3 < flags.mean() < 0.7
    trajectories = _play_games(actor, 16)
    fast_policies = np.concatenate([t.policies[~t.full_search] for t in trajectories])
    full_policies = np.concatenate([t.policies[t.full_search] for t in trajectories])
    np.testing.assert_allclose(fast_policies * 2, np.round(fast_policies * 2), atol=1e-6)
    assert not np.allclose(full_policies * 2, np.round(full_policies * 2), atol=1e-6)
    off = Actor(game, net, config.search, dataclasses.replace(config.selfplay,
                full_search_fraction=1.0), np.random.default_rng(0))
    assert all(t.full_search.all() for t in _play_games(off, 8))


def test_a_larger_gumbel_scale_plays_more_varied_games():
    """search.gumbel_scale reaches self-play's Gumbel draws: at 0 every game is the same, and 4
    plays about twice as many distinct openings as 1 (the improved policy is sharp, so the
    default's games repeat)."""
    def openings(scale):
        game, config, net = _setup(overrides=["selfplay.num_parallel_games=32", "search.gumbel=true",
                                              f"search.gumbel_scale={scale}"])
        actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
        return len({tuple(t.actions[:4].tolist()) for t in _play_games(actor, 32)[:32]})

    assert openings(0.0) == 1
    assert openings(4.0) >= openings(1.0) + 3


def test_forced_playouts_go_to_full_searches_and_need_puct(monkeypatch):
    """search.forced_playouts reaches the engine on full searches (the ones with root noise and
    a policy target), not on fast ones; with Gumbel the config is refused on one line."""
    import selfplay.sources.actor as actor_module
    from selfplay.errors import ConfigError

    game, config, net = _setup(overrides=["search.gumbel=false", "search.forced_playouts=2",
                                          "selfplay.full_search_fraction=0.5",
                                          "selfplay.fast_simulations=2"])
    calls = []
    real = actor_module.run_search

    def spy(model, **kwargs):
        calls.append((kwargs["num_simulations"], kwargs["puct_knobs"]["forced_playouts"]))
        return real(model, **kwargs)

    monkeypatch.setattr(actor_module, "run_search", spy)
    _play_games(Actor(game, net, config.search, config.selfplay, np.random.default_rng(0)), 4)
    assert {8: 2.0, 2: 0.0} == dict(calls) and len(set(calls)) == 2
    with pytest.raises(ConfigError, match="forced_playouts = 2 needs PUCT"):
        load_config("tictactoe", None, ["search.gumbel=true", "search.forced_playouts=2"])


def test_a_reply_head_trains_beside_the_policy_and_its_checkpoint_plays(tmp_path):
    """learner.reply_loss_weight > 0: the new net has the head, the loss logs its part, and the
    checkpoint loads through the verbs (the search never reads the head)."""
    from selfplay.arena.players import load_player
    from selfplay.training.trainer import train

    config = load_config("tictactoe", None, [
        *TINY_TRAIN, "learner.reply_loss_weight=0.15", "run.log_every=1"])
    summary = train("tictactoe", config, tmp_path / "run", steps=3, progress=False)
    logged = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").open()]
    assert any("loss/reply_loss" in row for row in logged)
    game = games.make("tictactoe")
    player = load_player(summary.checkpoint, game, 8, backend="torch")
    assert player.choose([game.new_initial_state()], np.random.default_rng(0))[0] in range(9)
    # a run without the head, resumed with the weight, is refused on one line
    plain = dataclasses.replace(config, learner=dataclasses.replace(config.learner,
                                                                     reply_loss_weight=0.0))
    train("tictactoe", plain, tmp_path / "plain", steps=1, progress=False)
    with pytest.raises(ValueError, match="--resume keeps the run.s network.*reply_head"):
        train("tictactoe", config, tmp_path / "plain", steps=2, progress=False, resume=True)


@pytest.mark.parametrize("solver,temperature_moves", [(None, 9), (None, 0), (False, 9)])
def test_self_play_with_the_solver_always_plays_and_targets_a_proven_win(solver,
                                                                        temperature_moves):
    """X to move wins at once (0 3 1 4: X plays 2), PUCT, sampled by visits or the most visited
    move: with the solver (on by default with known rules) every game plays the win and its
    policy target is the win alone; without it the visits spread and the sampled moves too."""
    overrides = ["search.num_simulations=16", f"selfplay.temperature_moves={temperature_moves}"]
    if solver is False:
        overrides.append("search.solver=false")
    game, config, net = _setup(overrides=overrides)
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
    actor.states = [game.state_from_actions([0, 3, 1, 4]) for _ in range(actor.batch_size)]
    finished = actor.play_move()
    policies = np.array([t.policies[0] for t in finished] if finished else
                        [r.policies[0] for r in actor.records])
    if solver is None:
        assert len(finished) == actor.batch_size
        assert all(t.actions.tolist() == [2] for t in finished)
        np.testing.assert_allclose(policies[:, 2], 1.0)
    else:
        assert len(finished) < actor.batch_size  # some games sampled another move
        assert (policies[:, 2] < 1.0).all()


def test_fixed_gumbel_q_bounds_are_for_two_player_games():
    from selfplay.algorithms import gumbel_q_bounds
    from selfplay.config import SearchConfig

    fixed = SearchConfig(gumbel=True, gumbel_q_bounds="fixed")
    assert gumbel_q_bounds(games.make("tictactoe"), fixed) == (-1.0, 1.0)
    assert gumbel_q_bounds(games.make("tictactoe"), SearchConfig()) is None
    with pytest.raises(ValueError, match="two-player"):
        gumbel_q_bounds(games.make("gym:CartPole-v1"), fixed)
    # The tree's range needs no bounds from the game: any game takes it.
    tree = SearchConfig(gumbel=True, gumbel_q_bounds="tree")
    assert gumbel_q_bounds(games.make("gym:CartPole-v1"), tree) == "tree"
    # The policy target's bounds: the search's unless said, and fixed ones checked alike.
    assert gumbel_q_bounds(games.make("gym:CartPole-v1"), tree, target=True) == "tree"
    mixed = SearchConfig(gumbel=True, gumbel_q_bounds="tree", gumbel_target_q_bounds="per_node")
    assert gumbel_q_bounds(games.make("gym:CartPole-v1"), mixed, target=True) is None
    with pytest.raises(ValueError, match="gumbel_target_q_bounds = fixed"):
        gumbel_q_bounds(games.make("gym:CartPole-v1"),
                        SearchConfig(gumbel=True, gumbel_target_q_bounds="fixed"), target=True)


def test_the_policy_targets_q_bounds_reach_self_play_and_reanalysis_only_where_set():
    from selfplay.algorithms import gumbel_knobs
    from selfplay.config import SearchConfig

    game = games.make("gym:CartPole-v1")
    assert "target_q_bounds" not in gumbel_knobs(game, SearchConfig(gumbel=True), self_play=True)
    mixed = SearchConfig(gumbel=True, gumbel_q_bounds="tree", gumbel_target_q_bounds="per_node")
    for self_play in (True, False):
        knobs = gumbel_knobs(game, mixed, self_play=self_play)
        assert knobs["q_bounds"] == "tree" and knobs["target_q_bounds"] is None


def test_gumbel_c_scale_sets_how_far_q_moves_the_policy_target(monkeypatch):
    """search.gumbel_c_scale reaches self-play's search and reanalysis (with the fixed Q bounds
    self-play uses; reanalysis took per-node bounds before). What c_scale does inside the search
    is the engine's (tests/engine/test_search.py, the completed-Q target)."""
    import engine
    from selfplay.algorithms import muzero

    game, config, net = _setup(overrides=["search.gumbel=true", "search.gumbel_c_scale=0.1",
                                          "search.gumbel_q_bounds=fixed"])
    seen = []
    real = engine.gumbel_search
    monkeypatch.setattr(engine, "gumbel_search",
                        lambda model, **kw: seen.append(kw) or real(model, **kw))
    Actor(game, net, config.search, config.selfplay, np.random.default_rng(0)).play_move()
    assert seen[-1]["c_scale"] == 0.1 and seen[-1]["q_bounds"] == (-1.0, 1.0)
    mz = load_config("tictactoe", None, ["search.gumbel=true", "search.gumbel_c_scale=0.1",
                                         "search.gumbel_q_bounds=fixed",
                                         "muzero.reanalyze_fraction=1"], algorithm="muzero")
    mz_net = build_network(game, mz, seed=0)
    buffer_actor = Actor(game, mz_net, mz.search, dataclasses.replace(
        mz.selfplay, num_parallel_games=4), np.random.default_rng(0), algorithm=muzero)
    trajectories = _play_games(buffer_actor, 4)
    from selfplay.training.trainer import _new_buffer
    buffer = _new_buffer(game, mz)
    for trajectory in trajectories:
        buffer.add_trajectory(trajectory, discount=game.discount)
    muzero.reanalyze(buffer, buffer.sample(4, np.random.default_rng(1)), mz_net, game, mz,
                     np.random.default_rng(2))
    assert seen[-1]["c_scale"] == 0.1 and seen[-1]["q_bounds"] == (-1.0, 1.0)
    # and the default, 1, as the Gumbel paper
    sharp, soft = (Actor(game, net, dataclasses.replace(config.search, gumbel_c_scale=c),
                         config.selfplay, np.random.default_rng(0)) for c in (1.0, 0.1))
    for actor in (sharp, soft):
        actor.play_move()
    assert seen[-1]["c_scale"] == 0.1 and seen[-2]["c_scale"] == 1.0



def test_learner_reduces_loss_on_a_fixed_batch():
    game, config, net = _setup()
    rng = np.random.default_rng(0)
    batch = _varied_batch(game, rng)
    obs, legal = batch.observations, batch.legal_masks
    learner = Learner(net, dataclasses.replace(config.learner, lr=1e-2), rng=rng)
    first = learner.train_step(batch)["loss"]
    for _ in range(30):
        last = learner.train_step(batch)["loss"]
    assert last < 0.5 * first
    assert learner.version == 31
    with torch.no_grad():
        logits, value = net.eval()(torch.from_numpy(obs))
    masked = logits.masked_fill(~torch.from_numpy(legal), -1e9)
    assert (masked.argmax(dim=1).numpy() == legal.argmax(axis=1)).mean() > 0.9
    assert abs(float(value.mean()) - 0.5) < 0.2


def _varied_batch(game, rng, size=64):
    """``size`` distinct early positions (batch norm needs variety); target: the first legal
    move, value 0.5."""
    states = []
    while len(states) < size:
        state = game.new_initial_state()
        for _ in range(rng.integers(0, 5)):
            state.apply_action(int(rng.choice(state.legal_actions())))
        states.append(state)
    obs = np.stack([s.observation(s.current_player()) for s in states])
    legal = np.stack([s.legal_actions_mask() for s in states])
    policy = np.zeros((size, game.num_actions), np.float32)
    policy[np.arange(size), legal.argmax(axis=1)] = 1.0
    return TrainingBatch(obs, legal, policy, np.full(size, 0.5, np.float32))


def test_under_ema_decay_the_weights_that_play_are_the_moving_average():
    game, config, net = _setup()
    batch = _varied_batch(game, np.random.default_rng(0))
    learner = Learner(net, dataclasses.replace(config.learner, lr=1e-2, ema_decay=0.15),
                      rng=np.random.default_rng(0))
    expected = {k: v.detach().clone() for k, v in net.state_dict().items()}
    for t in range(4):
        learner.train_step(batch)
        decay = min(0.15, (1 + t) / (10 + t))  # 0.1 at the first step (warm-up), then 0.15
        for name, value in net.state_dict().items():
            expected[name] = (decay * expected[name] + (1 - decay) * value
                              if value.is_floating_point() else value.clone())
    playing, own = learner.play_state(), net.state_dict()
    assert playing.keys() == own.keys()
    for name in own:
        torch.testing.assert_close(playing[name], expected[name], rtol=1e-5, atol=1e-6)
    moved = [n for n in own if own[n].is_floating_point() and not torch.equal(playing[n], own[n])]
    assert len(moved) > len(own) // 2  # the average is not the net's own weights
    counts = [n for n in own if not own[n].is_floating_point()]
    assert counts and all(torch.equal(playing[n], own[n]) for n in counts)  # copied, not averaged
    # restored from a checkpoint's weights, or started again from the net's
    learner.load_average(expected)
    assert all(torch.equal(learner.play_state()[k], expected[k]) for k in own)
    learner.load_average(None)
    assert all(torch.equal(learner.play_state()[k], own[k]) for k in own)
    # off (the default): the net's own weights play
    plain = Learner(net, config.learner, rng=np.random.default_rng(0))
    assert plain.average is None and plain.play_state().keys() == own.keys()
    assert all(torch.equal(plain.play_state()[k], own[k]) for k in own)


def test_reanalysis_takes_a_target_network_copied_again_every_n_steps(monkeypatch):
    from selfplay.training import trainer

    game, config, net = _setup()
    batch = _varied_batch(game, np.random.default_rng(0))
    learner = Learner(net, dataclasses.replace(config.learner, lr=1e-2),
                      rng=np.random.default_rng(0))
    assert learner.target_net(0) is net  # off: reanalysis searches with the net itself
    start = {k: v.clone() for k, v in net.state_dict().items()}
    target = learner.target_net(3)
    for _ in range(2):
        learner.train_step(batch)
        assert learner.target_net(3) is target  # under 3 steps old: the same copy
    assert all(torch.equal(target.state_dict()[k], start[k]) for k in start)
    assert not all(torch.equal(net.state_dict()[k], start[k]) for k in start)
    assert not any(p.requires_grad for p in target.parameters())
    learner.train_step(batch)
    fresh = learner.target_net(3)
    assert fresh is not target
    assert all(torch.equal(fresh.state_dict()[k], net.state_dict()[k]) for k in start)
    # the trainer's learning step hands the batch builder the target network
    seen = []

    def make_batch(buffer, sample, rng, *, game, config, net):
        seen.append(net)
        return batch

    monkeypatch.setattr(learner.algorithm, "make_batch", make_batch)
    buffer = trainer._new_buffer(game, config)
    buffer.add_game(batch.observations, batch.legal_masks, batch.policies, batch.values,
                    np.zeros(len(batch.values), np.int64))
    aged = dataclasses.replace(config, muzero=dataclasses.replace(config.muzero,
                                                                  reanalyze_target_steps=3))
    trainer.learning_step(buffer, learner, game=game, config=aged)
    trainer.learning_step(buffer, learner, game=game, config=config)
    assert seen == [fresh, net]


def test_augmentation_keeps_observation_policy_and_mask_consistent():
    game = games.make("connect4")
    state = game.state_from_actions([0, 0, 1])
    obs = state.observation(state.current_player())[None]
    legal = state.legal_actions_mask()[None]
    policy = np.zeros((1, 7), np.float32)
    policy[0, 1] = 1.0
    batch = TrainingBatch(np.repeat(obs, 32, 0), np.repeat(legal, 32, 0),
                          np.repeat(policy, 32, 0), np.zeros(32, np.float32))
    out = augment(batch, game.symmetries, np.random.default_rng(0))
    mirrored = game.state_from_actions([6, 6, 5])
    for i in range(32):
        if out.policies[i, 5] == 1.0:  # the mirror image
            np.testing.assert_array_equal(out.observations[i],
                                          mirrored.observation(mirrored.current_player()))
        else:
            np.testing.assert_array_equal(out.observations[i], obs[0])
    assert {int(p.argmax()) for p in out.policies} == {1, 5}


def test_learning_rate_schedules():
    _, config, _ = _setup()
    step = dataclasses.replace(config.learner, lr=1.0, lr_schedule="step", lr_decay_steps=10,
                               lr_decay_factor=0.1)
    assert learning_rate(step, 9) == 1.0 and learning_rate(step, 10) == pytest.approx(0.1)
    cosine = dataclasses.replace(step, lr_schedule="cosine")
    assert learning_rate(cosine, 0) == 1.0 and learning_rate(cosine, 10) == pytest.approx(0.0)
    assert learning_rate(cosine, 5) == pytest.approx(0.5)
    floor = dataclasses.replace(cosine, lr_final_factor=0.1)
    assert learning_rate(floor, 10) == pytest.approx(0.1)
    assert learning_rate(floor, 5) == pytest.approx(0.55)
    budget = dataclasses.replace(floor, lr_schedule="cosine_budget")
    # follows the budget's share, not the step; without a budget it falls back to the steps
    assert learning_rate(budget, 9, budget_spent=0.0) == 1.0
    assert learning_rate(budget, 0, budget_spent=0.5) == pytest.approx(0.55)
    assert learning_rate(budget, 0, budget_spent=1.3) == pytest.approx(0.1)
    assert learning_rate(budget, 5) == pytest.approx(0.55)
    assert learning_rate(cosine, 0, budget_spent=0.5) == 1.0  # plain cosine ignores the budget


def test_importance_weights_scale_the_loss():
    game, config, net = _setup()
    state = game.new_initial_state()
    obs = np.stack([state.observation(0)] * 2)
    legal = np.stack([state.legal_actions_mask()] * 2)
    policy = np.full((2, 9), 1 / 9, np.float32)
    values = np.array([1.0, -1.0], np.float32)
    learner = Learner(net, dataclasses.replace(config.learner, lr=1e-9), rng=np.random.default_rng(0))
    plain = learner.train_step(TrainingBatch(obs, legal, policy, values))
    errors = learner.last_value_errors.copy()
    weighted = learner.train_step(TrainingBatch(obs, legal, policy, values,
                                                np.array([1.0, 0.0], np.float32)))
    # value loss with weights (1, 0) keeps only the first sample's squared error, halved
    assert weighted["value_loss"] == pytest.approx(errors[0] ** 2 / 2, rel=1e-2)
    assert plain["value_loss"] == pytest.approx((errors ** 2).mean(), rel=1e-2)


def test_prioritised_training_run_updates_priorities(tmp_path):
    from selfplay.training.trainer import train

    config = load_config("tictactoe", None, [
        "selfplay.num_parallel_games=4", "search.num_simulations=4", "buffer.prioritized=true",
        "learner.min_buffer_positions=40", "learner.batch_size=16", "run.arena_games=0",
        "run.checkpoint_every_steps=100"])
    train("tictactoe", config, tmp_path, steps=5, progress=False)
    from selfplay.replay.buffer import ReplayBuffer

    buffer = ReplayBuffer.load(tmp_path / "buffer.npz")
    batch = buffer.sample(256, np.random.default_rng(0))
    assert len(set(np.round(batch.probabilities, 12))) > 1  # priorities are no longer uniform


def test_the_evaluator_backend_is_chosen_by_name_and_auto_falls_back_to_torch(monkeypatch):
    import sys

    from networks import CachedEvaluator
    from selfplay.algorithms.alphazero import evaluator_for

    game = games.make("tictactoe")
    net = build_network(game, load_config("tictactoe"), seed=0)
    plain = evaluator_for(net, 0, "torch")
    assert isinstance(plain, NetworkEvaluator)
    cached = evaluator_for(net, 128, "torch")
    assert isinstance(cached, CachedEvaluator) and cached.entries == 128
    monkeypatch.setitem(sys.modules, "openvino", None)  # OpenVINO absent
    monkeypatch.delitem(sys.modules, "networks.openvino_evaluator", raising=False)
    assert isinstance(evaluator_for(net, 0, "auto"), NetworkEvaluator)
    with pytest.raises(ValueError, match=r"pip install 'zeroplay\[openvino\]'"):
        evaluator_for(net, 0, "openvino")


@pytest.mark.parametrize("mode, conv, channels_last", [
    ("auto", True, True), ("off", True, False), ("auto", False, False), ("bf16", True, True)])
def test_the_training_steps_memory_format_follows_the_precision_mode(mode, conv, channels_last):
    from networks import AlphaZeroNet
    shape = (2, 6, 7) if conv else (42,)
    net = AlphaZeroNet(shape, 7, blocks=1, channels=8, hidden=8)
    config = dataclasses.replace(_setup()[1].learner, mixed_precision=mode)
    learner = Learner(net, config, rng=np.random.default_rng(0))
    assert learner.channels_last == channels_last
    if conv and channels_last:
        weight = next(p for p in net.parameters() if p.dim() == 4)
        assert weight.is_contiguous(memory_format=torch.channels_last)


def test_gumbel_rounds_in_one_call_reach_self_play_and_reanalysis(monkeypatch):
    """search.gumbel_batch_rounds: the actor's searches make one model call per round of
    sequential halving (tic-tac-toe's first move, 9 actions, 8 simulations each to its own
    action: one call of 8 leaves per game), and MuZero's reanalysis passes it on."""
    from selfplay.algorithms import muzero
    from selfplay.replay import ReplayBuffer

    def steps_per_move(rounds):
        game, config, net = _setup(overrides=["search.gumbel=true",
                                              f"search.gumbel_batch_rounds={rounds}"])
        actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
        calls, step = [], actor.model.step
        actor.model.step = lambda *args: calls.append(len(args[0])) or step(*args)
        actor.play_move()
        return calls

    assert steps_per_move("false") == [8] * 8  # one leaf per game per call
    assert steps_per_move("true") == [64]  # the first round: 8 games x 8 actions, one call
    seen = []
    real = muzero.run_search
    monkeypatch.setattr(muzero, "run_search", lambda model, **kwargs: seen.append(
        kwargs["gumbel_knobs"]["batch_rounds"]) or real(model, **kwargs))
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, ["search.gumbel=true", "search.num_simulations=4",
                                             "search.gumbel_batch_rounds=true",
                                             "muzero.reanalyze_fraction=0.5"], algorithm="muzero")
    net = muzero.build_network(game, config, seed=0)
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0),
                  algorithm=muzero)
    buffer = ReplayBuffer(500, game.observation_shape, game.num_actions)
    while len(buffer) < 50:
        for t in actor.play_move():
            buffer.add_trajectory(t)
    rng = np.random.default_rng(0)
    muzero.make_batch(buffer, buffer.sample(8, rng), rng, game=game, config=config, net=net)
    assert seen == [True]
