"""What each `zeroplay` verb does with its parsed arguments: one function per verb, arguments
in, exit code out. selfplay/cli.py builds the parser, seeds and turns ``ValueError`` into one
line; the heavy imports (torch, the games) happen here, inside the verb that needs them."""

from __future__ import annotations

import importlib.util
import json
import sys
from dataclasses import dataclass

import numpy as np

EXIT_USAGE = 2
EXIT_RUNTIME = 1  # a run-time failure (a run folder's write), not the user's mistake


@dataclass(frozen=True)
class GameFamily:
    """Single-player games that ``games.make`` builds from a name pattern, for `zeroplay games`."""

    pattern: str  # how to name one, e.g. "minatar:<game>"
    games: str  # which games the pattern covers
    extra: str  # the pip extra that installs it ("" where zeroplay's own dependencies do)
    module: str  # the package whose presence means the family can be played


# Leaves per tree per network call in the inference verbs: bench/leaves.py measures the speed-up
# over one leaf and that Pons mistake rates hold at 600 simulations and 16 leaves (README
# "Benchmarks"). A small search gets fewer: 16 leaves in a 16-simulation search is a single
# batched round, which took AlphaZero's MinAtar Asterix checkpoint from 25.8 to 2.9 (20 episodes).
DEFAULT_LEAVES_PER_STEP = 16
SIMULATIONS_PER_LEAF = 32  # so a default search of 32 simulations or more runs 32 batched rounds or more


def leaves_per_step(requested: int | None, num_simulations: int | None) -> int:
    """``--leaves-per-step`` as given, else ``num_simulations / SIMULATIONS_PER_LEAF`` clamped
    to 1..DEFAULT_LEAVES_PER_STEP (the default where the simulations vary, as the server's)."""
    if requested is not None:
        return requested
    if num_simulations is None:
        return DEFAULT_LEAVES_PER_STEP
    return max(1, min(DEFAULT_LEAVES_PER_STEP, num_simulations // SIMULATIONS_PER_LEAF))


def game_families() -> list[GameFamily]:
    from games.adapters.gymnasium import MINATAR_GAMES

    return [
        GameFamily("gym:<id>", "any discrete-action Gymnasium environment, e.g. gym:CartPole-v1",
                   "", "gymnasium"),
        GameFamily("minatar:<game>", ", ".join(MINATAR_GAMES), "minatar", "minatar"),
        GameFamily("atari:<Game>", "ALE/<Game>-v5, e.g. atari:Pong, atari:Breakout", "atari",
                   "ale_py"),
    ]


def run_games(args) -> int:
    _print_named_games()
    # no blank line between the tables: programs read every line as name, then columns
    print(f"{'family':<16} {'extra':<18} {'installed':<10} games")
    for family in game_families():
        extra = f"zeroplay[{family.extra}]" if family.extra else "(none needed)"
        # found without importing it, so that the listing stays quick
        installed = importlib.util.find_spec(family.module) is not None
        hint = "" if installed else f"  (pip install '{extra}')"
        print(f"{family.pattern:<16} {extra:<18} {'yes' if installed else 'no':<10} "
              f"{family.games}{hint}")
    return 0


def _print_named_games() -> None:
    """The native games, then the PettingZoo classics, with their numbers of actions and
    players."""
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


def run_analyze(args) -> int:
    from selfplay.commands.analyze import analyze_lines, read_line_batches, split_lines
    from selfplay.arena.players import make_searcher

    game = trained_game(args.game, [args.checkpoint] if args.checkpoint else [])
    rng = np.random.default_rng(args.seed)
    searcher = make_searcher(game, args.sims, checkpoint=args.checkpoint, mix=args.mix,
                             device=args.device,
                             leaves_per_step=leaves_per_step(args.leaves_per_step, args.sims))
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


LOCAL_RAY = "local"  # what a bare --ray stands for: start a local cluster


def run_train(args) -> int:
    from selfplay.config import apply_overrides, load_config
    from selfplay.training.trainer import resumed_config, train

    if args.resume:
        if args.config:
            raise ValueError("--resume continues with the run's own config; pass changes with "
                             "--set, not --config")
        config = resumed_config(args.run_dir, args.set, args.algo)
    else:
        config = load_config(args.game, args.config, args.set, algorithm=args.algo or "alphazero")
    config = apply_overrides(config, ray_overrides(args))
    if args.device is not None:
        config = apply_overrides(config, [f"run.device={args.device}"])
    summary = train(args.game, config, args.run_dir, minutes=args.minutes, steps=args.steps,
                    resume=args.resume, progress=not args.no_progress, lock=not args.no_lock)
    print(summary.line())
    return 0


def ray_overrides(args) -> list[str]:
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
    address = "null" if args.ray == LOCAL_RAY else json.dumps(args.ray)
    overrides = ["run.backend=ray", f"ray.address={address}"]
    overrides += [f"ray.{flag[2:].replace('-', '_')}={value}" for flag, value in given.items()]
    if (args.learner_gpus or 0) > 0 and args.device is None:
        overrides.append("run.device=cuda")
    return overrides


def run_arena(args) -> int:
    from selfplay.arena.matches import checkpoint_of, parse_player, player_simulations, round_robin

    if len(args.players) < 2:
        raise ValueError(f"arena needs at least two players, got {len(args.players)}")
    if len(set(args.players)) != len(args.players):
        raise ValueError("arena players must be distinct specs")
    game = trained_game(args.game, [path for path in map(checkpoint_of, args.players) if path])
    # each player's leaves from its own simulations (``ckpt.pt:800`` beside ``ckpt.pt:16``)
    players = [parse_player(spec, game, default_simulations=args.sims, device=args.device,
                            search=args.search, leaves_per_step=leaves_per_step(
                                args.leaves_per_step, player_simulations(spec, args.sims)))
               for spec in args.players]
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


def run_play(args) -> int:
    from selfplay.commands.play import play_interactive

    _leaves_for_puct_only(args)
    game = trained_game(args.game, [args.checkpoint])
    rng = np.random.default_rng(args.seed)
    return play_interactive(game, args.checkpoint, num_simulations=args.sims,
                            human_first=args.first, rng=rng, device=args.device,
                            search=args.search,
                            leaves_per_step=leaves_per_step(args.leaves_per_step, args.sims))


def run_eval(args) -> int:
    import games

    _leaves_for_puct_only(args)
    game = games.make(args.game)  # which measure, checked before the checkpoint is read
    if game.num_players == 1:
        return _eval_episodes(game, args)
    if game.name == "tictactoe":
        return _eval_perfect_play(game, args)
    if game.name != "connect4":
        raise ValueError(f"eval has labelled benchmarks for connect4, exact minimax for "
                         f"tictactoe and episode returns for single-player games, got "
                         f"{game.name!r}")
    from selfplay.commands.evaluate import benchmark_files, mistake_rate, read_benchmark

    if not args.benchmark:
        raise ValueError("eval connect4 needs --benchmark pons (the six Pons sets that ship with "
                         "zeroplay) or --benchmark FILE ...")
    benchmarks = [(file, read_benchmark(file.path, args.limit))
                  for file in benchmark_files(args.benchmark)]
    sims = args.sims or 600
    game, player = _eval_player(args, sims)
    rng = np.random.default_rng(args.seed)
    rows = []
    for file, positions in benchmarks:
        mistakes, total = mistake_rate(game, positions, lambda s: player.choose(s, rng))
        rows.append({"file": file.path, "positions": total, "mistakes": mistakes,
                     "mistake_rate": mistakes / total if total else 0.0})
        if not args.json:
            print(f"{file.label}: {mistakes}/{total} mistakes "
                  f"({100 * mistakes / max(total, 1):.1f}%)", flush=True)
    if args.json:
        print(json.dumps(rows))
    return 0


def trained_game(name: str, checkpoints: list[str]):
    """The game ``name`` as ``checkpoints`` were trained on: built with their ``game_options``
    (a 7x7 gomoku, a discount), ``games.make``'s defaults where none is given. A checkpoint of
    another game is a ``CheckpointError``; checkpoints of one game trained with different
    options cannot share a board, a ``ValueError``."""
    import games
    from selfplay.checkpoint import load_checkpoint

    game = games.make(name)
    trained = {path: load_checkpoint(path, expected_game=game.name).game_options
               for path in checkpoints}
    if len({json.dumps(options, sort_keys=True) for options in trained.values()}) > 1:
        raise ValueError(f"the checkpoints of {name} were trained with different game options, "
                         "expected one game for all: " + "; ".join(
                             f"{path} {options or '(the defaults)'}"
                             for path, options in trained.items()))
    options = next(iter(trained.values()), {})
    return games.make(name, **options) if options else game


def _leaves_for_puct_only(args) -> None:
    """``--leaves-per-step`` with ``--search gumbel`` is a mistake, not a no-op to drop: Gumbel
    batches each round of sequential halving's leaves instead (the checkpoint's
    ``search.gumbel_batch_rounds``)."""
    if args.search == "gumbel" and args.leaves_per_step is not None:
        raise ValueError(f"--leaves-per-step {args.leaves_per_step} batches a PUCT search's "
                         "leaves; --search gumbel batches its rounds of sequential halving "
                         "instead: expected one of the two, got both")


def _eval_player(args, sims: int):
    """The game the checkpoint trained on and the checkpoint's player for eval, as its flags
    say (device, search, leaves per step)."""
    from selfplay.arena.players import load_player

    game = trained_game(args.game, [args.checkpoint])
    return game, load_player(args.checkpoint, game, sims, name=args.checkpoint,
                             device=args.device, search=args.search,
                             leaves_per_step=leaves_per_step(args.leaves_per_step, sims))


def _eval_perfect_play(game, args) -> int:
    from selfplay.commands.evaluate import perfect_play

    for flag, given in (("--benchmark", args.benchmark), ("--limit", args.limit),
                        ("--episodes", args.episodes)):
        if given:
            raise ValueError(f"{flag} does not apply to tictactoe, which is measured against "
                             f"exact minimax in every reachable position")
    sims = args.sims or 16
    game, player = _eval_player(args, sims)
    result = perfect_play(game, player, np.random.default_rng(args.seed))
    if args.json:
        print(json.dumps(result.as_dict()))
    else:
        print(f"tictactoe: optimal move in {100 * result.optimal_share:.2f}% of "
              f"{result.positions} positions, {result.losses} losses / {result.draws} draws in "
              f"{result.games} games against perfect play ({sims} simulations per move)")
    return 0


def _eval_episodes(game, args) -> int:
    from selfplay.commands.evaluate import episode_returns

    if args.benchmark:
        raise ValueError(f"--benchmark is for connect4; {game.name} is evaluated by the return "
                         f"of --episodes N")
    if args.limit:
        raise ValueError(f"--limit is for connect4's benchmarks; {game.name} plays --episodes N")
    if not args.episodes:
        raise ValueError(f"eval {game.name} needs --episodes N (the return of N episodes)")
    sims = args.sims or 50
    game, player = _eval_player(args, sims)
    returns = episode_returns(game, player, args.episodes, seed=args.seed)
    mean, std = float(np.mean(returns)), float(np.std(returns))
    if args.json:
        print(json.dumps({"episodes": len(returns), "mean_return": mean, "std_return": std,
                          "returns": [float(r) for r in returns], "search": args.search}))
    else:
        print(f"{game.name}: mean return {mean:.1f} +- {std:.1f} over {len(returns)} episodes "
              f"({sims} simulations per move, {args.search} search)")
    return 0


def run_serve(args) -> int:
    from selfplay.serve import serve

    return serve(run_dirs=args.run_dir_list, checkpoints=args.checkpoint, host=args.host,
                 port=args.port, device=args.device,
                 leaves_per_step=leaves_per_step(args.leaves_per_step, None),
                 max_simulations=args.max_sims)
