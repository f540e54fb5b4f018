"""MuZero's diagnostics: the per-unroll-step losses and errors the learner reports, and
bench/model_rollouts.py's measures, on hand-set models whose errors are known."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from networks.muzero import InitialInference, RecurrentInference
from selfplay.algorithms import muzero
from tests.conftest import bench_script

A = 3
S = 4  # support size of the stub's values and rewards: 2 S + 1 = 9 logits
ROOT = Path(__file__).resolve().parents[2]


class StepNet:
    """A MuZeroNet stand-in: the hidden state counts the steps unrolled; step k predicts the
    value ``values[k]`` and the reward ``rewards[k]`` (scalars as given, uniform logits)."""

    support_size = reward_support_size = S
    transformed = True  # supports over h(x), as MuZeroNet's default

    def __init__(self, values, rewards, policy_logits=(0.0,) * A):
        self.values, self.rewards = values, rewards
        self.policy_logits = torch.tensor(policy_logits, dtype=torch.float32)

    def _heads(self, hidden):
        n, k = len(hidden), int(hidden[0, 0])
        return (self.policy_logits.expand(n, -1).clone(), torch.zeros(n, 2 * S + 1),
                torch.full((n,), float(self.values[k])))

    def initial_inference(self, obs):
        hidden = torch.zeros(len(obs), 1)
        policy, value_logits, value = self._heads(hidden)
        return InitialInference(hidden, policy, value, value_logits)

    def recurrent_inference(self, hidden, actions):
        hidden = hidden + 1
        policy, value_logits, value = self._heads(hidden)
        k = int(hidden[0, 0])
        return RecurrentInference(hidden, torch.full((len(hidden),), float(self.rewards[k])),
                                  torch.zeros(len(hidden), 2 * S + 1), policy, value,
                                  value_logits)


class EndNet(StepNet):
    """StepNet with an end head that says logit 2 (chance 0.881) at every unrolled step."""

    def recurrent_inference(self, hidden, actions):
        out = super().recurrent_inference(hidden, actions)
        return out._replace(end_logit=torch.full((len(hidden),), 2.0))


class Learner:  # what muzero.loss needs of the learner
    class algorithm_config:
        consistency_weight = 0.0
        value_loss_weight = 1.0
        reward_loss_weight = 1.0
        end_loss_weight = 0.0
        mask_root_policy = False

    tensor = staticmethod(lambda a, dtype=None: torch.as_tensor(np.asarray(a, dtype)))
    prepare_input = staticmethod(lambda x: x)
    autocast = staticmethod(lambda: torch.autocast("cpu", enabled=False))


def _batch():
    """Two unrolls of K = 2: row 0 stays inside its game; row 1's game ends with its first move
    (a win, reward 1), so its steps 1 and 2 are absorbing."""
    return muzero.UnrollBatch(
        observations=np.zeros((2, 1), np.float32), legal_masks=np.ones((2, A), bool),
        actions=np.zeros((2, 2), np.int64),
        values=np.array([[0.5, -0.5, 0.25], [1.0, 0.0, 0.0]], np.float32),
        rewards=np.array([[0, 0, 0.5], [0, 1, 0]], np.float32),
        policies=np.full((2, 3, A), 1.0 / A, np.float32),
        inside=np.array([[True, True, True], [True, False, False]]))


def test_the_loss_reports_each_unroll_steps_losses_and_errors():
    # predicted values 0.1, 0.2, 0.3 at k = 0, 1, 2; rewards 0.4 (k = 1), 0.6 (k = 2)
    net = StepNet(values=[0.1, 0.2, 0.3], rewards=[0.0, 0.4, 0.6])
    _, metrics, _ = muzero.loss(net, _batch(), Learner())
    uniform = math.log(2 * S + 1)  # cross-entropy of any target under uniform logits
    for k in range(3):
        assert metrics[f"value_k{k}"] == pytest.approx(uniform)
        assert metrics[f"policy_k{k}"] == pytest.approx(math.log(A))
    assert "reward_k0" not in metrics and "reward_error_k0" not in metrics
    for k in (1, 2):
        assert metrics[f"reward_k{k}"] == pytest.approx(uniform)
    # value errors over the rows inside: k0 |0.1-0.5|, |0.1-1|; k1 |0.2+0.5|; k2 |0.3-0.25|
    assert metrics["value_error_k0"] == pytest.approx((0.4 + 0.9) / 2)
    assert metrics["value_error_k1"] == pytest.approx(0.7)
    assert metrics["value_error_k2"] == pytest.approx(0.05)
    # rewards of real moves: k1 from both rows (|0.4-0|, |0.4-1|); k2 from row 0 (|0.6-0.5|)
    assert metrics["reward_error_k1"] == pytest.approx((0.4 + 0.6) / 2)
    assert metrics["reward_error_k2"] == pytest.approx(0.1)
    # the absorbing steps of row 1 (targets 0): 0.2 and 0.3
    assert metrics["value_error_past_end"] == pytest.approx(0.25)
    # the moves with a reward: row 1's win at k1 (|0.4 - 1|) and row 0's 0.5 at k2 (|0.6 - 0.5|)
    assert metrics["reward_error_nonzero"] == pytest.approx((0.6 + 0.1) / 2)
    # the totals are the steps' terms, the unrolled ones weighted 1/K
    assert metrics["value_loss"] == pytest.approx(uniform * (1 + 2 / 2))
    assert metrics["value_error"] == pytest.approx(metrics["value_error_k0"])


def test_the_total_weighs_the_value_and_reward_terms_by_their_config_weights():
    net = StepNet(values=[0.1, 0.2, 0.3], rewards=[0.0, 0.4, 0.6])

    class Weighted(Learner):
        class algorithm_config(Learner.algorithm_config):
            value_loss_weight = 0.25
            reward_loss_weight = 8.0

    total, metrics, _ = muzero.loss(net, _batch(), Weighted())
    assert float(total) == pytest.approx(metrics["policy_loss"] + 0.25 * metrics["value_loss"]
                                         + 8.0 * metrics["reward_loss"])
    _, unweighted, _ = muzero.loss(net, _batch(), Learner())  # the terms themselves do not move
    assert metrics["reward_loss"] == pytest.approx(unweighted["reward_loss"])


def test_the_end_head_trains_on_the_ended_steps_where_they_are_facts():
    """Row 1 ended with its first move: steps 1 and 2 are ended; row 0 stays inside. The stub's
    end head says logit 2 (chance 0.881) at every step; with row 1's step 2 unknown (as past an
    open end) it trains nothing there."""
    class WithEnd(Learner):
        class algorithm_config(Learner.algorithm_config):
            end_loss_weight = 0.5

    net = EndNet(values=[0.1, 0.2, 0.3], rewards=[0.0, 0.4, 0.6])
    batch = _batch()
    ended = ~batch.inside
    known = np.ones_like(ended)
    p = 1 / (1 + math.exp(-2.0))
    stay, end = -math.log(1 - p), -math.log(p)  # the cross-entropy of going on, of ending
    total, metrics, _ = muzero.loss(net, dataclasses.replace(batch, ended=ended,
                                                             ended_known=known), WithEnd())
    # row 0: two steps that go on, row 1: two that ended, each weighted 1/K
    assert metrics["end_loss"] == pytest.approx((stay + end) / 2)
    assert metrics["end_chance_past_end"] == metrics["end_chance_inside"] == pytest.approx(p)
    assert float(total) == pytest.approx(metrics["policy_loss"] + metrics["value_loss"]
                                         + metrics["reward_loss"] + 0.5 * metrics["end_loss"])
    known[1, 2] = False
    _, masked, _ = muzero.loss(net, dataclasses.replace(batch, ended=ended, ended_known=known),
                               WithEnd())
    assert masked["end_loss"] == pytest.approx((stay + end / 2) / 2)
    _, none, _ = muzero.loss(net, batch, WithEnd())  # no end targets: no end terms
    assert "end_loss" not in none


def test_steps_beyond_the_first_past_an_open_end_train_no_value_and_no_reward():
    """Row 1's game was truncated (or is a segment that goes on) after its first move: its
    step 1 is the end's bootstrap, a target; step 2 is unknown, not an absorbing zero."""
    net = StepNet(values=[0.1, 0.2, 0.3], rewards=[0.0, 0.4, 0.6])
    batch = muzero.UnrollBatch(**{**_batch().__dict__,
                                  "known": np.array([[True, True, True], [True, True, False]])})
    _, metrics, _ = muzero.loss(net, batch, Learner())
    uniform = math.log(2 * S + 1)
    # per sample: row 0 u + (u + u) / 2, row 1 u + (u + 0) / 2; their mean
    assert metrics["value_loss"] == pytest.approx(uniform * 1.75)
    assert metrics["reward_loss"] == pytest.approx(uniform * 0.75)
    assert metrics["value_k2"] == pytest.approx(uniform)  # the mean over the known rows
    assert metrics["value_error_past_end"] == pytest.approx(0.2)  # row 1's k1 only
    _, every_step, _ = muzero.loss(net, _batch(), Learner())
    assert every_step["value_loss"] == pytest.approx(uniform * 2)


def test_policy_losses_per_step_count_only_the_steps_with_a_policy_target():
    batch = _batch()
    batch = muzero.UnrollBatch(**{**batch.__dict__, "policies": np.tile(
        np.array([1.0, 0, 0], np.float32), (2, 3, 1)),
        "full_search": np.array([[True, False, True], [True, False, False]])})
    net = StepNet(values=[0, 0, 0], rewards=[0, 0, 0], policy_logits=(math.log(2), 0, 0))
    _, metrics, _ = muzero.loss(net, batch, Learner())
    expected = -math.log(2 / 4)  # probability 2/4 on the target move
    assert metrics["policy_k0"] == pytest.approx(expected)
    assert metrics["policy_k1"] == 0.0  # no row has a policy target at k = 1
    assert metrics["policy_k2"] == pytest.approx(expected)


def test_the_roots_policy_learns_that_illegal_moves_get_no_prior():
    """The root's policy loss is on the unmasked logits (as every unrolled step's): prior on an
    illegal move costs loss there, so f learns what the tree below the root, with no mask, needs.
    muzero.mask_root_policy keeps the old loss, which never sees the illegal moves."""
    batch = _batch()
    legal = np.array([[False, True, True]] * 2)  # move 0 is illegal at both roots
    batch = muzero.UnrollBatch(**{**batch.__dict__, "legal_masks": legal, "policies": np.tile(
        np.array([0.0, 1.0, 0.0], np.float32), (2, 3, 1))})
    net = StepNet(values=[0, 0, 0], rewards=[0, 0, 0], policy_logits=(math.log(2), 0, 0))
    _, metrics, _ = muzero.loss(net, batch, Learner())
    assert metrics["policy_k0"] == pytest.approx(math.log(4))  # 1/4 left on the target move

    class MaskedLearner(Learner):
        class algorithm_config(Learner.algorithm_config):
            mask_root_policy = True

    _, masked, _ = muzero.loss(net, batch, MaskedLearner())
    assert masked["policy_k0"] == pytest.approx(math.log(2))  # the illegal move's share unseen
    assert masked["policy_k1"] == metrics["policy_k1"] == pytest.approx(math.log(4))


def _script(name="model_rollouts"):
    return bench_script(name)


def _tictactoe(moves):
    import games

    return games.play_actions(games.make("tictactoe"), moves)


def test_the_rollout_script_measures_a_hand_set_model():
    """X (player 0) to move at both roots; the line's first move is given, then the stub's policy
    (always the centre, 4, where legal)."""
    import games

    script = _script()
    game = games.make("tictactoe")
    # root 0: X wins at once with 2 (X on 0, 1; O on 3, 4: the centre is taken); the real value
    # of the line is 1 for X, the model says 0.5
    # root 1: the empty board, X plays the centre first
    roots = [_tictactoe([0, 3, 1, 4]), _tictactoe([])]
    net = StepNet(values=[0.5, -0.25, 0.0], rewards=[0.0, 1.0, 0.0],
                  policy_logits=(0, 0, 0, 0, 1, 0, 0, 0, 0))

    def choose(states):  # the centre where legal, else the first legal move
        return np.array([4 if s.legal_actions_mask()[4] else int(np.flatnonzero(
            s.legal_actions_mask())[0]) for s in states])

    real = script.real_lines(game, roots, 2, np.random.default_rng(0),
                             first_moves=np.array([2, 4]), choose=choose)
    np.testing.assert_array_equal(real.inside, [[True, False, False], [True, True, True]])
    np.testing.assert_allclose(real.rewards[0], [0, 1, 0])  # the winning move's reward
    assert real.wins[0].tolist() == [False, False, True] + [False] * 6 and not real.wins[1].any()
    np.testing.assert_array_equal(real.actions[1], [4, 0])  # the centre, then O's first legal
    # root 0's line is X's win (1 for X, 0 past the end); root 1's, X 4 then the first legal
    # move each time (O 0, X 1, O 2, ... X 8), a draw
    np.testing.assert_allclose(real.values, [[1, 0, 0], [0, 0, 0]])
    model = script.model_rollouts(net, real.observations, real.actions)
    np.testing.assert_allclose(model.values, [[0.5, -0.25, 0.0]] * 2)
    np.testing.assert_allclose(model.rewards, [[0.0, 1.0, 0.0]] * 2)
    report = script.measures(real, model, solver_values=np.array([1.0, 0.0], np.float32),
                             search_moves=np.array([2, 4]))
    k0, k1, k2 = report["by_step"]
    assert k0["inside"] == 2 and k1["inside"] == 1
    assert k0["value_error"] == pytest.approx((0.5 + 0.5) / 2)  # |0.5 - 1| and |0.5 - 0|
    assert k1["value_error"] == pytest.approx(0.25)
    assert k1["value_past_end"] == pytest.approx(0.25)  # root 0 after its winning move
    # the reward of the move into k1: root 0 won (1 predicted, 1 real), root 1 did not (1 vs 0)
    assert k1["reward_error"] == pytest.approx(0.5)
    assert k2["reward_error"] == pytest.approx(0.0)  # root 1's second move, 0 both
    assert k2["reward_past_end"] == pytest.approx(0.0)
    # the stub's best move is the centre: taken at root 0, free at root 1, taken after X's 4
    assert k0["illegal_argmax"] == pytest.approx(0.5)
    assert k1["illegal_argmax"] == pytest.approx(1.0)
    root = report["root"]
    assert root["with_win_in_one"] == 1 and root["argmax_wins"] == 0.0
    assert root["argmax_legal"] == pytest.approx(0.5)
    assert root["search_legal"] == 1.0 and root["search_wins"] == 1.0
    assert root["reward_of_winning_first_move"] == pytest.approx(1.0)
    assert root["value_error_vs_solver"] == pytest.approx((0.5 + 0.5) / 2)


def test_the_rollout_script_runs_on_a_muzero_checkpoint(tmp_path, capsys):
    import json

    import games
    from selfplay.checkpoint import save_checkpoint
    from selfplay.config import config_to_dict, load_config
    from selfplay.model_io import build_network, network_spec
    from tests.conftest import TINY_NET

    game = games.make("connect4")
    config = load_config("connect4", None, [*TINY_NET, "muzero.unroll_steps=2"],
                         algorithm="muzero")
    net = build_network(game, config, seed=0)
    path = save_checkpoint(tmp_path / "ckpt_0.pt", model_state=net.state_dict(),
                           config=config_to_dict(config), game="connect4", game_options={},
                           step=0, network_version=0, network_spec=network_spec(net))
    script = _script()
    assert script.main([str(path), "--limit", "20", "--sims", "4"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [s["k"] for s in report["by_step"]] == [0, 1, 2]
    assert report["root"]["positions"] == 20 and report["root"]["search_legal"] == 1.0
    assert report["line"] == "solver" and report["unroll_steps"] == 2
    assert 0 <= report["root"]["search_mistakes"] <= 1
    assert script.main([str(path), "--random", "8", "--sims", "0", "--line", "model",
                        "--batch-statistics"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["root"]["positions"] == 8 and report["batch_statistics"]
    assert "search_legal" not in report["root"]
    assert script.main([str(path), "--dangers", "3"]) == 2  # a board game has no deaths
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--dangers measures single-player" in err
    alphazero = tmp_path / "az.pt"
    save_checkpoint(alphazero, model_state={}, config={}, game="connect4", game_options={},
                    step=0, network_version=0, network_spec={"kind": "alphazero"})
    assert script.main([str(alphazero)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "reads MuZero checkpoints" in err  # one line, no traceback


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A 2-step MuZero tic-tac-toe run with K = 2, logging every step: its folder."""
    from selfplay.config import load_config
    from selfplay.training.trainer import train
    from tests.conftest import TINY_TRAIN

    folder = tmp_path_factory.mktemp("muzero") / "run"
    config = load_config("tictactoe", None, [*TINY_TRAIN, "muzero.unroll_steps=2",
                                             "run.log_every=1"], algorithm="muzero")
    train("tictactoe", config, folder, steps=2, progress=False)
    return folder


def test_offline_training_on_a_runs_buffer(tiny_run, tmp_path):
    """bench/muzero_offline.py trains a fresh net on a run's saved buffer and writes a
    checkpoint that loads; a bad key is one line, exit 2, nothing written."""
    import contextlib
    import io
    import json

    from selfplay.checkpoint import load_checkpoint
    from selfplay.model_io import network_from_checkpoint
    from tests.conftest import TINY_NET

    script = _script("muzero_offline")
    buffer, out = str(tiny_run / "buffer.npz"), tmp_path / "offline.pt"
    settings = [x for key in [*TINY_NET, "learner.batch_size=8", "muzero.unroll_steps=2",
                              "muzero.end_window_fraction=0.5",  # the draws near the ends,
                              "muzero.end_loss_weight=1"]  # and the end head, too
                for x in ("--set", key)]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = script.main([buffer, str(out), "--game", "tictactoe", "--steps", "3", *settings])
    assert code == 0
    report = json.loads(printed.getvalue().strip().splitlines()[-1])
    assert report["steps"] == 3 and 0 <= report["value_error_k0"] <= 2
    assert report["buffer"]["mean_stones"] >= 0
    net = network_from_checkpoint(load_checkpoint(out))
    assert net.spec()["channels"] == 8 and net.spec()["end_head"]
    assert 0 <= report.get("end_loss", -1)
    errors = io.StringIO()
    with contextlib.redirect_stderr(errors):
        code = script.main([buffer, str(tmp_path / "bad.pt"), "--game", "tictactoe",
                            "--set", "muzero.unrol_steps=2"])
    assert code == 2 and errors.getvalue().count("\n") == 1
    assert not (tmp_path / "bad.pt").exists()


def test_the_per_step_metrics_reach_metrics_jsonl(tiny_run):
    import json

    records = [json.loads(line) for line in (tiny_run / "metrics.jsonl").open()]
    logged = set().union(*records)
    assert {f"loss/{name}_k{k}" for name in ("policy", "value", "value_error")
            for k in range(3)} <= logged
    assert {"loss/reward_k1", "loss/reward_k2", "loss/reward_error_k1", "loss/reward_error_k2",
            "loss/value_error_past_end", "loss/reward_error_nonzero"} <= logged


def test_the_threat_measure_on_a_perfect_model_of_connect4():
    """--threats: every root has one blocking move and a losing line whose second move wins; a
    perfect model blocks at 100 simulations and predicts the opponent's win exactly."""
    import games
    from tests.engine.connect4_rules_model import Connect4RulesModel, bottom_row

    script, game = _script(), games.make("connect4")
    states, blocks, lines = script.threat_roots(game, 20, np.random.default_rng(3))
    for state, block, (losing, win) in zip(states, blocks, lines):
        assert not script.winning_moves(state).any()
        child = state.clone()
        child.apply_action(int(block))
        assert not script.winning_moves(child).any()
        child = state.clone()
        child.apply_action(int(losing))
        assert script.winning_moves(child)[win]
    report = script.threat_report(Connect4RulesModel(bottom_row(game)), game, states, blocks,
                                  lines, 100, np.random.default_rng(0))
    assert report["positions"] == 20
    assert report["search_blocks"] == 1.0
    assert report["reward_of_the_opponents_win"] == 1.0
    assert report["reward_of_the_opponents_win_above_half"] == 1.0
    assert report["value_for_opponent_after_no_block"] == 0.0  # the rules model's f says 0


class ActionNet:
    """A MuZeroNet stand-in for a single-player game: one step down move a predicts the value
    ``values[a]`` and the reward ``rewards[a]``; the policy head's best move is ``best``."""

    def __init__(self, values, rewards, best: int):
        self.values = torch.tensor(values, dtype=torch.float32)
        self.rewards = torch.tensor(rewards, dtype=torch.float32)
        self.logits = torch.nn.functional.one_hot(torch.tensor(best), len(values)).float()

    def initial_inference(self, obs):
        n = len(obs)
        return InitialInference(torch.zeros(n, 1), self.logits.expand(n, -1), torch.zeros(n),
                                torch.zeros(n, 2 * S + 1))

    def recurrent_inference(self, hidden, actions):
        n = len(hidden)
        return RecurrentInference(actions[:, None].float(), self.rewards[actions],
                                  torch.zeros(n, 2 * S + 1), self.logits.expand(n, -1),
                                  self.values[actions], torch.zeros(n, 2 * S + 1))


def test_the_danger_measure_on_minatar_asterix():
    """--dangers: each root has a move that ends the episode at once (so the real emulator says,
    on a clone) and one that does not; the report's figures follow from the masks for a stand-in
    model whose value one step down is known per move."""
    pytest.importorskip("minatar")
    import games

    script, game = _script(), games.make("minatar:asterix")
    rng = np.random.default_rng(0)
    states, deadly = script.danger_roots(game, 8, rng, lambda s: np.zeros(len(s), np.int64))
    assert deadly.shape == (8, game.num_actions)
    assert deadly.any(1).all() and (~deadly).any(1).all()
    for state, ends in zip(states, deadly):
        for action in range(game.num_actions):
            child = state.clone()
            child.apply_action(action)
            assert child.terminated == ends[action]
    values, rewards = [0.5, 0.1, 0.2, 0.3, 0.4], [0.0, 0.0, 1.0, 0.0, 0.0]
    net = ActionNet(values, rewards, best=0)

    class StandStill:  # a player that always plays move 0
        def choose(self, states, rng):
            return np.zeros(len(states), np.int64)

    report = script.danger_report(net, game, states, deadly, 0, rng, {"still": StandStill()})
    safe = ~deadly
    assert report["positions"] == 8
    assert report["deadly_share"] == pytest.approx(deadly.mean())
    assert report["argmax_safe"] == report["still_safe"] == pytest.approx(safe[:, 0].mean())
    assert "search_safe" not in report  # no search at 0 simulations
    v = np.broadcast_to(values, deadly.shape)
    q = np.broadcast_to(rewards, deadly.shape) + game.discount * v
    assert report["value_after_deadly"] == pytest.approx(v[deadly].mean())
    assert report["value_after_safe"] == pytest.approx(v[safe].mean())
    assert report["q_argmax_safe"] == pytest.approx(safe[:, int(np.argmax(q[0]))].mean())
    pairs = [(q[i, s] > q[i, d]) for i in range(8) for s in np.flatnonzero(safe[i])
             for d in np.flatnonzero(deadly[i])]
    assert report["q_safe_above_deadly"] == pytest.approx(np.mean(pairs))
    assert "end_chance_after_deadly" not in report

    class EndActionNet(ActionNet):  # and an end head: move a ends the episode with chance ends[a]
        end_head = True
        ends = torch.tensor([0.9, 0.5, 0.2, 0.1, 0.0])

        def recurrent_inference(self, hidden, actions):
            out = super().recurrent_inference(hidden, actions)
            chance = self.ends[actions].clamp(1e-6, 1 - 1e-6)
            return out._replace(end_logit=torch.log(chance / (1 - chance)))

    report = script.danger_report(EndActionNet(values, rewards, best=0), game, states, deadly,
                                  0, rng)
    ends = np.broadcast_to(EndActionNet.ends.numpy(), deadly.shape)
    q = np.broadcast_to(rewards, deadly.shape) + game.discount * (1 - ends) * v
    assert report["end_chance_after_deadly"] == pytest.approx(ends[deadly].mean(), abs=1e-5)
    assert report["end_chance_after_safe"] == pytest.approx(ends[safe].mean(), abs=1e-5)
    assert report["q_argmax_safe"] == pytest.approx(safe[:, int(np.argmax(q[0]))].mean())


def test_end_window_weights_give_each_head_what_a_uniform_draw_would():
    """muzero.end_window_correction: the windows' mixture (half of each batch from the last 2
    moves of terminated games) over-represents the ends; its weights 1 / (N P(i)) bring any
    per-sample mean back to the uniform one: here the share of positions near an end (4 of 19)
    and the mean of a value column, which the uncorrected draws pull toward the ends'."""
    from selfplay.replay.buffer import ReplayBuffer
    from tests.selfplay.test_replay import _game

    buffer = ReplayBuffer(100, (2, 3), 4)
    games = [_game(g, n) for g, n in enumerate((8, 6, 5))]
    buffer.add(*(np.concatenate(parts) for parts in zip(*games)), game_lengths=[8, 6, 5],
               ends=["terminated", "truncated", "terminated"])
    sample = buffer.sample(40000, np.random.default_rng(0), end_fraction=0.5, end_moves=2)

    class Muzero:
        end_window_fraction = 0.5
        end_window_correction = "value"

    weights = muzero.window_weights(sample, len(buffer), Muzero)
    near = np.isin(sample.game_ids * 100 + sample.move_indices, [6, 7, 203, 204])
    np.testing.assert_allclose(weights, np.where(near, 1 / (0.5 + 0.5 * 19 / 4), 2.0), rtol=1e-6)
    assert near.mean() == pytest.approx(0.5 + 0.5 * 4 / 19, abs=0.01)  # drawn: 0.61
    assert np.mean(weights * near) == pytest.approx(4 / 19, abs=0.01)  # weighted: uniform's
    column = sample.move_indices.astype(float)  # a per-position target, larger near the ends
    uniform = np.mean(np.concatenate([np.arange(n) for n in (8, 6, 5)]))
    assert np.mean(column) > uniform + 0.5
    assert np.mean(weights * column) == pytest.approx(uniform, abs=0.05)
    Muzero.end_window_correction = "off"
    assert muzero.window_weights(sample, len(buffer), Muzero) is None


@pytest.mark.parametrize("correction", ["value", "all"])
def test_the_window_weights_weigh_the_value_and_end_heads_or_every_loss(correction):
    """Row 0 stays inside, row 1 ended with its first move (as in the end head's test); window
    weights 1.5 and 0.5. "value" weighs each row's value and end terms, "all" its whole loss;
    the reported terms stay unweighted means."""
    class Corrected(Learner):
        class algorithm_config(Learner.algorithm_config):
            end_loss_weight = 0.5
            end_window_correction = correction

    net = EndNet(values=[0.1, 0.2, 0.3], rewards=[0.0, 0.4, 0.6])
    batch = _batch()
    batch = dataclasses.replace(batch, ended=~batch.inside, ended_known=np.ones((2, 3), bool))
    w = np.array([1.5, 0.5], np.float32)
    total, metrics, _ = muzero.loss(net, dataclasses.replace(batch, window_weights=w),
                                    Corrected())
    _, plain, _ = muzero.loss(net, batch, Corrected())
    assert metrics["value_loss"] == pytest.approx(plain["value_loss"])
    u, a = math.log(2 * S + 1), math.log(A)
    p = 1 / (1 + math.exp(-2.0))
    stay, end = -math.log(1 - p), -math.log(p)
    # per row: policy 2a / a (row 1 has no policy target past its end), value 2u each,
    # reward u each, end head (stay + stay) / 2 and (end + end) / 2
    policy, value, reward, ends = [2 * a, a], [2 * u, 2 * u], [u, u], [stay, end]
    if correction == "value":
        expected = np.mean([policy[i] + w[i] * value[i] + reward[i] + 0.5 * w[i] * ends[i]
                            for i in range(2)])
    else:
        expected = np.mean([w[i] * (policy[i] + value[i] + reward[i] + 0.5 * ends[i])
                            for i in range(2)])
    assert float(total) == pytest.approx(expected, rel=1e-5)
