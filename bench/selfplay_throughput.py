"""Self-play throughput: positions per second of one actor with a game's default config, and the
share of the time spent in network forward passes (the search must not be the bottleneck).

Variants, timed in one run (interleaved when --repeats > 1): ``baseline`` (no evaluation cache,
torch), ``cache`` (the cache, torch), ``openvino`` (no cache, the OpenVINO backend),
``cache_openvino`` (both) and ``default`` (the config as it is); the OpenVINO variants run where
OpenVINO is installed and are named as skipped elsewhere. The last line is one JSON object with
``baseline_positions_per_s``, ``positions_per_s`` (the default), the cache's hit rate by ply and
the ``skipped`` variants.

``--algo muzero``: the game's default MuZero config searching inside its (untrained) learned
model; the forward share is the time in ``initial_inference`` and ``recurrent_inference``; the
known-rules variants above do not apply, so ``default`` runs unless ``--variants`` names others.

``--variant NAME:KEY=VALUE[,KEY=VALUE...]`` (either algorithm) adds a variant with those config
overrides, timed beside the others; the JSON's ``ratio`` gives each variant's positions/s over the
default's.

Usage: python bench/selfplay_throughput.py [--game connect4] [--moves 20] [--repeats 1]
       [--variants baseline cache openvino cache_openvino default] [--set key=value ...]
       python bench/selfplay_throughput.py --algo muzero [--variant dyn1:muzero.dynamics_blocks=1]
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
from selfplay import algorithms  # noqa: E402
from selfplay.sources.actor import Actor  # noqa: E402
from selfplay.config import apply_overrides, load_config  # noqa: E402
from selfplay.model_io import build_network  # noqa: E402

from bench.extras import runnable  # noqa: E402
from bench.learner import parse_variant  # noqa: E402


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
    inner = evaluator.inner
    return figures(actor.positions_played - before, seconds, config, evaluator,
                   evaluator.forward_seconds,
                   round(inner.hit_rate, 3) if hasattr(inner, "hit_rate") else None)


def figures(positions: int, seconds: float, config, timer, forward_seconds: float,
            cache_hit_rate) -> dict:
    """One timed run's figures; ``timer`` has ``seconds``, ``calls`` and ``positions``."""
    return {
        "positions_per_s": round(positions / seconds, 1),
        "simulations_per_s": round(positions * config.search.num_simulations / seconds),
        "forward_share": round(forward_seconds / seconds, 3),
        "evaluator_share": round(timer.seconds / seconds, 3),
        "mean_forward_batch": round(timer.positions / max(timer.calls, 1), 1),
        "cache_hit_rate": cache_hit_rate,
    }


class TimedNet:
    """Adds up the seconds a MuZero net spends in its two inference methods (the learned
    model's forward passes), patched onto the instance."""

    def __init__(self, net):
        self.seconds = 0.0
        self.calls = 0
        self.positions = 0
        for name in ("initial_inference", "recurrent_inference"):
            setattr(net, name, self._timed(getattr(net, name)))

    def _timed(self, method):
        def timed(first, *rest):
            start = time.perf_counter()
            out = method(first, *rest)
            self.seconds += time.perf_counter() - start
            self.calls += 1
            self.positions += len(first)
            return out
        return timed


def time_learned_variant(game, config, moves: int) -> dict:
    """As ``time_variant`` for MuZero: search inside the net's learned model."""
    net = build_network(game, config, seed=0).eval()  # config.run.algorithm is muzero
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(0),
                  algorithm=algorithms.get("muzero"))
    actor.play_move()  # warm-up
    timer = TimedNet(net)
    before = actor.positions_played
    start = time.perf_counter()
    for _ in range(moves):
        actor.play_move()
    seconds = time.perf_counter() - start
    return figures(actor.positions_played - before, seconds, config, timer, timer.seconds, None)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--algo", choices=("alphazero", "muzero"), default="alphazero")
    parser.add_argument("--variant", action="append", default=[],
                        help="NAME:KEY=VALUE[,KEY=VALUE...], a variant timed beside the others")
    parser.add_argument("--game", default="connect4")
    parser.add_argument("--moves", type=int, default=20, help="moves of all B games to time")
    parser.add_argument("--repeats", type=int, default=1, help="runs of each variant (medians)")
    parser.add_argument("--variants", nargs="+", default=None, choices=list(VARIANTS))
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    torch.set_num_threads(1)
    game = games.make(args.game)
    config = load_config(args.game, None, args.set, algorithm=args.algo)
    named = args.variants or (list(VARIANTS) if args.algo == "alphazero" else ["default"])
    variants, skipped = runnable(named, VARIANT_NEEDS)
    overrides = {v: VARIANTS[v] for v in variants}
    overrides.update(parse_variant(v) for v in args.variant)
    runs: dict[str, list[dict]] = {v: [] for v in overrides}
    ply_hits = PlyHits()
    for _ in range(args.repeats):
        for variant, changes in overrides.items():  # interleaved: load from elsewhere hits all alike
            variant_config = apply_overrides(config, [*changes, *args.set])
            if args.algo == "muzero":
                runs[variant].append(time_learned_variant(game, variant_config, args.moves))
            else:
                runs[variant].append(time_variant(game, variant_config, args.moves,
                                                  ply_hits if variant == "cache" else None))
    medians = {v: {k: (round(statistics.median(r[k] for r in rs), 3)
                       if rs[0][k] is not None else None)
                   for k in rs[0]} for v, rs in runs.items()}
    for variant, figures in medians.items():
        print(f"{args.game} {variant:9s}: {figures['positions_per_s']:.1f} positions/s "
              f"({figures['simulations_per_s']:.0f} simulations/s), forward passes "
              f"{100 * figures['forward_share']:.1f}% of the time, mean batch "
              f"{figures['mean_forward_batch']}, cache hit rate {figures['cache_hit_rate']}")
    out = {
        "game": args.game,
        "algo": args.algo,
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
    if "default" in medians:
        out["ratio"] = {v: round(f["positions_per_s"] / out["positions_per_s"], 3)
                        for v, f in medians.items()}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
