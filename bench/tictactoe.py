"""Tic-tac-toe learning benchmark: time to perfect play of `zeroplay train tictactoe`.

Trains with the default config for --minutes (or reads an existing run), then rates every
checkpoint of the run with a small search budget (16 simulations, so the figure shows what the
network learned): the share of the 4520 reachable non-terminal positions where it picks a
minimax-optimal move, and its losses in 100 games against a perfect player with each colour.
The search budget is small because an untrained network with 100 simulations already finds an
optimal move almost everywhere (docs/benchmarks.md).

With ``--algo muzero`` the run is MuZero's and the rating searches inside its learned model (the
rules only mask the root).

Usage: python bench/tictactoe.py [--minutes 5] [--run-dir DIR] [--sims 16] [--skip-train]
       [--algo alphazero|muzero]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402
from selfplay.arena.players import load_player  # noqa: E402
from selfplay.commands.evaluate import perfect_play  # noqa: E402
from selfplay.checkpoint import list_checkpoints, load_checkpoint  # noqa: E402
from selfplay.config import load_config  # noqa: E402
from selfplay.training.trainer import train  # noqa: E402


def rate(game, path, sims, rng):
    checkpoint = load_checkpoint(path, expected_game="tictactoe")
    engine = load_player(str(path), game, sims, name="engine")  # either algorithm's
    result = perfect_play(game, engine, rng)  # `zeroplay eval tictactoe`'s measure
    return {"step": checkpoint.step,
            "minutes": round(checkpoint.extra.get("elapsed_seconds", float("nan")) / 60, 2),
            "optimal_share": round(result.optimal_share, 4), "positions": result.positions,
            "losses_vs_perfect_200_games": result.losses, "draws": result.draws}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--run-dir", default=None)
    parser.add_argument("--sims", type=int, default=16)
    parser.add_argument("--skip-train", action="store_true", help="rate an existing --run-dir")
    parser.add_argument("--algo", default="alphazero", choices=("alphazero", "muzero"))
    parser.add_argument("--set", action="append", default=[], help="config overrides")
    args = parser.parse_args()
    run_dir = Path(args.run_dir or tempfile.mkdtemp(prefix="zeroplay-ttt-"))
    torch.set_num_threads(1)  # what the CLI sets for `zeroplay train`
    if not args.skip_train:
        # Every checkpoint is rated, so the run keeps them all (retention off).
        config = load_config("tictactoe", None, ["run.keep_checkpoints=0", *args.set],
                             algorithm=args.algo)
        summary = train("tictactoe", config, run_dir, minutes=args.minutes, progress=False)
        print(summary.line())
    game = games.make("tictactoe")
    rng = np.random.default_rng(0)
    rows = []
    perfect_at = None
    for _, path in list_checkpoints(run_dir):
        row = rate(game, path, args.sims, rng)
        rows.append(row)
        print(f"step {row['step']:>6} at {row['minutes']:>5} min: optimal move in "
              f"{100 * row['optimal_share']:.2f}% of {row['positions']} positions, "
              f"{row['losses_vs_perfect_200_games']} losses / {row['draws']} draws in 200 games "
              f"vs perfect play ({args.sims} sims)", flush=True)
        if (perfect_at is None and row["optimal_share"] >= 0.99
                and row["losses_vs_perfect_200_games"] == 0):
            perfect_at = row["minutes"]
    # The two algorithms' targets differ: AlphaZero's is the time to perfect play, MuZero's
    # (issue 38) the final checkpoint of a 10-minute run at 99% and no loss.
    target = ("target: the final checkpoint at >= 99% and no loss" if args.algo == "muzero"
              else "target <= 5 min")
    print(f"time to perfect play (>= 99% optimal, no loss in 100 games per colour): "
          f"{perfect_at if perfect_at is not None else 'not reached'} min; {target}")
    if rows:
        final = rows[-1]
        print(f"final checkpoint (step {final['step']}): {100 * final['optimal_share']:.2f}% "
              f"optimal, {final['losses_vs_perfect_200_games']} losses in 200 games")
    print(json.dumps({"perfect_play_minutes": perfect_at, "checkpoints": rows}))


if __name__ == "__main__":
    main()
