"""An AlphaZero network compiled by OpenVINO, as the engine's leaf evaluator.

The same face as ``NetworkEvaluator`` (``evaluate(pool, slots, rng)``, ``predict(obs)``), for
CPUs where OpenVINO's kernels beat torch's at the batch sizes search uses (docs/benchmarks.md#network-inference).
The net is converted from torch (``openvino.convert_model``, traced in eval mode with a dynamic
batch dimension) and compiled for one stream and ``threads`` inference threads.

Weights. The compiled model holds a copy of the weights. Every call checks torch's version
counters of the net's parameters and buffers (a ``load_state_dict`` or an optimiser step bumps
them) and converts again when they moved, so a published weight version is never searched with
the old one; ``exports`` and ``export_seconds`` say what that cost.

Importing this module imports ``openvino`` (an optional dependency).
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

import openvino as ov

from networks.evaluator import ObservationEvaluator, checked_observations, weights_version

PRECISIONS = ("bf16", "f32")


class OpenVINOEvaluator(ObservationEvaluator):
    """Priors and values of ``net`` (``obs [B, *shape] -> (logits [B, A], value [B])``) computed
    by OpenVINO on the CPU.

    Args:
        net: the network (an ``AlphaZeroNet``: ``num_actions`` and ``observation_shape``).
        precision: ``"bf16"`` (OpenVINO's inference precision hint: bf16 matmuls and
            convolutions with AMX where the CPU has it) or ``"f32"``.
        threads: OpenVINO's inference threads (one per actor process, as torch's).
    """

    def __init__(self, net: nn.Module, *, precision: str = "bf16", threads: int = 1):
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a positive int, got {threads!r}")
        self.net = net
        self.num_actions = int(net.num_actions)
        self.observation_shape = tuple(int(d) for d in net.observation_shape)
        self.precision = precision
        self.threads = threads
        self.core = ov.Core()
        self.exports = 0
        self.export_seconds = 0.0
        self._weights_version: tuple[int, ...] | None = None
        self._request = None
        self._refresh()

    def predict(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """observations [K, *observation_shape] -> (logits [K, A] float32, value [K] float64)."""
        obs = checked_observations(observations, self.observation_shape)
        if len(obs) == 0:
            return self._empty()
        self._refresh()
        result = self._request.infer({0: obs})
        logits = np.asarray(result[self._outputs[0]], dtype=np.float32)
        value = np.asarray(result[self._outputs[1]], dtype=np.float64).reshape(len(obs))
        return logits.reshape(len(obs), self.num_actions), value

    # --- helpers -------------------------------------------------------------------------------

    def _refresh(self) -> None:
        """Converts and compiles the net again if its weights changed since the last time."""
        version = weights_version(self.net)
        if version == self._weights_version:
            return
        start = time.perf_counter()
        was_training = self.net.training
        self.net.eval()
        try:
            example = torch.zeros((1, *self.observation_shape), dtype=torch.float32)
            with torch.no_grad():
                model = ov.convert_model(self.net, example_input=example,
                                         input=[ov.PartialShape([-1, *self.observation_shape])])
        finally:
            if was_training:
                self.net.train()
        compiled = self.core.compile_model(model, "CPU", {
            "INFERENCE_PRECISION_HINT": self.precision,
            "INFERENCE_NUM_THREADS": self.threads,
            "NUM_STREAMS": 1,
            "PERFORMANCE_HINT": "LATENCY",
        })
        self._request = compiled.create_infer_request()
        self._outputs = compiled.outputs
        self._weights_version = version
        self.exports += 1
        self.export_seconds += time.perf_counter() - start
