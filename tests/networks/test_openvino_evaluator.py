"""The OpenVINO backend against torch: the same outputs within a stated tolerance, a fresh
compile when the weights change, and the evaluator face."""

import numpy as np
import pytest
import torch

pytest.importorskip("openvino", reason="OpenVINO is not installed (pip install 'zeroplay[openvino]')")

from networks import AlphaZeroNet, NetworkEvaluator  # noqa: E402
from networks.openvino_evaluator import OpenVINOEvaluator  # noqa: E402

SHAPE, ACTIONS = (2, 6, 7), 7


def _net(seed=0):
    torch.manual_seed(seed)
    net = AlphaZeroNet(SHAPE, ACTIONS, blocks=2, channels=16, hidden=16)
    positions = _positions(256, seed=seed + 10)
    net.train()
    with torch.no_grad():  # batch-norm statistics of real-looking positions
        net(torch.from_numpy(positions))
    return net.eval()


def _positions(n, seed=0):
    rng = np.random.default_rng(seed)
    cells = rng.random((n, 6, 7))
    fill = rng.uniform(0, 0.8, (n, 1, 1))
    return np.stack([cells < fill / 2, (cells >= fill / 2) & (cells < fill)], 1).astype(np.float32)


@pytest.mark.parametrize("precision, tolerance", [("f32", 1e-4), ("bf16", 0.05)])
def test_outputs_match_torch_fp32_within_the_stated_tolerance(precision, tolerance):
    net = _net()
    reference = NetworkEvaluator(net, autocast_bf16=False, channels_last=False)
    backend = OpenVINOEvaluator(net, precision=precision)
    for batch in (1, 5, 64):  # the batch dimension is dynamic
        obs = _positions(batch, seed=batch)
        (ref_logits, ref_value), (logits, value) = reference.predict(obs), backend.predict(obs)
        assert logits.shape == (batch, ACTIONS) and value.shape == (batch,)
        assert logits.dtype == np.float32 and value.dtype == np.float64
        np.testing.assert_allclose(logits, ref_logits, atol=tolerance)
        np.testing.assert_allclose(value, ref_value, atol=tolerance)
    assert backend.exports == 1


def test_a_weight_change_compiles_again_before_the_next_answer():
    net = _net()
    backend = OpenVINOEvaluator(net, precision="f32")
    obs = _positions(4)
    before = backend.predict(obs)
    net.load_state_dict(_net(seed=1).state_dict())
    after = backend.predict(obs)
    expected = NetworkEvaluator(_net(seed=1), autocast_bf16=False).predict(obs)
    assert backend.exports == 2 and backend.export_seconds > 0
    np.testing.assert_allclose(after[1], expected[1], atol=1e-4)
    assert not np.allclose(after[1], before[1])
    backend.predict(obs)
    assert backend.exports == 2  # unchanged weights: no new compile


def test_bad_options_and_shapes_are_value_errors():
    net = _net()
    with pytest.raises(ValueError, match="precision"):
        OpenVINOEvaluator(net, precision="fp8")
    with pytest.raises(ValueError, match="threads"):
        OpenVINOEvaluator(net, threads=0)
    with pytest.raises(ValueError, match="expected observations of shape"):
        OpenVINOEvaluator(net).predict(np.zeros((2, 3, 3), np.float32))
