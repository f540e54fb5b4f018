"""Inference throughput of the AlphaZero nets, one thread: torch through NetworkEvaluator.predict
(fp32, bf16 autocast, channels-last, torch.compile) and the other inference backends
(OpenVINO f32 and bf16 through networks.OpenVINOEvaluator; ONNX Runtime fp32) where installed;
the backends whose package is missing are named as skipped.

Usage: ``python bench/inference.py [--repeats 5] [--no-compile] [--nets connect4_b5c64]
[--batches 1 16 128]``.

For each net (connect4 [2, 6, 7] / 7 actions at 5x64, 4x64, 2x32; tictactoe [2, 3, 3] / 9 at
2x32; a flat [4] / 2 MLP at 2x64) and batch size (1, 16, 64, 256 by default) it times the
evaluator in every mode, the modes interleaved within each repeat so that load from other
processes hits them alike, and prints the median positions/s and the ratio to fp32 of the same
run. Then it checks how far bf16 moves the
outputs (argmax agreement of the policy, value differences) on random positions, with batch-norm
statistics warmed up on those positions so that eval mode sees realistic activations. For each
net it also counts the FLOPs of one position's forward pass (torch's FlopCounterMode) and reports
the FLOP/s every mode reached, and the time of one OpenVINO export (convert + compile). The last
line is one JSON object with every figure.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from networks import AlphaZeroNet, NetworkEvaluator  # noqa: E402

from bench.extras import runnable  # noqa: E402

NETS = (
    # name, observation shape, actions, constructor kwargs
    ("connect4_b5c64", (2, 6, 7), 7, dict(blocks=5, channels=64, hidden=64)),
    ("connect4_b4c64", (2, 6, 7), 7, dict(blocks=4, channels=64, hidden=64)),
    ("connect4_b2c32", (2, 6, 7), 7, dict(blocks=2, channels=32, hidden=32)),
    ("tictactoe_b2c32", (2, 3, 3), 9, dict(blocks=2, channels=32, hidden=32)),
    ("cartpole_mlp_b2w64", (4,), 2, dict(blocks=2, channels=64, hidden=64, value_head="scalar")),
)
MODES = {
    # name: NetworkEvaluator options; "default" is whatever NetworkEvaluator does by default
    "fp32": dict(autocast_bf16=False, channels_last=False),
    "bf16": dict(autocast_bf16=True, channels_last=False),
    "channels_last": dict(autocast_bf16=False, channels_last=True),
    "channels_last_bf16": dict(autocast_bf16=True, channels_last=True),
    "compile": dict(autocast_bf16=False, channels_last=False, compile=True),
    "compile_channels_last_bf16": dict(autocast_bf16=True, channels_last=True, compile=True),
    "default": dict(),
}


def _openvino(precision):
    def make(net):
        from networks.openvino_evaluator import OpenVINOEvaluator

        return OpenVINOEvaluator(net, precision=precision, threads=1)
    return make


class OnnxRuntimeEvaluator:
    """The net exported with torch.onnx.export (dynamic batch), run by ONNX Runtime on one thread."""

    def __init__(self, net):
        import io

        import onnxruntime as ort

        buffer = io.BytesIO()
        example = torch.zeros((1, *net.observation_shape))
        torch.onnx.export(net.eval(), (example,), buffer, input_names=["obs"],
                          output_names=["logits", "value"], dynamic_axes={"obs": {0: "batch"}},
                          dynamo=False)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.session = ort.InferenceSession(buffer.getvalue(), options,
                                            providers=["CPUExecutionProvider"])

    def predict(self, obs):
        logits, value = self.session.run(None, {"obs": np.ascontiguousarray(obs, np.float32)})
        return logits, value.astype(np.float64)


BACKENDS = {
    # name: a factory of an evaluator with predict(obs) -> (logits, value)
    "openvino_f32": _openvino("f32"),
    "openvino_bf16": _openvino("bf16"),
    "onnxruntime_fp32": OnnxRuntimeEvaluator,
}
BACKEND_NEEDS = {"openvino_f32": "openvino", "openvino_bf16": "openvino",
                 "onnxruntime_fp32": "onnxruntime"}  # the package each backend imports


def forward_flops(net, shape) -> int:
    """FLOPs of one position's forward pass (multiply-adds count 2)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        net(torch.zeros((1, *shape)))
    return int(counter.get_total_flops())


def random_positions(rng: np.random.Generator, n: int, shape: tuple[int, ...]) -> np.ndarray:
    """[n, 2, H, W] planes of disjoint stones (mine, theirs) at a random fill per position, or
    [n, F] standard normal features."""
    if len(shape) == 1:
        return rng.standard_normal((n, *shape)).astype(np.float32)
    _, h, w = shape
    fill = rng.uniform(0.0, 0.8, size=(n, 1, 1))
    cells = rng.random((n, h, w))
    mine = cells < fill / 2
    theirs = (cells >= fill / 2) & (cells < fill)
    return np.stack([mine, theirs], axis=1).astype(np.float32)


def warmed_net(shape, actions, kwargs, positions: np.ndarray) -> AlphaZeroNet:
    """A seeded random net whose batch-norm running statistics come from ``positions``."""
    torch.manual_seed(0)
    net = AlphaZeroNet(shape, actions, **kwargs)
    net.train()
    with torch.no_grad():
        for chunk in np.array_split(positions, 8):
            net(torch.from_numpy(chunk))
    return net.eval()


def make_evaluators(net, modes):
    evaluators, skipped = {}, {}
    for mode in modes:
        try:
            if mode in BACKENDS:
                evaluators[mode] = BACKENDS[mode](copy.deepcopy(net))
            else:
                evaluators[mode] = NetworkEvaluator(copy.deepcopy(net), **MODES[mode])
        except Exception as error:  # a compiler problem or a missing package must not end it
            skipped[mode] = f"{type(error).__name__}: {error}"[:200]
    return evaluators, skipped


def time_calls(evaluator, obs, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        evaluator.predict(obs)
    return time.perf_counter() - start


def bench_net(name, shape, actions, kwargs, modes, batches, repeats, target_s, rng):
    positions = random_positions(rng, 4096, shape)
    net = warmed_net(shape, actions, kwargs, positions)
    flops = forward_flops(net, shape)
    evaluators, skipped = make_evaluators(net, modes)
    for mode, reason in skipped.items():
        print(f"{name:16s} skipped {mode}: {reason}", flush=True)
    export_seconds = None
    if "openvino_bf16" in evaluators:
        evaluator = evaluators["openvino_bf16"]
        with torch.no_grad():
            for p in evaluator.net.parameters():
                p.mul_(1.0)  # a new weight version: the next call converts and compiles again
        start = time.perf_counter()
        evaluator.predict(positions[:1])
        export_seconds = time.perf_counter() - start
        print(f"{name:16s} OpenVINO export (convert + compile) {export_seconds:.2f} s", flush=True)
    rows = {}
    for batch in batches:
        obs = positions[:batch]
        for mode, evaluator in list(evaluators.items()):
            try:
                for _ in range(3):  # warm-up; the first compiled calls compile
                    evaluator.predict(obs)
            except Exception as error:
                skipped[mode] = f"{type(error).__name__}: {error}"[:200]
                del evaluators[mode]
        per_call = time_calls(evaluators["fp32"], obs, 5) / 5
        calls = max(3, int(target_s / per_call))
        samples = {mode: [] for mode in evaluators}
        for _ in range(repeats):
            for mode, evaluator in evaluators.items():
                samples[mode].append(calls * batch / time_calls(evaluator, obs, calls))
        medians = {mode: statistics.median(s) for mode, s in samples.items()}
        rows[batch] = {mode: dict(positions_per_s=round(m, 1),
                                  ratio_to_fp32=round(m / medians["fp32"], 3),
                                  gflop_per_s=round(m * flops / 1e9, 1))
                       for mode, m in medians.items()}
        print(f"{name:16s} batch {batch:3d}  " + "  ".join(
            f"{mode} {m:9.0f}/s ({m / medians['fp32']:.2f}x)" for mode, m in medians.items()),
            flush=True)
    agreement = output_agreement(evaluators, positions)
    print(f"{name:16s} vs fp32 on {len(positions)} positions: " + "  ".join(
        f"{mode}: argmax {a['argmax_agreement']:.4f} max|dv| {a['max_abs_value_diff']:.4f}"
        for mode, a in agreement.items()), flush=True)
    return dict(net=kwargs, observation_shape=list(shape), num_actions=actions,
                flops_per_position=flops, openvino_export_seconds=export_seconds,
                throughput=rows, agreement=agreement, skipped=skipped)


def output_agreement(evaluators, positions):
    """Each mode against fp32: share of equal policy argmaxes, value and logit differences."""
    ref_logits, ref_value = evaluators["fp32"].predict(positions)
    out = {}
    for mode, evaluator in evaluators.items():
        if mode == "fp32":
            continue
        logits, value = evaluator.predict(positions)
        out[mode] = dict(
            argmax_agreement=float(np.mean(logits.argmax(1) == ref_logits.argmax(1))),
            max_abs_value_diff=float(np.max(np.abs(value - ref_value))),
            mean_abs_value_diff=float(np.mean(np.abs(value - ref_value))),
            max_abs_logit_diff=float(np.max(np.abs(logits - ref_logits))),
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--target-seconds", type=float, default=0.15,
                        help="time per measurement of one mode")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile modes")
    parser.add_argument("--nets", nargs="+", default=None, help="names of the nets to time")
    parser.add_argument("--modes", nargs="+", default=None,
                        help="torch modes and backends to time (fp32, the reference, always)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    modes = [m for m in [*MODES, *BACKENDS]
             if not (args.no_compile and m.startswith("compile"))
             and (args.modes is None or m in args.modes or m == "fp32")]
    modes, not_installed = runnable(modes, BACKEND_NEEDS)
    rng = np.random.default_rng(0)
    results = {}
    for name, shape, actions, kwargs in NETS:
        if args.nets and name not in args.nets:
            continue
        results[name] = bench_net(name, shape, actions, kwargs, modes, args.batches,
                                  args.repeats, args.target_seconds, rng)
        results[name]["skipped"].update(
            {m: f"not installed: {BACKEND_NEEDS[m]}" for m in not_installed})
    print(json.dumps(dict(torch=torch.__version__, threads=torch.get_num_threads(),
                          repeats=args.repeats, results=results)))


if __name__ == "__main__":
    main()
