"""Single-player learning benchmark: `zeroplay train GAME --algo muzero --minutes M`, then the
final checkpoint's mean return over --episodes evaluation episodes, and the curve of self-play
return against environment frames (from the run's metrics.jsonl), printed and optionally
plotted.

``--every-checkpoint`` (the run keeps all its checkpoints) scores each checkpoint the same way
and gives the run's stability against ``--bar`` (CartPole: 475): of the checkpoints after the
first that reaches the bar, the share that stay at or above it (a run whose last checkpoint is
as good as its best scores 1.0).

``--search puct gumbel`` scores the final checkpoint with each player search in turn (the
first is the JSON's ``mean_return`` and what ``--every-checkpoint`` uses; all under
``by_search``): PUCT's most visited move, or Gumbel's search with the run's Gumbel settings and
no draws (``zeroplay eval --search``).

Usage: python bench/single_player.py gym:CartPole-v1 [--minutes 15] [--algo muzero]
       [--episodes 20] [--sims 16] [--search puct [gumbel]] [--run-dir DIR]
       [--skip-train | --resume] [--plot curve.png] [--every-checkpoint] [--bar 475]
       [--set section.key=value ...] [--game-option KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402
from selfplay.algorithms import PLAYER_SEARCHES  # noqa: E402
from selfplay.arena.players import load_player  # noqa: E402
from selfplay.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint  # noqa: E402
from selfplay.config import json_or_text, load_config  # noqa: E402
from selfplay.commands.evaluate import episode_returns  # noqa: E402
from selfplay.training.trainer import resumed_config, train  # noqa: E402


def curve(run_dir: Path) -> list[dict]:
    rows = []
    with open(run_dir / "metrics.jsonl", encoding="utf-8") as f:
        for line in f:
            record = json.loads(line)
            if "selfplay/episode_return" in record:
                rows.append({"step": record["step"], "frames": record["selfplay/frames"],
                             "minutes": round(record.get("run/minutes", float("nan")), 2),
                             "return": record["selfplay/episode_return"]})
    return rows


def stability(scores: list[tuple[int, float]], bar: float) -> dict:
    """Of (step, mean return) by increasing step: the first step at or above ``bar``, and of the
    checkpoints after it, how many there are and the share at or above ``bar`` (None where no
    checkpoint reached it or none came after)."""
    first = next((i for i, (_, mean) in enumerate(scores) if mean >= bar), None)
    later = [] if first is None else [mean for _, mean in scores[first + 1:]]
    return {"bar": bar, "first_step_at_bar": None if first is None else scores[first][0],
            "checkpoints_after": len(later),
            "share_at_bar_after": (sum(m >= bar for m in later) / len(later)) if later else None}


def return_figures(returns) -> dict:
    """The JSON's figures of one evaluation: mean, standard deviation and every return (None,
    None and [] where nothing was played)."""
    if returns is None:
        return {"mean_return": None, "std_return": None, "returns": []}
    return {"mean_return": float(returns.mean()), "std_return": float(returns.std()),
            "returns": returns.tolist()}


def game_option_values(pairs: list[str]) -> dict:
    """``["discount=0.99", ...]`` -> ``{"discount": 0.99}``: each value read as a config
    override's is (JSON where it parses, else the text)."""
    options = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--game-option expects KEY=VALUE, got {pair!r}")
        options[key] = json_or_text(text)
    return options


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("game")
    parser.add_argument("--minutes", type=float, default=15.0)
    parser.add_argument("--algo", default="muzero", choices=("alphazero", "muzero"))
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--sims", type=int, default=16)
    parser.add_argument("--search", nargs="+", choices=PLAYER_SEARCHES, default=["puct"],
                        help="the players' searches, each scoring the final checkpoint")
    parser.add_argument("--run-dir", default=None)
    parser.add_argument("--skip-train", action="store_true", help="evaluate an existing --run-dir")
    parser.add_argument("--resume", action="store_true",
                        help="train --run-dir's run --minutes more (its own config, --set on top)")
    parser.add_argument("--plot", default=None, help="PNG of self-play return against frames")
    parser.add_argument("--every-checkpoint", action="store_true",
                        help="score every checkpoint and report the run's stability")
    parser.add_argument("--bar", type=float, default=475.0,
                        help="the return a checkpoint must hold (--every-checkpoint)")
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--game-option", action="append", default=[], metavar="KEY=VALUE",
                        help="an option games.make takes (e.g. discount=0.99), for training and "
                             "the evaluation alike; --resume and --skip-train take the run's own")
    args = parser.parse_args()
    try:
        game_options = game_option_values(args.game_option)
    except ValueError as error:
        parser.error(str(error))
    if args.episodes < 0:
        parser.error(f"--episodes expects a count >= 0 (0: the curve alone), got {args.episodes}")
    torch.set_num_threads(1)  # what the CLI sets
    run_dir = Path(args.run_dir or tempfile.mkdtemp(prefix="zeroplay-1p-"))
    existing = latest_checkpoint(run_dir) if args.resume or args.skip_train else None
    if existing is not None and not args.game_option:
        # An existing run goes on and is scored with the game built as the run built it.
        game_options = load_checkpoint(existing).game_options
    if not args.skip_train:
        keep = ["run.keep_checkpoints=0"] if args.every_checkpoint else []  # all of them
        if args.resume:
            config = resumed_config(run_dir, [*keep, *args.set], args.algo)
        else:
            config = load_config(args.game, None, [*keep, *args.set], algorithm=args.algo)
        print(train(args.game, config, run_dir, minutes=args.minutes, resume=args.resume,
                    progress=False, game_options=game_options).line())
    game = games.make(args.game, **game_options)
    checkpoint = latest_checkpoint(run_dir)
    # --episodes 0: the curve (and --plot) alone, no evaluation and no mean of nothing.
    by_search = {search: episode_returns(game, load_player(str(checkpoint), game, args.sims,
                                                           name="final", search=search),
                                         args.episodes, seed=0)
                 for search in dict.fromkeys(args.search)} if args.episodes > 0 else {}
    returns = by_search.get(args.search[0])
    rows = curve(run_dir)
    for row in rows[:: max(len(rows) // 15, 1)]:
        print(f"step {row['step']:>7}  {row['minutes']:>6} min  {row['frames']:>9} frames  "
              f"self-play return {row['return']:.1f}")
    for search, each in by_search.items():
        print(f"{args.game} ({args.algo}), {checkpoint.name}: mean return {each.mean():.1f} "
              f"+- {each.std():.1f} over {args.episodes} episodes ({args.sims} simulations "
              f"per move, {search} search)")
    if args.plot and rows:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        figure, axis = plt.subplots(figsize=(6, 3.5))
        axis.plot([r["frames"] for r in rows], [r["return"] for r in rows])
        axis.set_xlabel("environment frames (agent steps)")
        axis.set_ylabel("self-play return (last 100 episodes)")
        axis.set_title(f"{args.game}, {args.algo}")
        figure.tight_layout()
        figure.savefig(args.plot, dpi=100)
        print(f"plot: {args.plot}")
    report = {"game": args.game, "algo": args.algo, "checkpoint": checkpoint.name,
              **return_figures(returns), "search": args.search[0],
              "by_search": {search: return_figures(each) for search, each in by_search.items()},
              "curve": rows}
    if args.every_checkpoint and args.episodes > 0:
        scores = []
        for step, path in list_checkpoints(run_dir)[1:]:  # the first is the untrained net
            each = load_player(str(path), game, args.sims, name=path.name,
                               search=args.search[0])
            mean = float(episode_returns(game, each, args.episodes, seed=0).mean())
            scores.append((step, mean))
            print(f"checkpoint step {step:>7}: mean return {mean:.1f}", flush=True)
        report["checkpoints"] = scores
        report["stability"] = stability(scores, args.bar)
        print(f"stability: {report['stability']}")
    print(json.dumps(report))


if __name__ == "__main__":
    main()
