import io
import json

import pytest
import torch

from tests.networks.helpers import make_net, observations
from networks import AlphaZeroNet, build_alphazero_net

torch.set_num_threads(1)

BOARD = dict(observation_shape=(2, 6, 7), num_actions=7, blocks=2, channels=8, hidden=8)
FLAT = dict(observation_shape=(5,), num_actions=3, blocks=2, channels=16, hidden=8)


def make(kwargs, seed=0, **overrides):
    return make_net(AlphaZeroNet, kwargs, seed, **overrides)


def obs_for(kwargs, batch=4, seed=1):
    return observations(kwargs, batch, seed)


@pytest.mark.parametrize("kwargs", [BOARD, FLAT], ids=["conv", "mlp"])
def test_output_shapes_and_dtypes(kwargs):
    logits, value = make(kwargs)(obs_for(kwargs, batch=5))
    assert logits.shape == (5, kwargs["num_actions"])
    assert value.shape == (5,)
    assert logits.dtype == value.dtype == torch.float32


def test_conv_trunk_for_planes_mlp_trunk_for_flat():
    assert any(isinstance(m, torch.nn.Conv2d) for m in make(BOARD).modules())
    assert not any(isinstance(m, torch.nn.Conv2d) for m in make(FLAT).modules())
    assert any(isinstance(m, torch.nn.LayerNorm) for m in make(FLAT).modules())


@pytest.mark.parametrize("kwargs", [BOARD, FLAT], ids=["conv", "mlp"])
def test_tanh_value_in_unit_range_even_for_huge_inputs(kwargs):
    net = make(kwargs)
    with torch.no_grad():
        net.value.body[-1].bias.fill_(50.0)
        _, value = net(obs_for(kwargs) * 1e4)
    assert torch.all(value.abs() <= 1.0)


def test_scalar_value_head_is_unbounded():
    net = make(FLAT, value_head="scalar")
    with torch.no_grad():
        net.value.body[-1].bias.fill_(50.0)
        _, value = net(obs_for(FLAT))
    assert torch.all(value > 1.0)


@pytest.mark.parametrize("kwargs", [BOARD, FLAT], ids=["conv", "mlp"])
def test_same_seed_same_net(kwargs):
    obs = obs_for(kwargs)
    a, b = make(kwargs, seed=3), make(kwargs, seed=3)
    for x, y in zip(a(obs), b(obs)):
        assert torch.equal(x, y)
    assert not torch.equal(make(kwargs, seed=4)(obs)[0], a(obs)[0])


@pytest.mark.parametrize("kwargs", [BOARD, FLAT], ids=["conv", "mlp"])
def test_spec_round_trip_through_weights_only_checkpoint(kwargs):
    net = make(kwargs, value_head="scalar")
    with torch.no_grad():  # batch-norm statistics must travel too
        for module in net.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.uniform_(-1, 1)
    spec = net.spec()
    assert json.loads(json.dumps(spec)) == spec  # plain types only
    buffer = io.BytesIO()
    torch.save({"spec": spec, "state_dict": net.state_dict()}, buffer)
    buffer.seek(0)
    checkpoint = torch.load(buffer, weights_only=True)
    rebuilt = AlphaZeroNet.from_spec(checkpoint["spec"])
    rebuilt.load_state_dict(checkpoint["state_dict"])
    rebuilt.eval()
    obs = obs_for(kwargs)
    for x, y in zip(net(obs), rebuilt(obs)):
        assert torch.equal(x, y)
    assert rebuilt.spec() == spec


def test_spec_is_a_copy():
    net = make(BOARD)
    net.spec()["observation_shape"].append(9)
    assert net.spec()["observation_shape"] == [2, 6, 7]


def test_build_alphazero_net_is_the_constructor():
    torch.manual_seed(0)
    built = build_alphazero_net((2, 6, 7), 7, blocks=2, channels=8, hidden=8)
    assert built.spec() == make(BOARD).spec()


@pytest.mark.parametrize("bad, match", [
    (dict(observation_shape=(2, 6)), "observation_shape"),
    (dict(num_actions=0), "num_actions"),
    (dict(blocks=-1), "blocks"),
    (dict(channels=2.5), "channels"),
    (dict(value_head="sigmoid"), "value_head"),
])
def test_bad_arguments_raise_value_error(bad, match):
    with pytest.raises(ValueError, match=match):
        AlphaZeroNet(**{**BOARD, **bad})


def test_from_spec_rejects_unknown_and_missing_keys():
    spec = make(BOARD).spec()
    with pytest.raises(ValueError, match="unknown.*'width'"):
        AlphaZeroNet.from_spec({**spec, "width": 3})
    del spec["num_actions"]
    with pytest.raises(ValueError, match="num_actions"):
        AlphaZeroNet.from_spec(spec)


def test_every_parameter_gets_a_gradient():
    net = make(BOARD).train()
    logits, value = net(obs_for(BOARD))
    (logits.logsumexp(-1).sum() + value.sum()).backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())
