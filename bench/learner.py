"""Learner throughput: training samples per second of a training step, fp32 vs bf16 autocast,
with and without channels-last, and what learner.mixed_precision="auto" picks on this CPU.

Usage: python bench/learner.py [--blocks 5] [--channels 64] [--batch 256] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from selfplay.config import LearnerConfig  # noqa: E402
from selfplay.algorithms.alphazero import TrainingBatch  # noqa: E402
from selfplay.training.learner import Learner  # noqa: E402
from networks import AlphaZeroNet  # noqa: E402


def make_learner(mode: str, args):
    """A learner in ``mode`` and a fixed batch of random connect4-shaped samples for it."""
    torch.manual_seed(0)
    net = AlphaZeroNet((2, 6, 7), 7, blocks=args.blocks, channels=args.channels, hidden=64)
    learner = Learner(net, LearnerConfig(batch_size=args.batch, optimizer="adam", lr=1e-3,
                                         mixed_precision=mode),
                      rng=np.random.default_rng(0))
    rng = np.random.default_rng(0)
    n = args.batch
    batch = TrainingBatch((rng.random((n, 2, 6, 7)) > 0.7).astype(np.float32),
                          np.ones((n, 7), bool),
                          rng.dirichlet(np.ones(7), size=n).astype(np.float32),
                          rng.uniform(-1, 1, n).astype(np.float32))
    learner.train_step(batch)  # the first step allocates; not timed
    return learner, batch


def rates(modes, args) -> dict[str, float]:
    """Samples/s per mode, the median over ``args.repeats`` steps. The modes take turns, one
    step each in an order that rotates every round, so that a machine whose speed drifts during
    the run (shared cores) moves every mode alike and the ratios stay fair; timed one mode after
    the other, drift on a shared machine can reverse a ratio (docs/benchmarks.md#learner)."""
    learners = {mode: make_learner(mode, args) for mode in modes}
    times = {mode: [] for mode in modes}
    for round_ in range(args.repeats):
        for k in range(len(modes)):
            mode = modes[(round_ + k) % len(modes)]
            learner, batch = learners[mode]
            start = time.perf_counter()
            learner.train_step(batch)
            times[mode].append(time.perf_counter() - start)
    return {mode: args.batch / statistics.median(times[mode]) for mode in modes}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--channels", type=int, default=64)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    figures = {mode: round(r) for mode, r in rates(("off", "bf16", "auto"), args).items()}
    learner = Learner(AlphaZeroNet((2, 6, 7), 7, blocks=1, channels=8, hidden=8),
                      LearnerConfig(mixed_precision="auto"), rng=np.random.default_rng(0))
    auto = f"bf16 {learner.bf16}, channels-last {learner.channels_last}"
    print(f"connect4 {args.blocks}x{args.channels}, batch {args.batch}, {args.threads} "
          f"thread(s): fp32 {figures['off']} "
          f"samples/s, bf16 autocast + channels-last {figures['bf16']} samples/s "
          f"({figures['bf16'] / figures['off']:.2f}x), auto ({auto}) {figures['auto']} samples/s "
          f"({figures['auto'] / figures['off']:.2f}x)")
    print(json.dumps({"fp32_samples_per_s": figures["off"], "bf16_samples_per_s": figures["bf16"],
                      "auto_samples_per_s": figures["auto"]}))


if __name__ == "__main__":
    main()
