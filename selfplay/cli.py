"""The `zeroplay` command line: builds the parser, seeds randomness (the one place that does),
and turns user mistakes into one-line errors with exit code 2 (a run folder's failed write is one
line too, with exit code 1). What each verb does is in selfplay/verbs.py."""

from __future__ import annotations

import argparse
import faulthandler
import os
import re
import signal
import sys

from selfplay import verbs
from selfplay._io import RunWriteError
from selfplay.algorithms import PLAYER_SEARCHES
from selfplay.training.stall import SelfPlayStalled
from selfplay.verbs import EXIT_RUNTIME, EXIT_USAGE, LOCAL_RAY
from selfplay.verbs import ray_overrides as _ray_overrides  # noqa: F401 (a tested name)

# Each verb's handler under the name build_parser looks up when it runs, so that a caller (a
# test) can stand in for one.
_cmd_games, _cmd_analyze, _cmd_train = verbs.run_games, verbs.run_analyze, verbs.run_train
_cmd_arena, _cmd_play, _cmd_eval = verbs.run_arena, verbs.run_play, verbs.run_eval
_cmd_serve = verbs.run_serve

DEFAULT_THREADS = 1  # intra-op threads: one is fastest for the small nets zeroplay ships (docs/benchmarks.md#threads)

DESCRIPTION = ("zeroplay learns games by self-play, AlphaZero-style with a game's rules or "
               "MuZero-style inside a learned model, and plays, rates and analyses the "
               "checkpoints it trains. Board games (connect4, gomoku, othello, tictactoe, "
               "PettingZoo classics) and single-player Gymnasium, MinAtar and Atari games.")
EPILOG = "Run `zeroplay VERB --help` for what a verb does and its options."


def configure_threads(threads: int) -> None:
    """The one place that sets torch's intra-op thread count, for every verb.

    Small nets spend each operator waiting for threads the OS has not scheduled when another
    process keeps a core busy, so the default is one thread. The environment variables reach
    torch when it is imported later (light verbs never import it) and child processes; an
    already imported torch is set directly.
    """
    for variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[variable] = str(threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def _search_argument(p, what: str = "the checkpoint's search") -> None:
    p.add_argument("--search", choices=PLAYER_SEARCHES, default="puct",
                   help=f"{what}: puct, the most visited move (default); gumbel, Gumbel "
                        "MuZero's search with the checkpoint's own Gumbel settings and no "
                        "draws, as a run with search.gumbel trained "
                        "(docs/muzero.md#the-evaluations-search)")


def _inference_arguments(p) -> None:
    """--device and --leaves-per-step, for the verbs that search with a checkpoint."""
    p.add_argument("--device", default="cpu", metavar="DEVICE",
                   help="cpu (default), cuda or cuda:N: where checkpoints' networks (and a "
                        "learned model's search latents) run")
    p.add_argument("--leaves-per-step", type=_positive_int, default=None,
                   metavar="L", help="leaves collected per tree (with virtual loss) before one "
                   f"batched evaluation (default: simulations / {verbs.SIMULATIONS_PER_LEAF}, "
                   f"at least 1 and at most {verbs.DEFAULT_LEAVES_PER_STEP}, each arena player's own; serve: "
                   f"{verbs.DEFAULT_LEAVES_PER_STEP}; 1 = one per simulation); PUCT searches only")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="zeroplay", description=DESCRIPTION, epilog=EPILOG)
    subparsers = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    common = argparse.ArgumentParser(add_help=False)  # options every verb takes
    common.add_argument("--threads", type=_positive_int, default=DEFAULT_THREADS, metavar="N",
                        help=f"torch intra-op threads (default {DEFAULT_THREADS}: fastest for "
                             f"small nets, and unharmed by a busy second core)")

    def verb(name, summary: str, more: str, **kwargs) -> argparse.ArgumentParser:
        """A verb's parser: ``summary`` in `zeroplay --help`'s list, ``summary`` and ``more``
        atop its own help."""
        description = f"{summary[0].upper()}{summary[1:]}. {more}"
        return subparsers.add_parser(name, parents=[common], help=summary,
                                     description=description, **kwargs)

    p = verb("games", "list the games zeroplay can play, with their numbers of actions and "
                      "players",
             "Then the families of single-player games named by pattern (gym:<id>, "
             "minatar:<game>, atari:<Game>), with the extra each needs and whether it is "
             "installed.")
    p.set_defaults(run=_cmd_games)

    p = verb("analyze", "search positions (one move list per line) and print JSON",
             "Each line of standard input or --positions is a game's moves as action ids; "
             "its answer is one JSON object with the visits, policy, value and best move.",
             aliases=["analyse"])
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
    _inference_arguments(p)
    p.set_defaults(run=_cmd_analyze)

    p = verb("train", "learn a game by self-play (AlphaZero with its rules, or MuZero)",
             "Writes checkpoints, the replay buffer and logs to --run-dir, for a wall-time "
             "budget or a number of steps; --resume goes on from the last checkpoint.")
    p.add_argument("game")
    p.add_argument("--algo", choices=("alphazero", "muzero"), default=None,
                   help="alphazero: search with the game's rules (the default); muzero: search "
                        "inside a learned model (selfplay/configs/muzero/ defaults)")
    p.add_argument("--config", metavar="FILE", help="JSON or TOML config file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set search.num_simulations=64")
    p.add_argument("--run-dir", default=None, metavar="DIR",
                   help="checkpoints, buffer and logs (default runs/GAME, : and / as _)")
    p.add_argument("--device", default=None, metavar="DEVICE",
                   help="cpu (default), cuda or cuda:N: networks, search latents and training "
                        "batches (the same as --set run.device=DEVICE)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=None, help="wall-time budget (default 5)")
    budget.add_argument("--steps", type=_positive_int, default=None, help="training steps")
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-lock", action="store_true",
                   help="take no writer lock on --run-dir (for filesystems without working "
                        "locks: then make sure no other train writes the folder)")
    p.add_argument("--ray", nargs="?", const=LOCAL_RAY, default=None, metavar="auto|ADDRESS",
                   help="self-play on Ray actors (pip install 'zeroplay[ray]'): alone, a local "
                        "cluster sized to this machine; auto or HOST:PORT joins a running one")
    p.add_argument("--actors", type=_positive_int, default=None, metavar="N",
                   help="Ray self-play actors (default 1; with --ray)")
    p.add_argument("--actor-cpus", type=float, default=None, metavar="C",
                   help="CPUs (and torch threads) per actor (default 1; with --ray)")
    p.add_argument("--learner-gpus", type=float, default=None, metavar="G",
                   help="GPUs of the learner, on the head (default 0; more puts it on cuda)")
    p.set_defaults(run=_cmd_train)

    p = verb("arena", "play players against each other and fit Elo ratings",
             "Every pair plays --games games, colours swapped after shared random openings; "
             "the first player is the Elo anchor at 0.")
    p.add_argument("players", nargs="+", metavar="SPEC",
                   help="random | minimax | mcts:SIMS | CHECKPOINT[:SIMS]")
    p.add_argument("--game", required=True)
    p.add_argument("--games", type=_positive_int, default=20, help="games per pair")
    p.add_argument("--sims", type=_positive_int, default=100,
                   help="simulations for checkpoints without :SIMS")
    p.add_argument("--opening-plies", type=int, default=2,
                   help="random opening moves shared by each colour-swapped pair of games")
    _search_argument(p, "the checkpoints' search")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="one JSON object for programs")
    _inference_arguments(p)
    p.set_defaults(run=_cmd_arena)

    p = verb("play", "play against a checkpoint in the terminal",
             "You type action ids; quit, exit or end of input stops the game.")
    p.add_argument("game")
    p.add_argument("--checkpoint", required=True, metavar="PATH")
    p.add_argument("--sims", type=_positive_int, default=200)
    p.add_argument("--first", action="store_true", help="you move first")
    _search_argument(p)
    p.add_argument("--seed", type=int, default=0)
    _inference_arguments(p)
    p.set_defaults(run=_cmd_play)

    p = verb("eval", "mistake rates on solver-labelled positions (connect4), play against "
                     "exact minimax (tictactoe), or the mean episode return (single-player "
                     "games)",
             "--benchmark pons scores connect4 on the six Pons sets that ship with zeroplay; "
             "a move is a mistake when another legal move has a better win/draw/loss outcome. "
             "tictactoe: the share of its 4,520 reachable positions where the move keeps the "
             "minimax value, and 200 games against a perfect player.")
    p.add_argument("game")
    p.add_argument("--checkpoint", required=True, metavar="PATH")
    p.add_argument("--benchmark", nargs="+", metavar="NAME|FILE",
                   help="connect4: pons (the six Pons sets), one set by name (e.g. "
                        "pons_L1_R3_begin_hard), or a file of labelled positions")
    p.add_argument("--limit", type=_positive_int, default=None, metavar="N",
                   help="connect4: the first N positions of each set or file (default all)")
    p.add_argument("--episodes", type=_positive_int, metavar="N",
                   help="single-player games: episodes to play (seeded by --seed)")
    p.add_argument("--sims", type=_positive_int, default=None,
                   help="simulations per move (default 600 for connect4, 16 for tictactoe, "
                        "50 for episodes)")
    _search_argument(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    _inference_arguments(p)
    p.set_defaults(run=_cmd_eval)

    p = verb("serve", "a local web page: play the engine, watch its analysis, replay a run's "
                      "games, follow its training",
             "Serves the given run directories and checkpoints at http://HOST:PORT until "
             "interrupted.")
    p.add_argument("--run-dir", dest="run_dir_list", action="append", default=[],
                   metavar="DIR", help="a run directory to serve (repeatable): its metrics, "
                   "kept games and checkpoints")
    p.add_argument("--checkpoint", action="append", default=[], metavar="PATH",
                   help="a checkpoint to play and analyse with (repeatable)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=_port, default=8000, help="port (default 8000; 0 = any free)")
    p.add_argument("--max-sims", type=_positive_int, default=100_000, metavar="N",
                   help="the most simulations one search may run (default 100000; fewer where "
                        "a game's tree would not fit in ~350 MB)")
    _inference_arguments(p)
    p.set_defaults(run=_cmd_serve)
    return parser


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {text!r}")
    return value


def _dump_stacks_on_sigusr1() -> None:
    """``kill -USR1 PID`` prints every thread's stack to stderr, for a run that seems stuck
    (the process goes on). Not where stderr has no file descriptor (an embedding host's)."""
    if not hasattr(signal, "SIGUSR1"):
        return
    try:
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    except (AttributeError, OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _dump_stacks_on_sigusr1()
    if getattr(args, "run_dir", "unset") is None:
        args.run_dir = "runs/" + re.sub(r"[:/]", "_", args.game)  # runs/gym_CartPole-v1
    configure_threads(args.threads)
    try:
        if getattr(args, "device", None) not in (None, "cpu"):
            from selfplay.model_io import torch_device

            torch_device(args.device)  # a missing device is refused before any work
        return args.run(args)
    except ValueError as error:  # user mistakes: one line, no traceback, exit 2
        print(f"zeroplay {args.verb}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    # Run-time failures (a full disk, self-play that records nothing): one line, exit 1.
    except (RunWriteError, SelfPlayStalled) as error:
        print(f"zeroplay {args.verb}: error: {error}", file=sys.stderr)
        return EXIT_RUNTIME
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that flushing at exit raises nothing more
        return 1


if __name__ == "__main__":
    sys.exit(main())
