"""networks.LearnedModel (a MuZero net as the engine's step function) and the network additions
it needs: the halving and downsampling stems, action planes behind them, the projection head,
spec round trips."""

import contextlib
import io

import numpy as np
import pytest
import torch

from engine import SearchModel, puct_search
from networks import LearnedModel, MuZeroNet, consistency_loss
from networks.evaluator import BF16_MIN_BATCH, cpu_has_fast_bf16
from networks.muzero import encode_actions
from networks.trunks import DownsampleStem, downsampled_size
from tests.networks.helpers import make_net

torch.set_num_threads(1)

FLAT = dict(observation_shape=(4,), num_actions=3, blocks=1, channels=16, hidden=8,
            support_size=5, reward_support_size=5)
BOARD = dict(observation_shape=(2, 3, 3), num_actions=9, blocks=1, channels=8, hidden=8,
             support_size=5, reward_support_size=5)
FRAMES = dict(observation_shape=(4, 84, 84), num_actions=18, blocks=1, channels=8, hidden=8,
              support_size=5, reward_support_size=5, stem="downsample")
PLAIN = dict(pb_c_base=None, dirichlet_fraction=0.0, temperature=0.0)


def obs(kwargs, batch, seed=0):
    return np.random.default_rng(seed).random((batch, *kwargs["observation_shape"]), np.float32)


def model_for(kwargs, batch=3, capacity=9, seed=0, **options):
    model = LearnedModel(make_net(MuZeroNet, kwargs, seed), batch, capacity, **options)
    model.set_roots(obs(kwargs, batch))
    return model


# --- LearnedModel ----------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, hidden_shape", [(FLAT, (16,)), (BOARD, (8, 3, 3)),
                                                  (FRAMES, (8, 6, 6))],
                         ids=["mlp", "conv", "frames"])
def test_shapes_and_types_at_the_engine_boundary(kwargs, hidden_shape):
    model = model_for(kwargs)
    a = kwargs["num_actions"]
    assert isinstance(model, SearchModel)
    assert model.hidden_shape == hidden_shape
    assert model.latents.shape == (3, 9, *hidden_shape) and model.latents.dtype == torch.float32
    root = model.root(np.array([2, 0]))
    assert root.prior_logits.shape == (2, a) and root.prior_logits.dtype == np.float32
    assert root.value.shape == (2,) and root.value.dtype == np.float64
    assert root.legal_mask.shape == (2, a) and root.legal_mask.all()
    assert model.latents[1, 0].abs().sum() == 0  # row 1's root was not asked for
    step = model.step(np.array([2, 0]), np.array([0, 0]), np.array([a - 1, 0]), np.array([1, 1]))
    assert step.reward.shape == (2,) and step.reward.dtype == np.float64
    assert step.discount.tolist() == [1.0, 1.0]
    assert step.prior_logits.shape == (2, a) and step.prior_logits.dtype == np.float32
    assert step.value.shape == (2,) and step.value.dtype == np.float64
    assert step.legal_mask is None and step.terminal is None
    # The stored children are what the net computes from the stored parents.
    with torch.no_grad():
        expected = model.net.recurrent_inference(model.latents[[2, 0], 0],
                                                 torch.tensor([a - 1, 0])).hidden
    torch.testing.assert_close(model.latents[[2, 0], 1], expected)


def test_root_evaluation_matches_initial_inference_and_values_are_unbounded():
    model = model_for(FLAT)
    observations = torch.from_numpy(obs(FLAT, 3))
    root = model.root(np.arange(3))
    with torch.no_grad():
        initial = model.net.initial_inference(observations)
    np.testing.assert_allclose(root.prior_logits, initial.policy_logits.numpy(), rtol=1e-6)
    np.testing.assert_allclose(root.value, initial.value_scalar.numpy(), rtol=1e-6)
    torch.testing.assert_close(model.latents[:, 0], initial.hidden)
    assert model.values_bounded is False


def test_discount_sign_and_bounds_by_number_of_players():
    net = make_net(MuZeroNet, FLAT)
    single = LearnedModel(net, 2, 4, discount=0.997)
    assert single.edge_discount == 0.997 and not single.values_bounded
    board = LearnedModel(net, 2, 4, num_players=2)
    assert board.edge_discount == -1.0 and board.values_bounded
    assert not LearnedModel(net, 2, 4, num_players=2, values_bounded=False).values_bounded
    # A bounded model clips what the (untrained, wide-support) net predicts into [-1, 1].
    with torch.no_grad():
        for p in net.prediction.value.parameters():
            p.add_(3.0)
    board.set_roots(obs(FLAT, 2))
    assert np.abs(board.root(np.arange(2)).value).max() <= 1.0
    single.set_roots(obs(FLAT, 2))
    assert np.abs(single.root(np.arange(2)).value).max() > 1.0
    step = board.step(np.arange(2), np.zeros(2, np.int64), np.zeros(2, np.int64),
                      np.ones(2, np.int64))
    assert step.discount.tolist() == [-1.0, -1.0] and np.abs(step.value).max() <= 1.0


@pytest.mark.parametrize("kwargs", [FLAT, BOARD])
def test_an_end_head_discounts_each_edge_by_the_chance_the_episode_goes_on(kwargs):
    """MuZeroNet(end_head=True): recurrent_inference's end_logit [K]; LearnedModel's discount is
    the edge's times 1 - sigmoid(end_logit); the spec keeps the head, nets without it their
    spec and outputs (end_logit None, the plain discount)."""
    net = make_net(MuZeroNet, dict(kwargs, end_head=True))
    assert net.spec()["end_head"] is True
    assert "end_head" not in make_net(MuZeroNet, kwargs).spec()
    rebuilt = MuZeroNet.from_spec(net.spec())
    rebuilt.load_state_dict(net.state_dict())  # the same parameters, key for key
    model = LearnedModel(net, 2, 4, discount=0.9)
    model.set_roots(obs(kwargs, 2))
    model.root(np.arange(2))
    actions = np.array([0, 1])
    with torch.no_grad():
        net.eval()
        out = net.recurrent_inference(net.initial_inference(torch.as_tensor(obs(kwargs, 2))).hidden,
                                      torch.as_tensor(actions))
    assert out.end_logit.shape == (2,)
    step = model.step(np.arange(2), np.zeros(2, np.int64), actions, np.ones(2, np.int64))
    np.testing.assert_allclose(step.discount, 0.9 * (1 - torch.sigmoid(out.end_logit).numpy()),
                               rtol=1e-2)  # bf16 autocast in search on CPUs that have it
    plain = model_for(kwargs, batch=2, capacity=4, discount=0.9)
    plain.root(np.arange(2))
    assert plain.step(np.arange(2), np.zeros(2, np.int64), actions,
                      np.ones(2, np.int64)).discount.tolist() == [0.9, 0.9]


def test_set_roots_for_some_rows_and_bad_input():
    model = LearnedModel(make_net(MuZeroNet, FLAT), 3, 5)
    with pytest.raises(ValueError, match="set_roots"):
        model.root(np.arange(3))
    legal = np.array([[True, False, True]])
    model.set_roots(obs(FLAT, 1), legal, rows=[1])
    root = model.root(np.array([1]))
    assert root.legal_mask.tolist() == legal.tolist()
    with pytest.raises(ValueError, match="set_roots"):
        model.root(np.array([0, 1]))
    with pytest.raises(ValueError, match="observations of shape"):
        model.set_roots(obs(FLAT, 2))
    with pytest.raises(ValueError, match="legal_mask"):
        model.set_roots(obs(FLAT, 3), np.ones((3, 2), bool))
    with pytest.raises(ValueError, match="rows"):
        model.set_roots(obs(FLAT, 1), rows=[3])
    with pytest.raises(ValueError, match="node_capacity"):
        puct_search(model_for(FLAT, capacity=4), num_simulations=6, node_capacity=8,
                    rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="num_players"):
        LearnedModel(make_net(MuZeroNet, FLAT), 3, 5, num_players=3)
    with pytest.raises(ValueError, match="node_capacity"):
        LearnedModel(make_net(MuZeroNet, FLAT), 3, 0)
    # torch observations are accepted as well
    model.set_roots(torch.from_numpy(obs(FLAT, 3)))
    assert model.root(np.arange(3)).value.shape == (3,)


def test_finished_rows_are_not_run_through_the_network():
    model = LearnedModel(make_net(MuZeroNet, FLAT), 2, 6)
    legal = np.array([[True, True, True], [False, False, False]])
    model.set_roots(obs(FLAT, 2), legal)
    out = puct_search(model, num_simulations=5, rng=np.random.default_rng(0), **PLAIN)
    assert out.action.tolist()[1] == -1 and out.visit_counts[1].sum() == 0
    assert model.latents[1].abs().sum() == 0


def test_buffer_is_preallocated_once_and_on_the_device():
    model = model_for(BOARD, batch=4, capacity=41)
    latents, pointer = model.latents, model.latents.data_ptr()
    for seed in range(3):
        puct_search(model, num_simulations=40, rng=np.random.default_rng(seed), **PLAIN)
    assert model.latents is latents and model.latents.data_ptr() == pointer
    assert model.latents.device == torch.device("cpu") == model.device
    assert all(p.device == model.device for p in model.net.parameters())
    assert (model.latents[:, 1:].flatten(2).abs().sum(-1) > 0).all()  # every node was written


def test_search_leaves_global_torch_state_and_the_training_mode_alone():
    threads = torch.get_num_threads()
    net = make_net(MuZeroNet, BOARD).train()
    model = LearnedModel(net, 2, 11)
    model.set_roots(obs(BOARD, 2))
    out = puct_search(model, num_simulations=10, rng=np.random.default_rng(0), **PLAIN)
    assert net.training and torch.is_grad_enabled() and torch.get_num_threads() == threads
    # eval mode inside: the result equals that of a net already in eval mode
    model_eval = LearnedModel(make_net(MuZeroNet, BOARD), 2, 11)
    model_eval.set_roots(obs(BOARD, 2))
    again = puct_search(model_eval, num_simulations=10, rng=np.random.default_rng(0), **PLAIN)
    np.testing.assert_array_equal(out.visit_counts, again.visit_counts)


def test_bf16_autocast_is_close_to_fp32_and_auto_keeps_small_batches_and_mlps_fp32():
    fp32 = model_for(BOARD, autocast_bf16=False)
    bf16 = model_for(BOARD, autocast_bf16=True)
    a, b = fp32.root(np.arange(3)), bf16.root(np.arange(3))
    assert bf16.latents.dtype == torch.float32
    np.testing.assert_allclose(a.prior_logits, b.prior_logits, atol=0.1)
    args = (np.arange(3), np.zeros(3, np.int64), np.array([0, 4, 8]), np.ones(3, np.int64))
    np.testing.assert_allclose(fp32.step(*args).value, bf16.step(*args).value, atol=0.1)
    auto = LearnedModel(make_net(MuZeroNet, BOARD), 1, 2)
    assert auto.autocast_bf16 == "auto"
    assert isinstance(auto.precision.autocast(BF16_MIN_BATCH - 1), contextlib.nullcontext)
    assert auto.precision.channels_last
    if cpu_has_fast_bf16():
        assert isinstance(auto.precision.autocast(BF16_MIN_BATCH), torch.autocast)
    mlp = LearnedModel(make_net(MuZeroNet, FLAT), 1, 2)
    assert mlp.precision.bf16_min_batch is None and not mlp.precision.channels_last
    with pytest.raises(ValueError, match="autocast_bf16"):
        LearnedModel(make_net(MuZeroNet, BOARD), 1, 2, autocast_bf16="yes")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_keeps_tensors_on_the_device_and_returns_numpy():
    model = model_for(BOARD, device="cuda")
    out = puct_search(model, num_simulations=8, rng=np.random.default_rng(0), **PLAIN)
    assert model.latents.is_cuda and next(model.net.parameters()).is_cuda
    assert isinstance(out.root_value, np.ndarray)


# --- the network additions -------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, hidden_shape", [
    (FRAMES, (8, 6, 6)),
    (dict(BOARD, observation_shape=(3, 10, 10)), (8, 10, 10)),
    (dict(BOARD, observation_shape=(3, 10, 10), stem="downsample"), (8, 1, 1)),
    (dict(BOARD, observation_shape=(3, 10, 10), stem="halve"), (8, 5, 5)),
    (dict(BOARD, observation_shape=(3, 7, 9), stem="halve"), (8, 4, 5)),
    (FLAT, (16,)),
], ids=["frames-84", "board-10", "board-10-downsampled", "board-10-halved", "board-7x9-halved",
        "flat-4"])
def test_representation_shapes(kwargs, hidden_shape):
    net = make_net(MuZeroNet, kwargs)
    assert net.hidden_shape == hidden_shape
    with torch.no_grad():
        initial = net.initial_inference(torch.rand(2, *kwargs["observation_shape"]))
        step = net.recurrent_inference(initial.hidden, torch.tensor([0, kwargs["num_actions"] - 1]))
    assert initial.hidden.shape == step.hidden.shape == (2, *hidden_shape)
    assert step.policy_logits.shape == (2, kwargs["num_actions"])


def test_downsample_stem_sizes():
    assert [downsampled_size(n) for n in (84, 96, 64, 10, 1)] == [6, 6, 4, 1, 1]
    stem = DownsampleStem(4, 16, blocks=0).eval()
    with torch.no_grad():
        assert stem(torch.rand(1, 4, 84, 84)).shape == (1, 16, 6, 6)
        assert stem(torch.rand(1, 4, 96, 80)).shape == (1, 16, 6, 5)


def test_the_halving_stem_sees_every_cell_of_the_frame():
    """A stride-2 stem must not step over a row or column (padding 1 under a 3x3 kernel covers
    the odd cells as well as the even ones, both edges included)."""
    net = make_net(MuZeroNet, dict(BOARD, observation_shape=(2, 10, 10), stem="halve",
                                   blocks=0)).eval()
    frames = torch.zeros(1, 2, 10, 10)
    with torch.no_grad():
        base = net.representation.tower(frames)
        for y in range(10):
            for x in range(10):
                poked = frames.clone()
                poked[0, 1, y, x] = 1.0
                changed = (net.representation.tower(poked) - base).abs().sum((0, 1)) > 0
                # the cell lands in the output cells whose 3x3 window covers it
                assert changed[y // 2, x // 2], (y, x)
                assert changed.sum() <= 4


def test_action_planes_behind_the_downsampling_stem():
    net = make_net(MuZeroNet, FRAMES)
    assert net.action_encoding == "onehot"  # the 6x6 grid is not the screen: one plane per action
    planes = encode_actions(torch.tensor([5]), net.action_encoding, 18, net.hidden_shape[1:],
                            torch.float32)
    assert planes.shape == (1, 18, 6, 6) and planes[0, 5].min() == 1 and planes.sum() == 36
    with pytest.raises(ValueError, match="spatial"):
        MuZeroNet(**dict(FRAMES, action_encoding="spatial"))
    with pytest.raises(ValueError, match="downsample"):
        MuZeroNet(**dict(FLAT, stem="downsample"))
    with pytest.raises(ValueError, match="stem"):
        MuZeroNet(**dict(BOARD, stem="pyramid"))
    # Behind the halving stem too: a 3x3 board's 9 cells are not the 2x2 grid's.
    halved = make_net(MuZeroNet, dict(BOARD, stem="halve"))
    assert halved.action_encoding == "onehot" and halved.hidden_shape == (8, 2, 2)
    with pytest.raises(ValueError, match="halve"):
        MuZeroNet(**dict(BOARD, stem="halve", action_encoding="spatial"))
    with pytest.raises(ValueError, match="halve"):
        MuZeroNet(**dict(FLAT, stem="halve"))


def test_projection_head_and_consistency_loss():
    net = make_net(MuZeroNet, FRAMES, projection=32)
    with torch.no_grad():
        hidden = net.initial_inference(torch.rand(3, 4, 84, 84)).hidden
        online, target = net.project(hidden), net.project(hidden, predictor=False)
    assert online.shape == target.shape == (3, 32)
    loss = consistency_loss(target, target)
    torch.testing.assert_close(loss, torch.full((3,), -1.0))
    # The target branch gets no gradient (SimSiam's stop-gradient).
    net.train()
    x = net.initial_inference(torch.rand(4, 4, 84, 84)).hidden
    target = net.project(x, predictor=False)
    consistency_loss(net.project(x.detach()), target).mean().backward()
    assert net.representation.tower[0][0].weight.grad is None
    assert net.projection_heads.predictor[0].weight.grad is not None
    with pytest.raises(ValueError, match="projection"):
        make_net(MuZeroNet, FRAMES).project(hidden)


def test_spec_round_trip_with_stem_and_projection_and_old_specs_still_load():
    net = make_net(MuZeroNet, FRAMES, projection=16, stem_blocks=2)
    buffer = io.BytesIO()
    torch.save({"spec": net.spec(), "state_dict": net.state_dict()}, buffer)
    buffer.seek(0)
    checkpoint = torch.load(buffer, weights_only=True)
    assert checkpoint["spec"]["stem"] == "downsample" and checkpoint["spec"]["projection"] == 16
    rebuilt = MuZeroNet.from_spec(checkpoint["spec"])
    rebuilt.load_state_dict(checkpoint["state_dict"])
    rebuilt.eval()
    x = torch.rand(2, 4, 84, 84)
    with torch.no_grad():
        for a, b in zip(net.initial_inference(x), rebuilt.initial_inference(x)):
            assert torch.equal(a, b)
    # A spec written before the stem and projection keys existed builds the same plain net.
    old = {k: v for k, v in make_net(MuZeroNet, BOARD).spec().items()
           if k not in ("stem", "stem_blocks", "projection")}
    plain = MuZeroNet.from_spec(old)
    assert plain.stem == "plain" and plain.projection_heads is None
    plain.load_state_dict(make_net(MuZeroNet, BOARD).state_dict())
