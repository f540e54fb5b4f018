"""MuZero's diagnostics: the per-unroll-step losses and errors the learner reports, and
bench/model_rollouts.py's measures, on hand-set models whose errors are known."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from networks.muzero import InitialInference, RecurrentInference
from selfplay.algorithms import muzero

A = 3
S = 4  # support size of the stub's values and rewards: 2 S + 1 = 9 logits
ROOT = Path(__file__).resolve().parents[2]


class StepNet:
    """A MuZeroNet stand-in: the hidden state counts the steps unrolled; step k predicts the
    value ``values[k]`` and the reward ``rewards[k]`` (scalars as given, uniform logits)."""

    support_size = reward_support_size = S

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


class Learner:  # what muzero.loss needs of the learner
    class algorithm_config:
        consistency_weight = 0.0
        value_loss_weight = 1.0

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
    # the totals are the steps' terms, the unrolled ones weighted 1/K
    assert metrics["value_loss"] == pytest.approx(uniform * (1 + 2 / 2))
    assert metrics["value_error"] == pytest.approx(metrics["value_error_k0"])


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
