"""One checkpoint of a single-player game, played over the same episodes by several players: which
search judges the net best, and how far each strays from its policy head.

Players: ``puct`` (``zeroplay eval``'s default, the most visited move), ``prior`` (the argmax of
the root's prior: the policy head alone), ``gumbel`` (``--search gumbel``: the checkpoint's own
Gumbel settings, no draws), and ``gumbel:KNOB=VALUE[,KNOB=VALUE]`` with one of the search's
knobs changed for the player only: ``c_scale`` (sigma(q)'s scale), ``q_bounds`` (``per_node`` or
``tree``), ``gumbel_scale`` (root draws). The net is the same for all; a knob changed here is not
what a net trained with it would score.

For each player: the mean return over ``--episodes`` (seeded as ``zeroplay eval``'s, so ``puct``
and ``gumbel`` reproduce its figures), the share of moves that are the prior's argmax, and the
share of the last ``--tail`` moves of each episode that are not (where an episode is lost).

Usage: python bench/eval_players.py CKPT [--players puct prior gumbel gumbel:c_scale=0.1]
       [--episodes 20] [--sims 16] [--tail 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from selfplay.arena.players import load_player  # noqa: E402
from selfplay.commands.evaluate import episode_returns  # noqa: E402
from selfplay.verbs import trained_game  # noqa: E402

DEFAULT_PLAYERS = ("puct", "prior", "gumbel", "gumbel:c_scale=0.1", "gumbel:q_bounds=tree")
KNOBS = {"c_scale": float, "gumbel_scale": float,
         "q_bounds": lambda v: {"per_node": None, "tree": "tree"}[v]}


def parse_player(spec: str) -> tuple[str, dict]:
    """``spec`` as (search, knobs for ``load_player``); a one-line ValueError for anything else."""
    search, _, rest = spec.partition(":")
    if search in ("puct", "prior") and not rest:
        return search, {}
    if search != "gumbel":
        raise ValueError(f"player {spec!r}: expected puct, prior, gumbel or "
                         f"gumbel:KNOB=VALUE with KNOB one of {', '.join(KNOBS)}")
    knobs = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        try:
            knobs[key] = KNOBS[key](value)
        except (KeyError, ValueError):
            raise ValueError(f"player {spec!r}: expected KNOB=VALUE with KNOB one of "
                             f"{', '.join(KNOBS)} (q_bounds: per_node or tree), got "
                             f"{item!r}") from None
    return "gumbel", knobs


class Watched:
    """A player whose moves are checked against the root prior's argmax, per episode (each
    episode is its own state object for as long as ``episode_returns`` plays it)."""

    def __init__(self, player, prior_only: bool):
        self.player = player
        self.prior_only = prior_only
        self.on_prior: dict[int, list[bool]] = {}

    def choose(self, states, rng: np.random.Generator) -> np.ndarray:
        out = self.player.search(states, rng)
        rows = len(states)
        legal = out.tree.legal[:rows, 0, :]
        top = np.argmax(np.where(legal, out.tree.children_prior[:rows, 0, :], -1.0), axis=1)
        action = top if self.prior_only else out.action
        for state, a, t in zip(states, action, top):
            self.on_prior.setdefault(id(state), []).append(bool(a == t))
        return action


def make_player(path: str, game, spec: str, sims: int) -> Watched:
    """The checkpoint's player for ``spec`` (the prior's: one simulation, for the root's prior)."""
    search, knobs = parse_player(spec)
    player = load_player(path, game, 1 if search == "prior" else sims, name=spec,
                         search="gumbel" if search == "gumbel" else "puct", **knobs)
    return Watched(player, prior_only=search == "prior")


def play(path: str, game, spec: str, *, episodes: int, sims: int, tail: int, seed: int) -> dict:
    watched = make_player(path, game, spec, sims)
    returns = episode_returns(game, watched, episodes, seed=seed)
    moves = list(watched.on_prior.values())
    return {"player": spec, "sims": 0 if watched.prior_only else sims, "episodes": episodes,
            "mean_return": float(np.mean(returns)), "std_return": float(np.std(returns)),
            "returns": [float(r) for r in returns],
            "on_prior": float(np.mean(np.concatenate(moves))),
            "off_prior_at_the_end": float(np.mean([1.0 - np.mean(m[-tail:]) for m in moves]))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--players", nargs="+", default=list(DEFAULT_PLAYERS))
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--sims", type=int, default=16)
    parser.add_argument("--tail", type=int, default=5, help="moves before each episode's end")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="one JSON line per player")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        for spec in args.players:
            parse_player(spec)
        game = trained_game_for(args.checkpoint)
    except (OSError, ValueError) as error:
        print(f"eval_players: {error}", file=sys.stderr)
        return 2
    if not args.json:
        print(f"{args.checkpoint}: {args.episodes} episodes, {args.sims} simulations")
        print("| player | mean return | moves on the prior's argmax | off it, last "
              f"{args.tail} moves |\n|---|---|---|---|")
    for spec in args.players:
        row = play(args.checkpoint, game, spec, episodes=args.episodes, sims=args.sims,
                   tail=args.tail, seed=args.seed)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            print(f"| {spec} | {row['mean_return']:.2f} +- {row['std_return']:.1f} | "
                  f"{100 * row['on_prior']:.0f}% | {100 * row['off_prior_at_the_end']:.0f}% |",
                  flush=True)
    return 0


def trained_game_for(path: str):
    """The checkpoint's game with its options; a one-line error for a board game (this measures
    episode returns)."""
    from selfplay.checkpoint import load_checkpoint

    game = trained_game(load_checkpoint(path).game, [path])
    if game.num_players != 1:
        raise ValueError(f"{path}: expected a single-player game's checkpoint, got "
                         f"{game.name} ({game.num_players} players)")
    return game


if __name__ == "__main__":
    sys.exit(main())
