"""EfficientZero's value prefix: the net's LSTM head, and search taking each edge's reward apart
from two prefixes with the LSTM reset below every depth that is a multiple of the horizon."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

from engine import gumbel_search, puct_search
from networks import LearnedModel, MuZeroNet
from tests.networks.helpers import make_net, observations

torch.set_num_threads(1)

FLAT = dict(observation_shape=(4,), num_actions=3, blocks=1, channels=16, hidden=8,
            support_size=10, reward_support_size=10, value_prefix=8, value_prefix_horizon=2)
BOARD = dict(observation_shape=(2, 5, 5), num_actions=25, blocks=1, channels=8, hidden=8,
             support_size=5, reward_support_size=5, value_prefix=6, value_prefix_horizon=3)


class CountingPrefixNet(nn.Module):
    """A hand-set value-prefix model: action a earns a reward of a + 1 at every step, and the
    LSTM state's first unit is the sum of the rewards since its reset, which the head reports
    as the prefix. Records the state each step is given."""

    num_actions = 3
    observation_shape = (1,)
    hidden_shape = (1,)
    value_prefix = 2
    value_prefix_horizon = 2

    def __init__(self):
        super().__init__()
        self.states_in = []

    def initial_inference(self, obs):
        return SimpleNamespace(hidden=torch.zeros(len(obs), 1),
                               policy_logits=torch.zeros(len(obs), 3),
                               value_scalar=torch.zeros(len(obs)))

    def recurrent_inference(self, hidden, actions, lstm_state=None):
        k = len(actions)
        before = torch.zeros(k) if lstm_state is None else lstm_state[0][:, 0]
        self.states_in.append(before.clone())
        prefix = before + actions.float() + 1
        state = torch.stack([prefix, torch.zeros(k)], 1)
        return SimpleNamespace(hidden=hidden, reward_scalar=prefix,
                               policy_logits=torch.zeros(k, 3), value_scalar=torch.zeros(k),
                               lstm_state=(state, state.clone()))


def test_search_takes_each_edges_reward_apart_and_resets_at_the_horizon():
    net = CountingPrefixNet()
    model = LearnedModel(net, 1, 6)
    model.set_roots(np.zeros((1, 1), np.float32))
    model.root(np.array([0]))
    row = np.array([0])
    # One path root -> 1 -> 2 -> 3 -> 4 with actions 0, 1, 2, 0 (rewards 1, 2, 3, 1).
    rewards = []
    for parent, action in enumerate((0, 1, 2, 0)):
        out = model.step(row, np.array([parent]), np.array([action]), np.array([parent + 1]))
        rewards.append(float(out.reward[0]))
    assert rewards == [1.0, 2.0, 3.0, 1.0]
    # Reset below depths 0 and 2: the states given are 0, 1 (after the first step), 0, 3.
    assert [float(s[0]) for s in net.states_in] == [0.0, 1.0, 0.0, 3.0]
    # A second child of node 1 (depth 1) continues node 1's state: prefix 1 + 3, reward 3.
    out = model.step(row, np.array([1]), np.array([2]), np.array([5]))
    assert float(out.reward[0]) == 3.0 and float(net.states_in[-1][0]) == 1.0
    # The kept subtree carries prefixes, states and depths with its latents.
    model.reindex(row, np.array([3]), np.array([0]))
    out = model.step(row, np.array([0]), np.array([1]), np.array([1]))
    assert float(out.reward[0]) == 2.0 and float(net.states_in[-1][0]) == 3.0


def test_two_player_models_refuse_a_value_prefix():
    net = CountingPrefixNet()
    with pytest.raises(ValueError, match="two-player"):
        LearnedModel(net, 1, 4, num_players=2)


@pytest.mark.parametrize("kwargs", [FLAT, BOARD], ids=["flat", "board"])
def test_the_real_nets_search_rewards_are_its_prefix_differences(kwargs):
    net = make_net(MuZeroNet, kwargs)
    horizon = kwargs["value_prefix_horizon"]
    model = LearnedModel(net, 2, 8, autocast_bf16=False)
    obs = observations(kwargs, 2)
    model.set_roots(obs)
    model.root(np.arange(2))
    rows = np.arange(2)
    actions = np.array([[0, 1], [2, 0], [1, 1], [0, 2], [1, 0]])
    got = [model.step(rows, np.full(2, d), actions[d], np.full(2, d + 1)).reward
           for d in range(len(actions))]
    # The same path unrolled by hand, the state reset below depths 0, horizon, 2 horizon, ...
    expected, state, before = [], None, torch.zeros(2)
    with torch.no_grad():
        hidden = net.initial_inference(obs).hidden
        for d in range(len(actions)):
            if d % horizon == 0:
                state, before = None, torch.zeros(2)
            step = net.recurrent_inference(hidden, torch.as_tensor(actions[d]), state)
            expected.append((step.reward_scalar - before).numpy())
            hidden, state, before = step.hidden, step.lstm_state, step.reward_scalar
    np.testing.assert_allclose(np.array(got), np.array(expected), rtol=1e-5, atol=1e-5)
    # Both searches run over it.
    for search in (puct_search, gumbel_search):
        model.set_roots(obs)
        out = search(model, num_simulations=7, rng=np.random.default_rng(0))
        assert np.isfinite(out.root_value).all()


def test_spec_round_trip_and_nets_without_a_prefix_keep_their_spec():
    net = make_net(MuZeroNet, FLAT)
    rebuilt = MuZeroNet.from_spec(net.spec())
    rebuilt.load_state_dict(net.state_dict())
    assert rebuilt.value_prefix == 8 and rebuilt.value_prefix_horizon == 2
    plain = make_net(MuZeroNet, {**FLAT, "value_prefix": 0})
    assert "value_prefix" not in plain.spec() and "value_prefix_horizon" not in plain.spec()
    step = plain.recurrent_inference(plain.initial_inference(observations(FLAT, 2)).hidden,
                                     torch.tensor([0, 1]))
    assert step.lstm_state is None
    with pytest.raises(ValueError, match="value_prefix_horizon"):
        MuZeroNet(**{**FLAT, "value_prefix_horizon": 0})


def test_the_lstm_runs_in_float32_under_bf16_autocast():
    net = make_net(MuZeroNet, BOARD)
    hidden = net.initial_inference(observations(BOARD, 4)).hidden
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        step = net.recurrent_inference(hidden, torch.tensor([0, 1, 2, 3]))
    assert all(part.dtype == torch.float32 for part in step.lstm_state)
