"""Search throughput: the tree with a tiny numpy model, and pure MCTS on connect4.

Prints readable figures, then one JSON object as the last line. The references they are
compared with (LightZero's C++ tree, mctx on JAX CPU, OpenSpiel's MCTSBot) are in
docs/benchmarks.md#search.

The connect4 figures are with MCTS-Solver on (the default for known rules), then off.

Usage: python bench/mcts.py [--repeats 5] [--quick]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from engine import puct_search, search_states  # noqa: E402
from tests.engine.fixtures import LinearModel  # noqa: E402


def TinyLinearModel(batch_size, num_actions, capacity, dim=16, seed=0):
    """A learned-model stand-in: latent [D] per node, one matmul per step, numpy only."""
    return LinearModel(batch_size, num_actions, capacity, dim, seed, scale=0.3, discount=0.997,
                       dtype=np.float32)


def median_rate(fn, work, repeats):
    fn()  # warm-up (compilation)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return work / statistics.median(times)


def tree_rate(batch, sims, repeats):
    model = TinyLinearModel(batch, 7, sims + 1)
    rng = np.random.default_rng(0)
    return median_rate(lambda: puct_search(model, num_simulations=sims, rng=rng), batch * sims,
                       repeats)


def connect4_rate(num_games, sims, repeats, **search_kwargs):
    import games

    game = games.make("connect4")
    states = [game.new_initial_state() for _ in range(num_games)]
    rng = np.random.default_rng(0)
    return median_rate(lambda: search_states(game, states, num_simulations=sims, rng=rng,
                                             dirichlet_fraction=0.0, **search_kwargs),
                       num_games * sims, repeats)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="fewer simulations, for a smoke run")
    args = parser.parse_args()
    figures = {}
    for batch in (1, 16, 64, 256):
        figures[f"tree_b{batch}_sims_per_s"] = round(tree_rate(batch, 50, args.repeats))
        print(f"tree, tiny numpy model, 50 sims, 7 actions, B={batch:>3}: "
              f"{figures[f'tree_b{batch}_sims_per_s']:>9,} sims/s")
    sims = 200 if args.quick else 1000
    figures["c4_rollout_1game_sims_per_s"] = round(connect4_rate(1, sims, args.repeats))
    figures["c4_rollout_64games_sims_per_s"] = round(connect4_rate(64, sims // 5, args.repeats))
    print(f"connect4 pure MCTS (random rollouts), 1 game, {sims} sims: "
          f"{figures['c4_rollout_1game_sims_per_s']:>9,} sims/s")
    print(f"connect4 pure MCTS (random rollouts), 64 games at once, {sims // 5} sims each: "
          f"{figures['c4_rollout_64games_sims_per_s']:>9,} sims/s in total")
    # The same two with MCTS-Solver off (it is on by default with known rules), for its cost.
    figures["c4_rollout_1game_no_solver_sims_per_s"] = round(
        connect4_rate(1, sims, args.repeats, solver=False))
    figures["c4_rollout_64games_no_solver_sims_per_s"] = round(
        connect4_rate(64, sims // 5, args.repeats, solver=False))
    print(f"  the same, solver off: 1 game {figures['c4_rollout_1game_no_solver_sims_per_s']:,}"
          f" sims/s; 64 games {figures['c4_rollout_64games_no_solver_sims_per_s']:,} sims/s")
    print("targets: tree B=64 >= 300,000; connect4 1 game >= 15,000; 64 games >= 85,000")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
