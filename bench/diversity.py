"""Self-play diversity: how many of the positions a trained net's self-play games reach are
distinct, by ply, for a few configs (``--set`` overrides, e.g. ``search.gumbel_scale``).

A replay buffer of repeated games holds few distinct positions (docs/tuning.md#gumbel-scale
compares connect4's with AlphaZero.jl's), and a net
that only ever sees its own main lines evaluates the rest poorly. This plays ``--games`` games
per variant with the game's config and a checkpoint's weights, and prints per variant the
distinct share of all positions and of those at a few plies, the mean game length, and the
positions per second. The last line is one JSON object with every figure.

Usage: python bench/diversity.py --checkpoint CKPT [--game connect4] [--games 512]
       [--variant NAME=KEY=V,KEY=V ...]   (default: gumbel_scale 1, 2 and 4)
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
from selfplay.sources.actor import Actor  # noqa: E402
from selfplay.checkpoint import load_checkpoint  # noqa: E402
from selfplay.config import load_config  # noqa: E402
from selfplay.model_io import network_from_checkpoint  # noqa: E402

DEFAULT_VARIANTS = ["scale1=search.gumbel_scale=1", "scale2=search.gumbel_scale=2",
                    "scale4=search.gumbel_scale=4"]
PLIES = (4, 8, 12, 16, 20, 30)


def _variant(text: str) -> tuple[str, list[str]]:
    name, _, overrides = text.partition("=")
    return name, [o for o in overrides.split(",") if o]


def measure(game, net, config, games_wanted: int, seed: int) -> dict:
    actor = Actor(game, net, config.search, config.selfplay, np.random.default_rng(seed))
    finished = []
    start = time.perf_counter()
    while len(finished) < games_wanted:
        finished += actor.play_move()
    seconds = time.perf_counter() - start
    finished = finished[:games_wanted]
    keys, plies = [], []
    for trajectory in finished:
        for t, observation in enumerate(trajectory.observations):
            keys.append((observation.tobytes(), int(trajectory.players[t])))
            plies.append(t)
    plies = np.array(plies)
    by_ply = {}
    for ply in PLIES:
        at = [k for k, p in zip(keys, plies) if p == ply]
        if at:
            by_ply[ply] = round(len(set(at)) / len(at), 3)
    return {"games": len(finished), "positions": len(keys),
            "distinct_share": round(len(set(keys)) / len(keys), 3),
            "distinct_share_by_ply": by_ply,
            "mean_length": round(len(keys) / len(finished), 1),
            "positions_per_s": round(actor.positions_played / seconds, 1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--game", default="connect4")
    parser.add_argument("--games", type=int, default=512)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", nargs="*", default=DEFAULT_VARIANTS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    game = games.make(args.game)
    net = network_from_checkpoint(load_checkpoint(args.checkpoint))
    results = {}
    for text in args.variant:
        name, overrides = _variant(text)
        config = load_config(args.game, None, overrides)
        results[name] = measure(game, net, config, args.games, args.seed)
        r = results[name]
        print(f"{name:>10}: distinct {r['distinct_share']:.3f} of {r['positions']} positions, "
              f"by ply {r['distinct_share_by_ply']}, mean length {r['mean_length']}, "
              f"{r['positions_per_s']} positions/s", flush=True)
    print(json.dumps({"checkpoint": args.checkpoint, "game": args.game, "games": args.games,
                      "variants": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
