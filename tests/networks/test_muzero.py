import io
import math

import pytest
import torch

from tests.networks.helpers import make_net, observations
from networks import (MuZeroNet, inverse_value_transform, min_max_scale, scalar_to_support,
                      support_to_scalar, value_transform)
from networks.muzero import encode_actions

torch.set_num_threads(1)

BOARD = dict(observation_shape=(2, 6, 7), num_actions=7, blocks=1, channels=8, hidden=8,
             support_size=10, reward_support_size=5)
FLAT = dict(observation_shape=(4,), num_actions=2, blocks=1, channels=16, hidden=8,
            support_size=10, reward_support_size=5)
WIDE = torch.cat([torch.linspace(-1e4, 1e4, 20001, dtype=torch.float64),
                  torch.linspace(-1e-3, 1e-3, 201, dtype=torch.float64)])


# --- the transform -------------------------------------------------------------------------

def test_transform_known_values():
    # h(3) = sqrt(4) - 1 + 0.003; h is odd; h(0) = 0
    x = torch.tensor([3.0, -3.0, 0.0], dtype=torch.float64)
    assert torch.allclose(value_transform(x), torch.tensor([1.003, -1.003, 0.0],
                                                          dtype=torch.float64), atol=1e-15)


def test_transform_round_trip_is_exact_in_float64():
    assert torch.allclose(inverse_value_transform(value_transform(WIDE)), WIDE,
                          rtol=1e-13, atol=1e-13)
    y = value_transform(WIDE)
    assert torch.allclose(value_transform(inverse_value_transform(y)), y, rtol=1e-13, atol=1e-13)


def test_transform_round_trip_in_float32_to_float32_resolution():
    x = WIDE.float()
    error = (inverse_value_transform(value_transform(x)) - x).abs()
    assert torch.all(error <= 4e-6 * x.abs().clamp(min=1))


def test_inverse_matches_the_closed_form():
    eps = 0.001
    y = value_transform(WIDE)
    closed = torch.sign(y) * (((torch.sqrt(1 + 4 * eps * (y.abs() + 1 + eps)) - 1)
                               / (2 * eps)) ** 2 - 1)
    assert torch.allclose(inverse_value_transform(y), closed, rtol=1e-9, atol=1e-6)


# --- two-hot supports ----------------------------------------------------------------------

@pytest.mark.parametrize("support_size", [1, 10, 300])
def test_two_hot_sums_to_one_has_two_neighbours_and_reproduces_x(support_size):
    limit = inverse_value_transform(torch.tensor(float(support_size), dtype=torch.float64))
    x = torch.linspace(-limit.item(), limit.item(), 1001, dtype=torch.float64)
    probs = scalar_to_support(x, support_size)
    assert probs.shape == (1001, 2 * support_size + 1)
    assert torch.allclose(probs.sum(-1), torch.ones(1001, dtype=torch.float64))
    assert torch.all(probs >= 0)
    assert torch.all((probs > 0).sum(-1) <= 2)
    support = torch.arange(-support_size, support_size + 1, dtype=torch.float64)
    # the mass sits on the integers around h(x), and its mean is h(x)
    distance = (support - value_transform(x)[:, None]).abs()
    assert torch.all(distance[probs > 0] < 1 + 1e-12)
    assert torch.allclose((probs * support).sum(-1), value_transform(x), atol=1e-12)
    assert torch.allclose(support_to_scalar(probs.log(), support_size), x,
                          rtol=1e-10, atol=1e-10)


def test_two_hot_of_integer_transform_is_one_hot_and_clips_out_of_range():
    x = inverse_value_transform(torch.tensor([2.0, -3.0], dtype=torch.float64))
    probs = scalar_to_support(x, 5)
    assert probs[0, 5 + 2] == pytest.approx(1.0) and probs[1, 5 - 3] == pytest.approx(1.0)
    far = scalar_to_support(torch.tensor([1e6, -1e6]), 5)
    assert far[0, -1] == 1.0 and far[1, 0] == 1.0


def test_two_hot_keeps_leading_dimensions():
    assert scalar_to_support(torch.zeros(3, 4), 2).shape == (3, 4, 5)
    assert scalar_to_support(torch.tensor([1, 2]), 2).dtype == torch.float32


def test_support_to_scalar_of_uniform_logits_is_zero_and_checks_size():
    assert support_to_scalar(torch.zeros(3, 21), 10).abs().max() < 1e-6
    assert support_to_scalar(torch.zeros(2, 21, dtype=torch.bfloat16), 10).dtype == torch.float32
    with pytest.raises(ValueError, match="21 logits"):
        support_to_scalar(torch.zeros(3, 20), 10)
    with pytest.raises(ValueError, match="support_size"):
        scalar_to_support(torch.zeros(3), 0)


def test_an_untransformed_support_holds_board_outcomes_as_classes():
    """value_transform "none": -1 / 0 / 1 are one-hot on S = 1, and the softmax's mean is the
    expected outcome, where through h the mean of E[h(z)] comes back off E[z]."""
    outcomes = torch.tensor([-1.0, 0.0, 1.0])
    assert torch.equal(scalar_to_support(outcomes, 1, transform=False), torch.eye(3))
    half = scalar_to_support(torch.tensor([0.5]), 1, transform=False)
    assert half.tolist() == [[0.0, 0.5, 0.5]]
    # a position won 3 times in 4 and lost once: E[z] = 0.5
    targets = 0.75 * scalar_to_support(torch.tensor([1.0]), 1, transform=False) + \
        0.25 * scalar_to_support(torch.tensor([-1.0]), 1, transform=False)
    assert support_to_scalar(targets.log(), 1, transform=False).item() == pytest.approx(0.5)
    through_h = 0.75 * scalar_to_support(torch.tensor([1.0]), 1) + \
        0.25 * scalar_to_support(torch.tensor([-1.0]), 1)
    assert support_to_scalar(through_h.clamp_min(1e-12).log(), 1).item() == pytest.approx(
        0.4572, abs=1e-3)


def test_a_net_with_untransformed_supports_predicts_and_keeps_it_in_its_spec():
    net = make(BOARD, support_size=1, reward_support_size=1, value_transform="none")
    assert net.spec()["value_transform"] == "none"
    assert MuZeroNet.from_spec(net.spec()).transformed is False
    assert "value_transform" not in make(BOARD).spec()  # old specs and new defaults agree
    with torch.no_grad():
        out = net.initial_inference(obs_for(BOARD))
    probs = torch.softmax(out.value_logits, -1)
    assert torch.allclose(out.value_scalar, probs[:, 2] - probs[:, 0], atol=1e-6)
    with pytest.raises(ValueError, match="value_transform"):
        make(BOARD, value_transform="log")



def _residual_blocks(module) -> int:
    return sum(type(m).__name__ in ("ResidualBlock", "ResidualMLPBlock") for m in module.modules())


@pytest.mark.parametrize("kwargs", [BOARD, FLAT])
def test_the_dynamics_takes_its_own_depth_and_keeps_it_in_its_spec(kwargs):
    kwargs = dict(kwargs, blocks=2)
    alike = make(kwargs)
    assert _residual_blocks(alike.dynamics) == _residual_blocks(alike.representation) == 2
    assert "dynamics_blocks" not in alike.spec()  # old specs and new defaults agree
    shallow = make(kwargs, dynamics_blocks=0)
    assert _residual_blocks(shallow.dynamics) == 0
    assert _residual_blocks(shallow.representation) == 2
    rebuilt = MuZeroNet.from_spec(shallow.spec())
    assert _residual_blocks(rebuilt.dynamics) == 0
    rebuilt.load_state_dict(shallow.state_dict())  # the same parameters, key for key
    with torch.no_grad():
        out = shallow.recurrent_inference(shallow.initial_inference(obs_for(kwargs)).hidden,
                                          torch.zeros(3, dtype=torch.long))
    assert out.hidden.shape[1:] == shallow.hidden_shape
    with pytest.raises(ValueError, match="dynamics_blocks"):
        make(kwargs, dynamics_blocks=-1)

# --- hidden-state scaling ------------------------------------------------------------------

def test_min_max_scale_maps_each_row_onto_unit_interval():
    gen = torch.Generator().manual_seed(0)
    hidden = torch.randn(6, 3, 4, 5, generator=gen) * torch.arange(1, 7).view(6, 1, 1, 1)
    scaled = min_max_scale(hidden)
    flat = scaled.flatten(1)
    assert scaled.shape == hidden.shape
    assert torch.allclose(flat.min(1).values, torch.zeros(6))
    assert torch.allclose(flat.max(1).values, torch.ones(6))
    # affine per row: the order of entries is kept
    assert torch.equal(flat.argsort(1), hidden.flatten(1).argsort(1))
    constant = min_max_scale(torch.full((2, 7), 3.0))
    assert torch.equal(constant, torch.zeros(2, 7))


def test_min_max_scale_keeps_a_channels_last_state_and_its_values():
    # The conv nets run channels-last under bf16; scaling must neither copy the state back to
    # NCHW (the next conv copies it again) nor change a value against the row-flattened rule.
    gen = torch.Generator().manual_seed(1)
    hidden = torch.relu(torch.randn(4, 8, 3, 5, generator=gen))  # ReLU: ties at each row's min
    channels_last = hidden.contiguous(memory_format=torch.channels_last)
    flat = hidden.flatten(1)
    low, high = flat.min(1, keepdim=True).values, flat.max(1, keepdim=True).values
    expected = ((flat - low) / (high - low)).view_as(hidden)
    scaled = min_max_scale(channels_last)
    assert scaled.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(scaled, expected)


# --- the model -----------------------------------------------------------------------------

def make(kwargs, seed=0, **overrides):
    return make_net(MuZeroNet, kwargs, seed, **overrides)


def obs_for(kwargs, batch=3, seed=1):
    return observations(kwargs, batch, seed)


@pytest.mark.parametrize("kwargs, hidden_shape", [(BOARD, (8, 6, 7)), (FLAT, (16,))],
                         ids=["conv", "mlp"])
def test_inference_shapes_and_ranges(kwargs, hidden_shape):
    net = make(kwargs, prediction_blocks=1)
    assert net.hidden_shape == hidden_shape
    a, s, rs = kwargs["num_actions"], kwargs["support_size"], kwargs["reward_support_size"]
    with torch.no_grad():
        initial = net.initial_inference(obs_for(kwargs))
        step = net.recurrent_inference(initial.hidden, torch.tensor([0, a - 1, 1]))
    assert initial.hidden.shape == (3, *hidden_shape)
    assert initial.policy_logits.shape == (3, a)
    assert initial.value_scalar.shape == (3,)
    assert initial.value_logits.shape == (3, 2 * s + 1)
    assert step.hidden.shape == (3, *hidden_shape)
    assert step.reward_scalar.shape == (3,) and step.reward_logits.shape == (3, 2 * rs + 1)
    assert step.policy_logits.shape == (3, a)
    assert step.value_scalar.shape == (3,) and step.value_logits.shape == (3, 2 * s + 1)
    for hidden in (initial.hidden, step.hidden):
        flat = hidden.flatten(1)
        assert torch.all(flat >= 0) and torch.all(flat <= 1)
        assert torch.allclose(flat.max(1).values, torch.ones(3))
    assert torch.allclose(initial.value_scalar, support_to_scalar(initial.value_logits, s))
    assert torch.allclose(step.reward_scalar, support_to_scalar(step.reward_logits, rs))
    hidden, policy, value, value_logits = initial  # unpacks in the documented order
    assert value is initial.value_scalar


@pytest.mark.parametrize("kwargs", [BOARD, FLAT], ids=["conv", "mlp"])
def test_the_action_changes_the_next_state(kwargs):
    net = make(kwargs)
    with torch.no_grad():
        hidden = net.initial_inference(obs_for(kwargs, batch=1)).hidden
        next_states = [net.recurrent_inference(hidden, torch.tensor([a])).hidden
                       for a in range(kwargs["num_actions"])]
    assert not torch.allclose(next_states[0], next_states[1])


def test_action_encodings():
    actions = torch.tensor([0, 4, 9])
    planes = encode_actions(actions, "spatial", 10, (3, 3), torch.float32)
    assert planes.shape == (3, 2, 3, 3)
    assert planes[0, 0, 0, 0] == 1 and planes[0].sum() == 1
    assert planes[1, 0, 1, 1] == 1 and planes[1].sum() == 1
    assert torch.all(planes[2, 0] == 0) and torch.all(planes[2, 1] == 1)  # pass plane
    onehot = encode_actions(torch.tensor([2]), "onehot", 7, (6, 7), torch.float32)
    assert onehot.shape == (1, 7, 6, 7) and torch.all(onehot[0, 2] == 1) and onehot.sum() == 42
    flat = encode_actions(torch.tensor([1]), "onehot", 2, None, torch.float32)
    assert torch.equal(flat, torch.tensor([[0.0, 1.0]]))
    columns = encode_actions(torch.tensor([2, 6]), "columns", 7, (6, 7), torch.float32)
    assert columns.shape == (2, 1, 6, 7)
    assert torch.all(columns[0, 0, :, 2] == 1) and columns[0].sum() == 6  # column 2, every row
    assert torch.all(columns[1, 0, :, 6] == 1) and columns[1].sum() == 6


def test_action_encoding_is_chosen_from_the_board():
    small = dict(BOARD, observation_shape=(2, 3, 3))
    assert make(small, num_actions=9).action_encoding == "spatial"
    assert make(small, num_actions=10).action_encoding == "spatial"
    assert make(BOARD).action_encoding == "columns"  # connect4: 7 columns on a 6x7 board
    assert make(BOARD, action_encoding="onehot").action_encoding == "onehot"
    assert make(small, num_actions=4).action_encoding == "onehot"  # neither cells nor columns
    assert make(FLAT).action_encoding == "onehot"
    with pytest.raises(ValueError, match="spatial"):
        make(BOARD, action_encoding="spatial")
    with pytest.raises(ValueError, match="columns"):
        make(small, num_actions=9, action_encoding="columns")
    with pytest.raises(ValueError, match="action_encoding"):
        make(BOARD, action_encoding="tiles")


def test_a_spec_keeps_the_chosen_encoding_and_an_old_auto_spec_reads_as_it_was_trained():
    net = make(BOARD)
    assert net.spec()["action_encoding"] == "columns"
    assert MuZeroNet.from_spec(net.spec()).action_encoding == "columns"
    old = dict(net.spec(), action_encoding="auto")  # written before specs kept the encoding
    rebuilt = MuZeroNet.from_spec(old)
    assert rebuilt.action_encoding == "onehot"  # what auto chose for connect4 then
    assert rebuilt.dynamics.state_dict()["tower.0.weight"].shape[1] == net.hidden_shape[0] + 7
    small = dict(BOARD, observation_shape=(2, 3, 3), num_actions=9)
    assert MuZeroNet.from_spec(dict(make(small).spec(), action_encoding="auto")
                               ).action_encoding == "spatial"


@pytest.mark.parametrize("kwargs", [BOARD, FLAT], ids=["conv", "mlp"])
def test_rows_are_independent_in_eval_mode(kwargs):
    net = make(kwargs)
    obs = obs_for(kwargs, batch=4)
    other = obs.clone()
    other[1:] = obs_for(kwargs, batch=3, seed=9)
    actions = torch.tensor([1, 0, 1, 0])
    with torch.no_grad():
        a = net.recurrent_inference(net.initial_inference(obs).hidden, actions)
        b = net.recurrent_inference(net.initial_inference(other).hidden, actions)
    for x, y in zip(a[:6], b[:6]):  # the tensors (no LSTM state without a value prefix)
        assert torch.allclose(x[0], y[0], atol=1e-6)


def test_spec_round_trip_through_weights_only_checkpoint():
    net = make(BOARD, prediction_blocks=1)
    buffer = io.BytesIO()
    torch.save({"spec": net.spec(), "state_dict": net.state_dict()}, buffer)
    buffer.seek(0)
    checkpoint = torch.load(buffer, weights_only=True)
    rebuilt = MuZeroNet.from_spec(checkpoint["spec"])
    rebuilt.load_state_dict(checkpoint["state_dict"])
    rebuilt.eval()
    obs = obs_for(BOARD)
    with torch.no_grad():
        for x, y in zip(net.initial_inference(obs), rebuilt.initial_inference(obs)):
            assert torch.equal(x, y)
    with pytest.raises(ValueError, match="unknown"):
        MuZeroNet.from_spec({**net.spec(), "value_head": "tanh"})


def test_same_seed_same_model_and_gradients_reach_every_parameter():
    a, b = make(FLAT, seed=5).train(), make(FLAT, seed=5).train()
    obs = obs_for(FLAT)
    assert torch.equal(a.initial_inference(obs).value_logits, b.initial_inference(obs).value_logits)
    initial = a.initial_inference(obs)
    step = a.recurrent_inference(initial.hidden, torch.tensor([0, 1, 1]))
    loss = sum(t.logsumexp(-1).sum() for t in (initial.policy_logits, initial.value_logits,
                                               step.reward_logits, step.value_logits))
    loss.backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in a.parameters())
    assert not math.isnan(loss.item())
