"""How closely ``--minutes`` bounds a whole run, the final checkpoint and its arena included:
tic-tac-toe with a tiny net and an arena worth several seconds, for each budget, printing the
wall time against the budget. Target: within 10% of the budget on a quiet machine (the loop
stops early enough to fit the final arena, or skips it).

Usage: python bench/budget.py [--budgets 15 30] [--repeats 1]
The last line is one JSON object: wall seconds per budget, and whether each is within 10%.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from selfplay.config import load_config  # noqa: E402
from selfplay.training.trainer import train  # noqa: E402

# The test suite's tiny tic-tac-toe run with a long arena
# (tests/selfplay/test_budget_and_retention.py).
OVERRIDES = ["selfplay.num_parallel_games=8", "search.num_simulations=4",
             "learner.min_buffer_positions=50", "learner.batch_size=16", "learner.optimizer=adam",
             "network.blocks=1", "network.channels=8", "network.hidden=16", "run.log_every=1000",
             "run.checkpoint_every_steps=100000", "run.arena_games=40", "run.arena_simulations=16"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--budgets", type=float, nargs="+", default=[15.0, 30.0],
                        help="budgets in seconds")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = load_config("tictactoe", None, OVERRIDES)
    results = {}
    for budget in args.budgets:
        walls = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as run_dir:
                start = time.monotonic()
                summary = train("tictactoe", config, run_dir, minutes=budget / 60, progress=False)
                walls.append(time.monotonic() - start)
            print(f"budget {budget:.0f} s: wall {walls[-1]:.1f} s ({walls[-1] / budget:.2f}x), "
                  f"{summary.steps} steps, notes: {'; '.join(summary.notes) or 'none'}")
        within = all(0.9 * budget <= wall <= 1.1 * budget for wall in walls)
        results[str(budget)] = {"wall_seconds": walls, "within_10pct": within}
    print(json.dumps(results))


if __name__ == "__main__":
    main()
