"""Leaf batching in one tree: simulations/s of a search of one connect4 position with a 5x64
checkpoint (the connect4 default's shape, untrained: a forward pass costs the same whatever the
weights) at --sims simulations, for each leaves_per_step L, side by side in one run (the values
of L interleaved within each repeat; medians). Also pure MCTS with random rollouts.

It searches through ``selfplay.arena.players.make_searcher``, as ``zeroplay analyze`` does, with the
default inference backend and cache; each search starts from a fresh tree.

Usage: python bench/leaves.py [--sims 800] [--repeats 5] [--leaves 1 2 4 8 16 32]
The last line is one JSON object: simulations/s per L, with a network and with rollouts.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402
from bench.threads import make_checkpoint  # noqa: E402
from selfplay.arena.players import make_searcher  # noqa: E402

POSITION = [3, 4, 3]  # the position bench/threads.py analyses


def sims_per_second(searcher, state, sims: int) -> float:
    cache = getattr(searcher, "evaluator", None)
    if hasattr(cache, "clear"):
        cache.clear()  # as analyze meets a position: only its own tree's transpositions hit
    start = time.perf_counter()
    searcher.search([state], np.random.default_rng(0))
    return sims / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sims", type=int, default=800)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--leaves", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32])
    args = parser.parse_args()
    torch.set_num_threads(1)
    game = games.make("connect4")
    state = game.state_from_actions(POSITION)
    checkpoint = make_checkpoint(Path(tempfile.mkdtemp(prefix="zeroplay-leaves-")) / "c4.pt")
    results = {}
    for kind, path in (("network", str(checkpoint)), ("rollouts", None)):
        searchers = {leaves: make_searcher(game, args.sims, checkpoint=path,
                                           leaves_per_step=leaves) for leaves in args.leaves}
        for searcher in searchers.values():
            sims_per_second(searcher, state, args.sims)  # warm-up: numba, first calls
        samples = {leaves: [] for leaves in args.leaves}
        for _ in range(args.repeats):
            for leaves, searcher in searchers.items():
                samples[leaves].append(sims_per_second(searcher, state, args.sims))
        medians = {leaves: statistics.median(s) for leaves, s in samples.items()}
        base = medians[args.leaves[0]]
        for leaves, rate in medians.items():
            print(f"{kind:8s} L={leaves:3d}: {rate:9.0f} simulations/s "
                  f"({rate / base:.2f}x L={args.leaves[0]})", flush=True)
        results[kind] = {str(leaves): round(rate, 1) for leaves, rate in medians.items()}
    print(json.dumps({"game": "connect4", "position": POSITION, "sims": args.sims,
                      "repeats": args.repeats, "simulations_per_s": results}))


if __name__ == "__main__":
    main()
