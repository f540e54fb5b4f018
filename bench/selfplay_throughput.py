"""Self-play throughput: positions per second of one actor with a game's default config, and the
share of the time spent in network forward passes (the search must not be the bottleneck).

Variants, timed in one run (interleaved when --repeats > 1): ``baseline`` (no evaluation cache,
torch), ``cache`` (the cache, torch), ``openvino`` (no cache, the OpenVINO backend),
``cache_openvino`` (both) and ``default`` (the config as it is); the OpenVINO variants run where
OpenVINO is installed and are named as skipped elsewhere. The last line is one JSON object with
``baseline_positions_per_s``, ``positions_per_s`` (the default), the cache's hit rate by ply and
the ``skipped`` variants.

Usage: python bench/selfplay_throughput.py [--game connect4] [--moves 20] [--repeats 1]
       [--variants baseline cache openvino cache_openvino default] [--set key=value ...]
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

import games  # noqa: E402
from selfplay.sources.actor import Actor  # noqa: E402
from selfplay.config import apply_overrides, load_config  # noqa: E402
from selfplay.model_io import build_network  # noqa: E402

from bench.extras import runnable  # noqa: E402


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
        obs = self.last_obs = pool.observations(slots)
        mid = time.perf_counter()
        out = self.inner.predict(obs)
        end = time.perf_counter()
        self.forward_seconds += end - mid
        self.seconds += end - start
        self.calls += 1
        self.positions += len(slots)
        return out


VARIANTS = {
    # name: overrides on top of the game's default config
    "baseline": ["search.eval_cache_entries=0", "search.inference_backend=torch"],
    "cache": ["search.inference_backend=torch"],
    "openvino": ["search.eval_cache_entries=0", "search.inference_backend=openvino"],
    "cache_openvino": ["search.inference_backend=openvino"],
    "default": [],
}
VARIANT_NEEDS = {"openvino": "openvino", "cache_openvino": "openvino"}  # the extra each imports


class PlyHits:
    """Cache hits by ply (stones on the board: the sum of the observation planes)."""

    def __init__(self):
        self.hits: dict[int, int] = {}
        self.lookups: dict[int, int] = {}

    def record(self, obs, hits):
        plies = np.rint(obs.reshape(len(obs), -1).sum(axis=1)).astype(int)
        for ply, hit in zip(plies, hits):
            self.lookups[ply] = self.lookups.get(ply, 0) + 1
            self.hits[ply] = self.hits.get(ply, 0) + int(hit)

    def rates(self) -> dict[int, float]:
        return {int(p): round(self.hits[p] / self.lookups[p], 3) for p in sorted(self.lookups)}


class TimedCacheEvaluator(TimedEvaluator):
    """TimedEvaluator that also records the cache's hits by ply."""

    def __init__(self, inner, ply_hits):
        super().__init__(inner)
        self.ply_hits = ply_hits

    def evaluate(self, pool, slots, rng):
        out = super().evaluate(pool, slots, rng)
        if hasattr(self.inner, "last_hits"):
            self.ply_hits.record(self.last_obs, self.inner.last_hits)
        return out


def time_variant(game, config, moves: int, ply_hits=None) -> dict:
    net = build_network(game, config, seed=0).eval()
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0))
    evaluator = TimedCacheEvaluator(actor.model.evaluator, ply_hits or PlyHits())
    actor.model.evaluator = evaluator
    actor.play_move()  # warm-up: compilation, first calls
    evaluator.seconds = evaluator.forward_seconds = 0.0
    evaluator.calls = evaluator.positions = 0
    before = actor.positions_played
    start = time.perf_counter()
    for _ in range(moves):
        actor.play_move()
    seconds = time.perf_counter() - start
    positions = actor.positions_played - before
    inner = evaluator.inner
    return {
        "positions_per_s": round(positions / seconds, 1),
        "simulations_per_s": round(positions * config.search.num_simulations / seconds),
        "forward_share": round(evaluator.forward_seconds / seconds, 3),
        "evaluator_share": round(evaluator.seconds / seconds, 3),
        "mean_forward_batch": round(evaluator.positions / max(evaluator.calls, 1), 1),
        "cache_hit_rate": round(inner.hit_rate, 3) if hasattr(inner, "hit_rate") else None,
    }


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--game", default="connect4")
    parser.add_argument("--moves", type=int, default=20, help="moves of all B games to time")
    parser.add_argument("--repeats", type=int, default=1, help="runs of each variant (medians)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    torch.set_num_threads(1)
    game = games.make(args.game)
    config = load_config(args.game, None, args.set)
    variants, skipped = runnable(args.variants, VARIANT_NEEDS)
    runs: dict[str, list[dict]] = {v: [] for v in variants}
    ply_hits = PlyHits()
    for _ in range(args.repeats):
        for variant in variants:  # interleaved, so that load from elsewhere hits all alike
            variant_config = apply_overrides(config, [*VARIANTS[variant], *args.set])
            runs[variant].append(time_variant(game, variant_config, args.moves,
                                              ply_hits if variant == "cache" else None))
    medians = {v: {k: (statistics.median(r[k] for r in rs) if rs[0][k] is not None else None)
                   for k in rs[0]} for v, rs in runs.items()}
    for variant, figures in medians.items():
        print(f"{args.game} {variant:9s}: {figures['positions_per_s']:.1f} positions/s "
              f"({figures['simulations_per_s']:.0f} simulations/s), forward passes "
              f"{100 * figures['forward_share']:.1f}% of the time, mean batch "
              f"{figures['mean_forward_batch']}, cache hit rate {figures['cache_hit_rate']}")
    out = {
        "game": args.game,
        "num_parallel_games": config.selfplay.num_parallel_games,
        "num_simulations": config.search.num_simulations,
        "gumbel": config.search.gumbel,
        "network": f"{config.network.blocks}x{config.network.channels}",
        "moves": args.moves, "repeats": args.repeats,
        "variants": medians,
        "skipped": skipped,
        "cache_hit_rate_by_ply": ply_hits.rates(),
    }
    if "baseline" in medians:
        out["baseline_positions_per_s"] = medians["baseline"]["positions_per_s"]
    if "default" in medians:
        out["positions_per_s"] = medians["default"]["positions_per_s"]
        out["forward_share"] = medians["default"]["forward_share"]
    if "baseline" in medians and "default" in medians:
        out["speedup"] = round(out["positions_per_s"] / out["baseline_positions_per_s"], 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
