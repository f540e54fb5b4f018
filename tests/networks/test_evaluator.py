import numpy as np
import pytest
import torch

from engine.types import Evaluator
from networks import AlphaZeroNet, NetworkEvaluator
from networks.evaluator import ObservationEvaluator

torch.set_num_threads(1)

SHAPE, ACTIONS = (2, 3, 3), 9


class FakePool:
    """Just enough of a StatePool: fixed observations per slot, and a record of the calls."""

    def __init__(self, observations: np.ndarray):
        self._observations = observations
        self.calls = []

    def observations(self, slots: np.ndarray) -> np.ndarray:
        self.calls.append(slots.copy())
        return self._observations[slots]


def make_net(shape=SHAPE, actions=ACTIONS, seed=0):
    torch.manual_seed(seed)
    return AlphaZeroNet(shape, actions, blocks=1, channels=8, hidden=8)


def boards(n, seed=0):
    return np.random.default_rng(seed).integers(0, 2, size=(n, *SHAPE)).astype(np.float32)


def test_is_an_engine_evaluator():
    assert isinstance(NetworkEvaluator(make_net()), Evaluator)


def test_evaluate_makes_one_batched_call_with_the_documented_types():
    pool = FakePool(boards(10))
    evaluator = NetworkEvaluator(make_net())
    slots = np.array([7, 2, 5], dtype=np.int64)
    logits, value = evaluator.evaluate(pool, slots, np.random.default_rng(0))
    assert logits.shape == (3, ACTIONS) and logits.dtype == np.float32
    assert value.shape == (3,) and value.dtype == np.float64
    assert len(pool.calls) == 1 and np.array_equal(pool.calls[0], slots)
    assert np.all(np.abs(value) <= 1)


def test_empty_slots_give_empty_arrays():
    evaluator = NetworkEvaluator(make_net())
    logits, value = evaluator.evaluate(FakePool(boards(2)), np.zeros(0, np.int64),
                                       np.random.default_rng(0))
    assert logits.shape == (0, ACTIONS) and logits.dtype == np.float32
    assert value.shape == (0,) and value.dtype == np.float64
    logits, value = evaluator.predict(np.zeros((0, *SHAPE), np.float32))
    assert logits.shape == (0, ACTIONS) and value.shape == (0,)


@pytest.mark.parametrize("options", [dict(autocast_bf16=False, channels_last=False), dict()],
                         ids=["fp32", "default"])
def test_predict_matches_the_net_in_eval_mode(options):
    net = make_net()
    obs = boards(4)
    with torch.no_grad():
        ref_logits, ref_value = net.eval()(torch.from_numpy(obs))
    logits, value = NetworkEvaluator(make_net(), **options).predict(obs)
    assert np.allclose(logits, ref_logits.numpy(), atol=1e-5)
    assert np.allclose(value, ref_value.numpy(), atol=1e-5)


@pytest.mark.parametrize("options", [dict(autocast_bf16=False), dict(), dict(autocast_bf16=True)],
                         ids=["fp32", "default", "bf16"])
def test_row_i_does_not_depend_on_row_j(options):
    evaluator = NetworkEvaluator(make_net(), **options)
    obs = boards(32)  # large enough for "auto" to pick bf16
    other = obs.copy()
    other[1:] = boards(31, seed=1)
    logits_a, value_a = evaluator.predict(obs)
    logits_b, value_b = evaluator.predict(other)
    assert np.allclose(logits_a[0], logits_b[0], atol=1e-6)
    assert np.allclose(value_a[0], value_b[0], atol=1e-6)
    # alone the row runs at batch 1 (fp32 under "auto"): equal up to bf16 rounding
    logits_alone, value_alone = evaluator.predict(obs[:1])
    tolerance = 1e-5 if options.get("autocast_bf16") is False else 5e-2
    assert np.allclose(logits_alone[0], logits_a[0], atol=tolerance)
    assert np.allclose(value_alone[0], value_a[0], atol=tolerance)


def test_a_training_net_is_evaluated_in_eval_mode_and_left_training():
    net = make_net().train()
    evaluator = NetworkEvaluator(net, autocast_bf16=False)
    stats = [b.clone() for b in net.buffers()]
    logits, _ = evaluator.predict(boards(3))
    assert net.training
    assert all(torch.equal(a, b) for a, b in zip(stats, net.buffers()))  # BN stats untouched
    with torch.no_grad():
        ref_logits, _ = net.eval()(torch.from_numpy(boards(3)))
    assert np.allclose(logits, ref_logits.numpy(), atol=1e-5)


def test_flat_observations_and_read_only_input():
    evaluator = NetworkEvaluator(make_net(shape=(4,), actions=2))
    obs = np.random.default_rng(0).standard_normal((5, 4)).astype(np.float32)
    obs.flags.writeable = False
    logits, value = evaluator.predict(obs)
    assert logits.shape == (5, 2) and value.shape == (5,)


def test_wrong_shapes_and_options_raise_value_error():
    evaluator = NetworkEvaluator(make_net())
    with pytest.raises(ValueError, match=r"\[K, \*\[2, 3, 3\]\]"):
        evaluator.predict(np.zeros((2, 2, 6, 7), np.float32))
    with pytest.raises(ValueError, match="shape"):
        evaluator.predict(np.zeros((2, 3, 3), np.float32))
    with pytest.raises(ValueError, match="autocast_bf16"):
        NetworkEvaluator(make_net(), autocast_bf16="yes")


# --- the evaluation cache --------------------------------------------------------------------

class RowByRow(ObservationEvaluator):
    """A NetworkEvaluator in fp32 that computes each row alone: its rows never depend on the
    batch they came in, so a cache in front of it must change nothing, bit for bit."""

    def __init__(self, net):
        self.inner = NetworkEvaluator(net, autocast_bf16=False, channels_last=False)
        self.net, self.num_actions = net, net.num_actions
        self.rows_computed = 0

    def predict(self, obs):
        self.rows_computed += len(obs)
        parts = [self.inner.predict(obs[i:i + 1]) for i in range(len(obs))]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))


def _search_connect4(evaluator, seed=0):
    import games
    from engine import KnownRulesModel, puct_search

    game = games.make("connect4")
    model = KnownRulesModel(game, 4, 65, evaluator, np.random.default_rng(seed))
    for row, moves in enumerate(([], [3], [3, 3], [0, 6, 1])):
        model.set_root(row, game.state_from_actions(moves))
    return puct_search(model, num_simulations=64, rng=np.random.default_rng(seed),
                       dirichlet_fraction=0.0, temperature=0.0)


def test_the_cache_changes_no_search_result_and_saves_evaluations():
    from networks import CachedEvaluator

    net = AlphaZeroNet((2, 6, 7), 7, blocks=1, channels=8, hidden=8).eval()
    plain = RowByRow(net)
    cached_inner = RowByRow(net)
    cached = CachedEvaluator(cached_inner, entries=4096)
    a, b = _search_connect4(plain), _search_connect4(cached)
    np.testing.assert_array_equal(a.visit_counts, b.visit_counts)
    np.testing.assert_array_equal(a.root_value, b.root_value)
    np.testing.assert_array_equal(a.action, b.action)
    # rows 0 and 1 ([] and [3]) and row 2 share positions deep in their trees: some were hits
    assert cached.hits > 0 and cached.misses == cached_inner.rows_computed
    assert cached.hits + cached.misses == plain.rows_computed


def test_the_cache_is_emptied_when_the_weights_change_and_evicts_the_least_recent():
    from networks import CachedEvaluator

    net = make_net()
    cache = CachedEvaluator(NetworkEvaluator(net, autocast_bf16=False), entries=2)
    x = boards(3)
    first = cache.predict(x[:1])
    assert cache.predict(x[:1])[1] == first[1] and cache.hits == 1
    net.load_state_dict(make_net(seed=1).state_dict())  # a new weight version
    fresh = NetworkEvaluator(make_net(seed=1), autocast_bf16=False).predict(x[:1])
    again = cache.predict(x[:1])
    assert cache.hits == 1 and cache.misses == 2  # not answered from the old weights
    np.testing.assert_allclose(again[1], fresh[1], atol=1e-6)
    cache.predict(x[1:3])  # x1, x2 in: x0 (least recently used) goes
    assert list(cache.last_hits) == [False, False]
    cache.predict(x[:1])
    assert list(cache.last_hits) == [False]
    assert len(cache._slots) == 2


def test_a_position_twice_in_one_call_is_computed_once():
    from networks import CachedEvaluator

    net = make_net()
    inner = RowByRow(net)
    cache = CachedEvaluator(inner, entries=8)
    x = boards(2)
    logits, value = cache.predict(np.stack([x[0], x[1], x[0]]))
    assert inner.rows_computed == 2
    np.testing.assert_array_equal(logits[0], logits[2])
    with pytest.raises(ValueError, match="entries"):
        CachedEvaluator(inner, entries=0)
