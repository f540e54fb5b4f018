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
from selfplay.learner import Learner  # noqa: E402
from networks import AlphaZeroNet  # noqa: E402


def rate(mode: str, args) -> float:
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
    learner.train_step(batch)
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        learner.train_step(batch)
        times.append(time.perf_counter() - start)
    return n / statistics.median(times)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--channels", type=int, default=64)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    figures = {mode: round(rate(mode, args)) for mode in ("off", "bf16", "auto")}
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
