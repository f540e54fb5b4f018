"""The `zeroplay` command line. Parses arguments, seeds randomness (the one place that does),
and turns user mistakes into one-line errors with exit code 2."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

EXIT_USAGE = 2


def _cmd_games(args) -> int:
    import games

    print(f"{'game':<30} {'actions':>7} {'players':>7}")
    for name in games.available():
        try:
            game = games.make(name)
        except (ValueError, ImportError) as error:  # an adapter whose package is missing
            print(f"{name:<30} {'-':>7} {'-':>7}  ({error})")
            continue
        print(f"{name:<30} {game.num_actions:>7} {game.num_players:>7}")
    return 0


def _cmd_analyze(args) -> int:
    import games
    from selfplay.analyze import analyze_lines
    from selfplay.agents import make_evaluator

    game = games.make(args.game)
    rng = np.random.default_rng(args.seed)
    evaluator = make_evaluator(game, checkpoint=args.checkpoint, mix=args.mix)
    if args.positions:
        try:
            with open(args.positions, encoding="utf-8") as f:
                lines = f.read().splitlines()
        except OSError as error:
            raise ValueError(f"cannot read positions file {args.positions!r}: "
                             f"{error.strerror}") from None
    else:
        lines = sys.stdin.read().splitlines()
    failed = False
    for result in analyze_lines(game, lines, evaluator, num_simulations=args.sims, rng=rng):
        failed |= "error" in result
        print(json.dumps(result), flush=True)
    return EXIT_USAGE if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="zeroplay", description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = verbs.add_parser("games", help="list the games with their numbers of actions and players")
    p.set_defaults(run=_cmd_games)

    p = verbs.add_parser("analyze", aliases=["analyse"],
                         help="search positions (one move list per line) and print JSON")
    p.add_argument("game")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--rollouts", action="store_true",
                        help="pure MCTS with random rollouts (the default)")
    source.add_argument("--checkpoint", metavar="PATH", help="a trained network's checkpoint")
    p.add_argument("--sims", type=_positive_int, default=800, help="simulations per position")
    p.add_argument("--mix", type=float, default=None, metavar="LAMBDA",
                   help="rollout mixing with --checkpoint: V = (1 - LAMBDA) v + LAMBDA z")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--positions", metavar="FILE", help="positions file (default: standard input)")
    p.set_defaults(run=_cmd_analyze)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except ValueError as error:  # user mistakes: one line, no traceback, exit 2
        print(f"zeroplay {args.verb}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
