"""The `zeroplay` command line. Parses arguments, seeds randomness (the one place that does),
and turns user mistakes into one-line errors with exit code 2."""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import re
import signal
import sys

import numpy as np

EXIT_USAGE = 2
DEFAULT_THREADS = 1  # intra-op threads: one is fastest for the small nets zeroplay ships (DESIGN.md)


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


def _cmd_games(args) -> int:
    import games

    print(f"{'game':<30} {'actions':>7} {'players':>7}")
    for name in games.available():
        try:
            game = games.make(name)
        # Whatever stops one env (a missing package, a PettingZoo release without that
        # version) is one line, and the listing goes on.
        except Exception as error:  # noqa: BLE001
            reason = str(error).strip().splitlines()[0] if str(error).strip() else ""
            print(f"{name:<30} {'-':>7} {'-':>7}  ({type(error).__name__}: {reason})")
            continue
        print(f"{name:<30} {game.num_actions:>7} {game.num_players:>7}")
    return 0


def _cmd_analyze(args) -> int:
    import games
    from selfplay.commands.analyze import analyze_lines, read_line_batches, split_lines
    from selfplay.arena.players import make_searcher

    game = games.make(args.game)
    rng = np.random.default_rng(args.seed)
    searcher = make_searcher(game, args.sims, checkpoint=args.checkpoint, mix=args.mix,
                             device=args.device, leaves_per_step=args.leaves_per_step)
    if args.positions:
        try:
            with open(args.positions, encoding="utf-8") as f:
                batches = iter([split_lines(f.read())])
        except OSError as error:
            raise ValueError(f"cannot read positions file {args.positions!r}: "
                             f"{error.strerror}") from None
    else:
        # Each line is answered as soon as it is searched, so that a program can talk to
        # analyze line by line; lines that arrive together are searched together.
        batches = read_line_batches(sys.stdin.fileno())
    failed = False
    number = 1
    for lines in batches:
        for result in analyze_lines(game, lines, searcher, rng=rng, first_number=number):
            failed |= "error" in result
            print(json.dumps(result), flush=True)
        number += len(lines)
    return EXIT_USAGE if failed else 0


_LOCAL_RAY = "local"  # what a bare --ray stands for: start a local cluster


def _cmd_train(args) -> int:
    from selfplay.checkpoint import latest_checkpoint, load_checkpoint
    from selfplay.config import apply_overrides, config_from_dict, load_config
    from selfplay.training.trainer import train

    if args.resume:
        last = latest_checkpoint(args.run_dir)
        if last is None:
            raise ValueError(f"--resume: no checkpoint in {args.run_dir!r}")
        if args.config:
            raise ValueError("--resume continues with the run's own config; pass changes with "
                             "--set, not --config")
        config = apply_overrides(config_from_dict(load_checkpoint(last).config), args.set)
        if args.algo is not None and args.algo != config.run.algorithm:
            raise ValueError(f"--resume continues the run's algorithm ({config.run.algorithm}); "
                             f"got --algo {args.algo}")
    else:
        config = load_config(args.game, args.config, args.set, algorithm=args.algo or "alphazero")
    config = apply_overrides(config, _ray_overrides(args))
    if args.device is not None:
        config = apply_overrides(config, [f"run.device={args.device}"])
    summary = train(args.game, config, args.run_dir, minutes=args.minutes, steps=args.steps,
                    resume=args.resume, progress=not args.no_progress)
    print(summary.line())
    return 0


def _ray_overrides(args) -> list[str]:
    """``--ray [auto|ADDRESS] --actors N --actor-cpus C --learner-gpus G`` as the config keys
    they stand for (``run.backend=ray`` and the ``ray`` section)."""
    given = {flag: value for flag, value in (("--actors", args.actors),
                                             ("--actor-cpus", args.actor_cpus),
                                             ("--learner-gpus", args.learner_gpus))
             if value is not None}
    if args.ray is None:
        if given:
            raise ValueError(f"{', '.join(given)} set(s) the Ray backend's actors; add --ray "
                             "(a local cluster) or --ray auto|HOST:PORT (a running one)")
        return []
    address = "null" if args.ray == _LOCAL_RAY else json.dumps(args.ray)
    overrides = ["run.backend=ray", f"ray.address={address}"]
    overrides += [f"ray.{flag[2:].replace('-', '_')}={value}" for flag, value in given.items()]
    if (args.learner_gpus or 0) > 0 and args.device is None:
        overrides.append("run.device=cuda")
    return overrides


def _cmd_arena(args) -> int:
    import games
    from selfplay.arena.matches import parse_player, round_robin

    if len(args.players) < 2:
        raise ValueError(f"arena needs at least two players, got {len(args.players)}")
    if len(set(args.players)) != len(args.players):
        raise ValueError("arena players must be distinct specs")
    game = games.make(args.game)
    players = [parse_player(spec, game, default_simulations=args.sims, device=args.device,
                            leaves_per_step=args.leaves_per_step) for spec in args.players]
    rng = np.random.default_rng(args.seed)
    results, elo = round_robin(game, players, args.games, rng, opening_plies=args.opening_plies)
    if args.json:
        print(json.dumps({
            "pairs": [{"first": r.first, "second": r.second, "wins": r.wins, "draws": r.draws,
                       "losses": r.losses, "score": r.score} for r in results],
            "elo": {str(n): {"rating": float(elo.ratings[i]), "lower": float(elo.lower[i]),
                             "upper": float(elo.upper[i])} for i, n in enumerate(elo.names)},
        }))
    else:
        for r in results:
            print(f"{r.first} vs {r.second}: {r.wins} wins, {r.draws} draws, {r.losses} losses "
                  f"(score {r.score:.3f})")
        print(elo.format_table())
    return 0


def _cmd_play(args) -> int:
    import games
    from selfplay.commands.play import play_interactive

    game = games.make(args.game)
    rng = np.random.default_rng(args.seed)
    return play_interactive(game, args.checkpoint, num_simulations=args.sims,
                            human_first=args.first, rng=rng, device=args.device,
                            leaves_per_step=args.leaves_per_step)


def _cmd_eval(args) -> int:
    import games
    from selfplay.arena.players import load_player

    game = games.make(args.game)
    if game.num_players == 1:
        return _eval_episodes(game, args)
    if game.name != "connect4":
        raise ValueError(f"eval has labelled benchmarks for connect4 only and episode returns "
                         f"for single-player games, got {game.name!r}")
    if not args.benchmark:
        raise ValueError("eval connect4 needs --benchmark FILE ... (e.g. "
                         "../shared/data/connect4/pons_*.jsonl)")
    from selfplay.commands.evaluate import mistake_rate, read_benchmark

    benchmarks = [(path, read_benchmark(path)) for path in args.benchmark]
    player = load_player(args.checkpoint, game, args.sims or 600, name=args.checkpoint,
                         device=args.device, leaves_per_step=args.leaves_per_step)
    rng = np.random.default_rng(args.seed)
    rows = []
    for path, positions in benchmarks:
        mistakes, total = mistake_rate(game, positions, lambda s: player.choose(s, rng))
        rows.append({"file": path, "positions": total, "mistakes": mistakes,
                     "mistake_rate": mistakes / total if total else 0.0})
        if not args.json:
            print(f"{path}: {mistakes}/{total} mistakes ({100 * mistakes / max(total, 1):.1f}%)",
                  flush=True)
    if args.json:
        print(json.dumps(rows))
    return 0


def _eval_episodes(game, args) -> int:
    from selfplay.arena.players import load_player
    from selfplay.commands.evaluate import episode_returns

    if args.benchmark:
        raise ValueError(f"--benchmark is for connect4; {game.name} is evaluated by the return "
                         f"of --episodes N")
    if not args.episodes:
        raise ValueError(f"eval {game.name} needs --episodes N (the return of N episodes)")
    sims = args.sims or 50
    player = load_player(args.checkpoint, game, sims, name=args.checkpoint, device=args.device,
                         leaves_per_step=args.leaves_per_step)
    returns = episode_returns(game, player, args.episodes, seed=args.seed)
    mean, std = float(np.mean(returns)), float(np.std(returns))
    if args.json:
        print(json.dumps({"episodes": len(returns), "mean_return": mean, "std_return": std,
                          "returns": [float(r) for r in returns]}))
    else:
        print(f"{game.name}: mean return {mean:.1f} +- {std:.1f} over {len(returns)} episodes "
              f"({sims} simulations per move)")
    return 0


def _cmd_serve(args) -> int:
    from selfplay.serve import serve

    return serve(run_dirs=args.run_dir_list, checkpoints=args.checkpoint, host=args.host,
                 port=args.port, device=args.device, leaves_per_step=args.leaves_per_step,
                 max_simulations=args.max_sims)


# Leaves per tree per network call in the inference verbs: bench/leaves.py, one connect4
# position at 800 simulations with a 5x64 net, 663 simulations/s at L = 1, 3,233 at 16 (4.9x),
# 5,537 at 32 (8.4x). Strength holds: a connect4 MuZero checkpoint's Pons rates at 600 simulations,
# L = 1 against 16: 4.1/3.8, 9.9/9.5, 12.0/12.1, 9.7/9.4, 20.3/19.3, 24.3/24.6 % (95% intervals
# about +-2 points a set).
DEFAULT_LEAVES_PER_STEP = 16


def _inference_arguments(p) -> None:
    """--device and --leaves-per-step, for the verbs that search with a checkpoint."""
    p.add_argument("--device", default="cpu", metavar="DEVICE",
                   help="cpu (default), cuda or cuda:N: where checkpoints' networks (and a "
                        "learned model's search latents) run")
    p.add_argument("--leaves-per-step", type=_positive_int, default=DEFAULT_LEAVES_PER_STEP,
                   metavar="L", help="leaves collected per tree (with virtual loss) before one "
                   f"batched evaluation (default {DEFAULT_LEAVES_PER_STEP}; 1 = one per "
                   "simulation); PUCT searches only")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="zeroplay", description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    common = argparse.ArgumentParser(add_help=False)  # options every verb takes
    common.add_argument("--threads", type=_positive_int, default=DEFAULT_THREADS, metavar="N",
                        help=f"torch intra-op threads (default {DEFAULT_THREADS}: fastest for "
                             f"small nets, and unharmed by a busy second core)")

    def verb(*names, **kwargs) -> argparse.ArgumentParser:
        return verbs.add_parser(*names, parents=[common], **kwargs)

    p = verb("games", help="list the games with their numbers of actions and players")
    p.set_defaults(run=_cmd_games)

    p = verb("analyze", aliases=["analyse"],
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
    _inference_arguments(p)
    p.set_defaults(run=_cmd_analyze)

    p = verb("train", help="learn a game by self-play (AlphaZero with its rules, or MuZero)")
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
    p.add_argument("--ray", nargs="?", const=_LOCAL_RAY, default=None, metavar="auto|ADDRESS",
                   help="self-play on Ray actors (pip install 'zeroplay[ray]'): alone, a local "
                        "cluster sized to this machine; auto or HOST:PORT joins a running one")
    p.add_argument("--actors", type=_positive_int, default=None, metavar="N",
                   help="Ray self-play actors (default 1; with --ray)")
    p.add_argument("--actor-cpus", type=float, default=None, metavar="C",
                   help="CPUs (and torch threads) per actor (default 1; with --ray)")
    p.add_argument("--learner-gpus", type=float, default=None, metavar="G",
                   help="GPUs of the learner, on the head (default 0; more puts it on cuda)")
    p.set_defaults(run=_cmd_train)

    p = verb("arena", help="play players against each other and fit Elo ratings")
    p.add_argument("players", nargs="+", metavar="SPEC",
                   help="random | minimax | mcts:SIMS | CHECKPOINT[:SIMS]")
    p.add_argument("--game", required=True)
    p.add_argument("--games", type=_positive_int, default=20, help="games per pair")
    p.add_argument("--sims", type=_positive_int, default=100,
                   help="simulations for checkpoints without :SIMS")
    p.add_argument("--opening-plies", type=int, default=2,
                   help="random opening moves shared by each colour-swapped pair of games")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="one JSON object for programs")
    _inference_arguments(p)
    p.set_defaults(run=_cmd_arena)

    p = verb("play", help="play against a checkpoint in the terminal")
    p.add_argument("game")
    p.add_argument("--checkpoint", required=True, metavar="PATH")
    p.add_argument("--sims", type=_positive_int, default=200)
    p.add_argument("--first", action="store_true", help="you move first")
    p.add_argument("--seed", type=int, default=0)
    _inference_arguments(p)
    p.set_defaults(run=_cmd_play)

    p = verb("eval", help="mistake rates on solver-labelled positions (connect4), or the mean "
                          "episode return (single-player games)")
    p.add_argument("game")
    p.add_argument("--checkpoint", required=True, metavar="PATH")
    p.add_argument("--benchmark", nargs="+", metavar="FILE", help="connect4: labelled positions")
    p.add_argument("--episodes", type=_positive_int, metavar="N",
                   help="single-player games: episodes to play (seeded by --seed)")
    p.add_argument("--sims", type=_positive_int, default=None,
                   help="simulations per move (default 600 for connect4, 50 for episodes)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    _inference_arguments(p)
    p.set_defaults(run=_cmd_eval)

    p = verb("serve", help="a local web page: play the engine, watch its analysis, replay a "
                           "run's games, follow its training")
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
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that flushing at exit raises nothing more
        return 1


if __name__ == "__main__":
    sys.exit(main())
