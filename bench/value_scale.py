"""Whether a MuZero run's values are on the scale of its returns, and its end head on the game's
rate of ends.

From a run folder (its ``buffer.npz`` and last checkpoint, or ``--checkpoint``):

- the buffer, over ``--limit`` positions drawn uniformly: the discounted return to the end of
  each position's game (as stored: a truncated game's includes its bootstrap), the root value
  its search stored, the n-step value target built from the stored root values (the run's
  ``muzero.td_steps``, the learner's own ``windows``), and the reward a move. Values that sit
  below their own targets at every bootstrap settle far below the returns (the end windows'
  bias: docs/muzero.md#asterix-the-windows-bias);
- single-player games, ``--episodes`` episodes played by the checkpoint (``--search``, ``--sims``,
  seeded from ``--seed``): the net's value at each root against the discounted return that
  followed, and the chance of ending the episode that the search's edge of the move played
  carries (1 - its discount / the game's: the end head's chance for a learned model with one,
  0 without) against the share of moves that did end it.

One JSON line. Usage: python bench/value_scale.py RUN_DIR [--checkpoint CKPT] [--limit 50000]
       [--episodes 4] [--sims 16] [--search gumbel] [--seed 100]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402
from selfplay.algorithms import PLAYER_SEARCHES  # noqa: E402
from selfplay.arena.players import load_player  # noqa: E402
from selfplay.checkpoint import latest_checkpoint, load_checkpoint  # noqa: E402
from selfplay.config import config_from_dict  # noqa: E402
from selfplay.replay.buffer import ReplayBuffer  # noqa: E402


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def _correlation(a, b) -> float | None:
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 2 or a.std() == 0 or b.std() == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def buffer_scale(buffer: ReplayBuffer, *, td_steps: int, discount: float, num_players: int,
                 limit: int, rng: np.random.Generator) -> dict:
    """The buffer's returns, stored root values, n-step targets and rewards over ``limit``
    uniform draws (``td_steps`` 0: to the end, where the target is the return)."""
    sample = buffer.sample(limit, rng)
    windows = buffer.windows(sample.indices, unroll_steps=1, td_steps=td_steps or None,
                             discount=discount, rng=rng, num_players=num_players)
    targets = windows.values[:, 0]
    return {"positions": len(buffer), "drawn": limit,
            "return_to_end": _mean(sample.values), "root_value": _mean(sample.root_values),
            "root_value_return_correlation": _correlation(sample.root_values, sample.values),
            "n_step_target": _mean(targets), "td_steps": td_steps,
            "root_value_over_target": (float(np.mean(sample.root_values) / np.mean(targets))
                                       if np.mean(targets) else None),
            "reward_per_move": _mean(windows.rewards[:, 1][windows.inside[:, 1]
                                                           | windows.known[:, 1]])}


def episode_scale(game, player, episodes: int, seed: int) -> dict:
    """The net's root value against the discounted return to go, and the end chance of the
    move played against the share of moves that ended, over ``episodes`` episodes."""
    rng = np.random.default_rng(seed)
    states = [game.new_initial_state(seed=seed + i) for i in range(episodes)]
    records = [[] for _ in states]  # (value, end chance, reward) per move
    while any(not s.is_terminal() for s in states):
        live = [i for i, s in enumerate(states) if not s.is_terminal()]
        out = player.search([states[i] for i in live], rng)
        for row, i in enumerate(live):
            action = int(out.action[row])
            chance = 1.0 - float(out.tree.children_discount[row, 0, action]) / game.discount
            before = states[i].returns()[0]
            states[i].apply_action(action)
            records[i].append((float(out.raw_root_value[row]), chance,
                               states[i].returns()[0] - before))
    values, to_go, chances, ended = [], [], [], 0
    for state, moves in zip(states, records):
        following = 0.0
        returns = []
        for _, _, reward in reversed(moves):
            following = reward + game.discount * following
            returns.append(following)
        values += [v for v, _, _ in moves]
        to_go += returns[::-1]
        chances += [c for _, c, _ in moves]
        ended += not state.truncated  # a terminated episode ended with its last move
    return {"episodes": episodes, "moves": len(values),
            "returns": [float(s.returns()[0]) for s in states],
            "value": _mean(values), "return_to_go": _mean(to_go),
            "value_return_correlation": _correlation(values, to_go),
            "end_chance_played": _mean(chances),
            "end_chance_played_median": float(np.median(chances)) if chances else None,
            "ended_share": ended / len(values) if values else None}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--checkpoint", default=None, help="default: the run's last")
    parser.add_argument("--limit", type=int, default=50_000, help="buffer positions drawn")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--sims", type=int, default=16)
    parser.add_argument("--search", choices=PLAYER_SEARCHES, default="gumbel")
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        path = args.checkpoint or latest_checkpoint(args.run_dir)
        if path is None:
            raise ValueError(f"{args.run_dir}: expected a run folder with checkpoints, found none")
        checkpoint = load_checkpoint(path)
        game = games.make(checkpoint.game, **checkpoint.game_options)
        config = config_from_dict(checkpoint.config)
        buffer = ReplayBuffer.load(args.run_dir / "buffer.npz",
                                   observation_shape=game.observation_shape,
                                   num_actions=game.num_actions)
    except (OSError, ValueError) as error:
        print(f"value_scale: {error}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    report = {"checkpoint": str(path), "game": checkpoint.game, "step": checkpoint.step,
              "discount": game.discount,
              "buffer": buffer_scale(buffer, td_steps=config.muzero.td_steps,
                                     discount=game.discount, num_players=game.num_players,
                                     limit=min(args.limit, len(buffer)), rng=rng)}
    if game.num_players == 1 and args.episodes > 0:
        player = load_player(str(path), game, args.sims, search=args.search)
        report["play"] = {"search": args.search, "sims": args.sims,
                          **episode_scale(game, player, args.episodes, args.seed)}
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
