"""Trains a fresh MuZero (or AlphaZero) net on a saved replay buffer: the run's loss and learner
on a fixed dataset, so that variants of the model or the loss compare in minutes on the same
data, without self-play in the loop. Writes a checkpoint that `zeroplay eval` and
bench/model_rollouts.py read.

Prints the loss's figures every 100 steps (means over those steps): the value error at the root
and at the last unrolled step, the reward error on the moves with a reward (MuZero), and at the
end the buffer's positions by stones on the board (board games), where its data is thin.

Usage: python bench/muzero_offline.py BUFFER OUT.pt [--game connect4] [--steps 800]
       [--algo muzero|alphazero] [--set section.key=value ...] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402

SHOWN = ("value_error", "value_error_k0", "value_error_k5", "reward_error_nonzero",
         "value_k0", "reward_k1", "policy_k0", "end_loss", "end_chance_past_end",
         "end_chance_inside")
STONE_BANDS = (0, 10, 20, 30)  # lower edges; the last band runs to a full board


def stones_by_band(buffer, rng: np.random.Generator, count: int = 20000) -> dict:
    """The share of the buffer's positions (a sample of ``count``) by stones on the board, for
    observations whose first two planes are the two players' stones."""
    sample = buffer.sample(min(count, len(buffer)), rng)
    planes = sample.observations[:, :2].reshape(len(sample.observations), -1)
    cells = planes.shape[1] // 2
    stones = planes.sum(-1)
    edges = [b for b in STONE_BANDS if b <= cells] + [cells + 1]
    shares = np.histogram(stones, bins=edges)[0] / len(stones)
    return {"mean_stones": float(stones.mean()),
            **{f"{lo}-{hi - 1}": float(x) for lo, hi, x in zip(edges, edges[1:], shares)}}


def main(argv=None) -> int:
    from selfplay import algorithms
    from selfplay.checkpoint import save_checkpoint
    from selfplay.config.loading import config_to_dict, load_config
    from selfplay.model_io import build_network, network_spec
    from selfplay.replay.buffer import ReplayBuffer
    from selfplay.training.learner import Learner
    from selfplay.training.trainer import learning_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("buffer")
    parser.add_argument("out")
    parser.add_argument("--game", default="connect4")
    parser.add_argument("--steps", type=int, default=800)
    parser.add_argument("--algo", choices=("muzero", "alphazero"), default="muzero")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    try:
        game = games.make(args.game)
        config = load_config(args.game, overrides=args.set, algorithm=args.algo)
        buffer = ReplayBuffer.load(args.buffer, observation_shape=game.observation_shape,
                                   num_actions=game.num_actions)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    net = build_network(game, config, seed=args.seed)
    learner = Learner(net, config.learner, rng=np.random.default_rng([args.seed, 1]),
                      algorithm=algorithms.get(args.algo), algorithm_config=config.muzero)
    start, seen = time.perf_counter(), {}
    for step in range(1, args.steps + 1):
        metrics = learning_step(buffer, learner, game=game, config=config)
        for name in SHOWN:
            if name in metrics:
                seen.setdefault(name, []).append(metrics[name])
        if step % 100 == 0:
            means = {k: round(float(np.mean(v[-100:])), 3) for k, v in seen.items()}
            print(f"step {step} {time.perf_counter() - start:.0f}s {means}", flush=True)
    save_checkpoint(args.out, model_state=learner.play_state(), config=config_to_dict(config),
                    game=args.game, game_options={}, step=args.steps,
                    network_version=args.steps, network_spec=network_spec(net))
    report = {"steps": args.steps, "algo": args.algo, "set": args.set,
              **{k: float(np.mean(v[-100:])) for k, v in seen.items()}}
    if len(game.observation_shape) == 3 and game.observation_shape[0] >= 2:
        report["buffer"] = stones_by_band(buffer, np.random.default_rng(0))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
