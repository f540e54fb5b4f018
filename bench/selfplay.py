"""Self-play throughput: positions per second of one actor with a game's default config, and the
share of the time spent in network forward passes (the search must not be the bottleneck).

Usage: python bench/selfplay.py [--game connect4] [--moves 20] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402
from selfplay.actor import Actor  # noqa: E402
from selfplay.config import load_config  # noqa: E402
from selfplay.model_io import build_network  # noqa: E402


class TimedEvaluator:
    """Wraps an evaluator and adds up the seconds spent in it (observations + forward pass)."""

    def __init__(self, inner):
        self.inner = inner
        self.seconds = 0.0
        self.forward_seconds = 0.0
        self.calls = 0
        self.positions = 0

    def evaluate(self, pool, slots, rng):
        start = time.perf_counter()
        obs = pool.observations(slots)
        mid = time.perf_counter()
        out = self.inner.predict(obs)
        end = time.perf_counter()
        self.forward_seconds += end - mid
        self.seconds += end - start
        self.calls += 1
        self.positions += len(slots)
        return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--game", default="connect4")
    parser.add_argument("--moves", type=int, default=20, help="moves of all B games to time")
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    torch.set_num_threads(1)
    game = games.make(args.game)
    config = load_config(args.game, None, args.set)
    net = build_network(game, config, seed=0).eval()
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
    evaluator = TimedEvaluator(actor.model.evaluator)  # the known-rules model's leaf evaluator
    actor.model.evaluator = evaluator
    actor.play_move()  # warm-up: compilation, first calls
    evaluator.seconds = evaluator.forward_seconds = 0.0
    evaluator.calls = evaluator.positions = 0
    before = actor.positions_played
    start = time.perf_counter()
    for _ in range(args.moves):
        actor.play_move()
    seconds = time.perf_counter() - start
    positions = actor.positions_played - before
    figures = {
        "game": args.game,
        "num_parallel_games": config.selfplay.num_parallel_games,
        "num_simulations": config.search.num_simulations,
        "gumbel": config.search.gumbel,
        "network": f"{config.network.blocks}x{config.network.channels}",
        "positions_per_s": round(positions / seconds, 1),
        "simulations_per_s": round(positions * config.search.num_simulations / seconds),
        "forward_share": round(evaluator.forward_seconds / seconds, 3),
        "evaluator_share": round(evaluator.seconds / seconds, 3),
        "mean_forward_batch": round(evaluator.positions / max(evaluator.calls, 1), 1),
    }
    print(f"{args.game}: {figures['positions_per_s']} positions/s "
          f"({figures['simulations_per_s']} simulations/s) with B={figures['num_parallel_games']}, "
          f"{figures['num_simulations']} sims ({'Gumbel' if figures['gumbel'] else 'PUCT'}), "
          f"net {figures['network']}")
    print(f"time in network forward passes: {100 * figures['forward_share']:.1f}% "
          f"(with observation building {100 * figures['evaluator_share']:.1f}%); the rest is "
          f"search and rules; mean forward batch {figures['mean_forward_batch']}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
