"""Learner throughput: training samples per second of a training step.

``--algo alphazero`` (the default): connect4's AlphaZero net, fp32 vs bf16 autocast, with and
without channels-last, and what learner.mixed_precision="auto" picks on this CPU.

``--algo muzero``: a game's default MuZero config (``--game``, connect4 by default; MinAtar as
``minatar:breakout``) on random K-step unrolls of its shapes, and each ``--variant
NAME:KEY=VALUE[,KEY=VALUE...]`` beside it (config overrides); the last line's JSON gives each
variant's samples/s and its ratio to the default's.

In both, the variants take turns step by step (see ``rates``).

Usage: python bench/learner.py [--blocks 5] [--channels 64] [--batch 256] [--threads 1]
       python bench/learner.py --algo muzero [--game connect4] [--variant dyn1:muzero.dynamics_blocks=1]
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

import games  # noqa: E402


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


def make_muzero_learner(overrides, args):
    """A MuZero learner with ``args.game``'s default config plus ``overrides``, and a fixed batch
    of random unrolls of the game's shapes (every step inside the game, as most are), with the
    next observations the consistency loss reads and the end head's targets where the config
    has them."""
    from selfplay.algorithms import muzero
    from selfplay.config import load_config

    game = games.make(args.game)
    config = load_config(args.game, overrides=overrides, algorithm="muzero")
    learner = Learner(muzero.build_network(game, config, seed=0), config.learner,
                      rng=np.random.default_rng(0), algorithm=muzero,
                      algorithm_config=config.muzero)
    rng = np.random.default_rng(0)
    n, k, a = config.learner.batch_size, config.muzero.unroll_steps, game.num_actions
    # Named only where the config reads them, so that the script runs on older trees too.
    extras = {}
    if getattr(config.muzero, "consistency_weight", 0) > 0:
        extras["next_observations"] = (rng.random((n, k + 1, *game.observation_shape))
                                       > 0.7).astype(np.float32)
    if getattr(config.muzero, "end_loss_weight", 0) > 0:
        extras.update(ended=np.zeros((n, k + 1), bool), ended_known=np.ones((n, k + 1), bool))
    batch = muzero.UnrollBatch(
        observations=(rng.random((n, *game.observation_shape)) > 0.7).astype(np.float32),
        legal_masks=np.ones((n, a), bool), actions=rng.integers(a, size=(n, k)),
        values=rng.uniform(-1, 1, (n, k + 1)).astype(np.float32),
        rewards=rng.choice([-1.0, 0.0, 1.0], (n, k + 1)).astype(np.float32),
        policies=rng.dirichlet(np.ones(a), size=(n, k + 1)).astype(np.float32),
        inside=np.ones((n, k + 1), bool), **extras)
    learner.train_step(batch)  # the first step allocates; not timed
    return learner, batch


def rates(learners: dict, repeats: int) -> dict[str, float]:
    """Samples/s per variant (name -> (learner, batch)), the median over ``repeats`` steps.
    The variants take turns, one step each in an order that rotates every round, so that a
    machine whose speed drifts during the run (shared cores) moves every variant alike and the
    ratios stay fair; timed one after the other, drift on a shared machine can reverse a ratio
    (docs/benchmarks.md#learner)."""
    modes = list(learners)
    times = {mode: [] for mode in modes}
    for round_ in range(repeats):
        for k in range(len(modes)):
            mode = modes[(round_ + k) % len(modes)]
            learner, batch = learners[mode]
            start = time.perf_counter()
            learner.train_step(batch)
            times[mode].append(time.perf_counter() - start)
    return {mode: len(learners[mode][1].observations) / statistics.median(times[mode])
            for mode in modes}


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``NAME:KEY=VALUE[,KEY=VALUE...]`` -> (NAME, overrides)."""
    name, sep, overrides = text.partition(":")
    if not sep or not name or not overrides:
        raise SystemExit(f"error: --variant expects NAME:KEY=VALUE[,KEY=VALUE...], got {text!r}")
    return name, overrides.split(",")


def muzero_main(args) -> None:
    variants = {"default": [], **dict(parse_variant(v) for v in args.variant)}
    figures = {name: round(r) for name, r in rates(
        {name: make_muzero_learner(overrides, args) for name, overrides in variants.items()},
        args.repeats).items()}
    for name, overrides in variants.items():
        print(f"{args.game} muzero {name} ({' '.join(overrides) or 'the default config'}): "
              f"{figures[name]} samples/s ({figures[name] / figures['default']:.2f}x)")
    print(json.dumps({"game": args.game, "algo": "muzero", "samples_per_s": figures,
                      "ratio": {n: round(f / figures["default"], 3) for n, f in figures.items()},
                      "variants": variants}))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--algo", choices=("alphazero", "muzero"), default="alphazero")
    parser.add_argument("--game", default="connect4", help="muzero: the game whose config to time")
    parser.add_argument("--variant", action="append", default=[],
                        help="muzero: NAME:KEY=VALUE[,KEY=VALUE...], timed beside the default")
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--channels", type=int, default=64)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.algo == "muzero":
        muzero_main(args)
        return
    figures = {mode: round(r) for mode, r in rates(
        {mode: make_learner(mode, args) for mode in ("off", "bf16", "auto")},
        args.repeats).items()}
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
