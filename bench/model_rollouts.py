"""How well a MuZero checkpoint's learned model predicts the real game it was trained on.

From each root position (a Pons set for connect4, or positions of random play for any
two-player board game) a line of real moves is played in the real game: the solver's best move
first (``--line solver``: Pons' labels, or for random positions a win in one where the rules
find one) or the model's own, then the policy head's best legal move until the game ends. The
model unrolls the same first K moves from the root's observation (h once, then g per move;
random moves past the end, as in training) and the script reports, per unroll step k:

- ``value_error``: mean |v_k - z_k| over the steps inside the game, z_k the line's outcome for
  the player to move at k (for Pons roots at k = 0 also against the solver's value);
- ``reward_error``: mean |r_k - u_k| over the real moves, u_k the real reward of the move into k
  for its mover (the outcome on the move that ends the game);
- ``value_past_end``, ``reward_past_end``: the model's |v| and |r| on the absorbing steps after
  the end, where training's targets are 0;
- ``illegal_argmax``: how often the policy head's best move at step k is illegal in the real
  position there (k = 0 the root; k >= 1 the moves the tree below the root would favour);

and at the root, how often the policy head's best move and the search's choice at ``--sims``
simulations are legal, and winning where a win in one move exists (found with the real rules),
and for Pons roots their mistake rates as ``zeroplay eval`` counts them.
Values and rewards are in scalar space (the supports' mean through h^-1). With
``--batch-statistics`` the unroll normalises each step's batch as training does, against the
running statistics search uses (the policy lines and the search keep the latter); the batch is
then the roots' set, not the learner's mixture of positions. A table, then one JSON line.

With ``--threats N`` it measures one tactic instead, on N positions of random play where the
opponent threatens to win at once and exactly one move stops it: how often the search at
``--sims`` (and the policy head alone) plays the block, and along the losing line (a move that
does not block, then the opponent's winning move) what the model predicts: the value for the
opponent after the first move (real: 1), the reward of the win (real: 1) and its prior. A
perfect model of the rules blocks in every such position at 100 simulations
(tests/selfplay/test_muzero_diagnostics.py, docs/muzero.md).

With ``--dangers N`` (single-player Gymnasium games with cloneable states: MinAtar) it
measures the game's end instead, on N positions of the model's own play (its policy head, a
quarter of the moves random) where some moves end the episode at once and others do not, as
the real emulator says on a clone: how often the policy head, the search at ``--sims`` and each
``--compare`` checkpoint's search play a move that survives, and what the model predicts one
step down each move: its value (real: 0 after a move that ends the episode), reward and
Q = r + discount v, with the share of (surviving, ending) move pairs of a position whose Q it
ranks the right way round (0.5: blind to the end; docs/muzero.md#asterix-the-model-blind-to-death).

Usage: python bench/model_rollouts.py CKPT [--benchmark pons_L3_R1_end_easy] [--random N]
       [--threats N] [--dangers N [--compare CKPT ...]] [--limit 1000] [--unroll 5]
       [--line solver|model] [--sims 100] [--batch-statistics] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402

CHUNK = 500  # positions through the network or the search at once


@dataclass(frozen=True)
class RealLines:
    """Each root's line in the real game, K moves deep; steps past the game's end are absorbing."""

    observations: np.ndarray  # [P, *observation_shape] float32, the roots for the player to move
    actions: np.ndarray  # [P, K] int64, the moves played (random past the end)
    inside: np.ndarray  # [P, K+1] bool, step k lies inside the game
    legal: np.ndarray  # [P, K+1, A] bool, the real legal moves at step k (none past the end)
    rewards: np.ndarray  # [P, K+1] float32, real reward of the move into k for its mover; 0 at k = 0 and past the end
    values: np.ndarray  # [P, K+1] float32, the line's outcome for the player to move at k; 0 past the end
    wins: np.ndarray  # [P, A] bool, the root's moves that win at once


@dataclass(frozen=True)
class ModelRollouts:
    """The model's predictions along the same moves."""

    values: np.ndarray  # [P, K+1] float32, v_k in scalar space
    rewards: np.ndarray  # [P, K+1] float32, r_k of the move into k in scalar space; 0 at k = 0
    best_moves: np.ndarray  # [P, K+1] int64, the policy head's argmax over every action at k


def winning_moves(state) -> np.ndarray:
    """[A] bool: the legal moves of ``state`` that end the game with a win for its mover."""
    player, legal = state.current_player(), state.legal_actions_mask()
    wins = np.zeros(len(legal), bool)
    for action in np.flatnonzero(legal):
        child = state.clone()
        child.apply_action(int(action))
        wins[action] = child.is_terminal() and child.returns()[player] > 0
    return wins


def _observations(states) -> np.ndarray:
    return np.stack([s.observation(max(s.current_player(), 0)) for s in states]).astype(np.float32)


@torch.no_grad()
def policy_best_legal(net, states) -> np.ndarray:
    """[len(states)] the policy head's best legal move in each (real) state."""
    logits = net.initial_inference(torch.as_tensor(_observations(states))).policy_logits.float()
    legal = torch.as_tensor(np.stack([s.legal_actions_mask() for s in states]))
    return logits.masked_fill(~legal, -torch.inf).argmax(-1).numpy()


def real_lines(game, states, unroll_steps: int, rng: np.random.Generator, *,
               first_moves: np.ndarray | None = None, choose=None) -> RealLines:
    """Plays each root of ``states`` to the end of the game: ``first_moves`` [P] first when
    given, then ``choose(states) -> [n] actions`` (all the live lines at once)."""
    p, k1, a = len(states), unroll_steps + 1, game.num_actions
    lines = [s.clone() for s in states]
    inside = np.zeros((p, k1), bool)
    legal = np.zeros((p, k1, a), bool)
    rewards = np.zeros((p, k1), np.float32)
    actions = rng.integers(0, a, size=(p, unroll_steps))
    players = np.full((p, k1), -1)
    ply = 0
    while True:
        live = [i for i, s in enumerate(lines) if not s.is_terminal()]
        if not live:
            break
        if ply == 0 and first_moves is not None:
            moves = np.asarray(first_moves)[live]
        else:
            moves = choose([lines[i] for i in live])
        for i, move in zip(live, moves):
            state, move = lines[i], int(move)
            mover = state.current_player()
            if ply < k1:
                inside[i, ply], legal[i, ply], players[i, ply] = True, state.legal_actions_mask(), mover
            if ply < unroll_steps:
                actions[i, ply] = move
            state.apply_action(move)
            if ply + 1 < k1:  # a board game's reward: the outcome on the move that ends it
                rewards[i, ply + 1] = state.returns()[mover] if state.is_terminal() else 0.0
        ply += 1
    outcomes = np.stack([s.returns() for s in lines])  # [P, players]
    values = np.where(inside, np.take_along_axis(outcomes, np.maximum(players, 0), 1), 0.0)
    return RealLines(observations=_observations(states), actions=actions.astype(np.int64),
                     inside=inside, legal=legal, rewards=rewards,
                     values=values.astype(np.float32),
                     wins=np.stack([winning_moves(s) for s in states]))


@torch.no_grad()
def model_rollouts(net, observations: np.ndarray, actions: np.ndarray) -> ModelRollouts:
    """h on the roots [P, ...], then g along ``actions`` [P, K]; f at every step."""
    values, rewards, best = [], [], []
    for start in range(0, len(observations), CHUNK):
        first = net.initial_inference(torch.as_tensor(observations[start:start + CHUNK]))
        hidden = first.hidden
        v, r, b = [first.value_scalar.float()], [torch.zeros_like(first.value_scalar).float()], [
            first.policy_logits.argmax(-1)]
        for k in range(actions.shape[1]):
            step = net.recurrent_inference(hidden, torch.as_tensor(actions[start:start + CHUNK, k]))
            hidden = step.hidden
            v.append(step.value_scalar.float())
            r.append(step.reward_scalar.float())
            b.append(step.policy_logits.argmax(-1))
        values.append(torch.stack(v, 1))
        rewards.append(torch.stack(r, 1))
        best.append(torch.stack(b, 1))
    return ModelRollouts(values=torch.cat(values).numpy(), rewards=torch.cat(rewards).numpy(),
                         best_moves=torch.cat(best).numpy().astype(np.int64))


def _mean(x: np.ndarray, mask: np.ndarray) -> float | None:
    return float(x[mask].mean()) if mask.any() else None


def measures(real: RealLines, model: ModelRollouts, *, solver_values: np.ndarray | None = None,
             search_moves: np.ndarray | None = None) -> dict:
    """The report's figures (None where no position counts): ``by_step`` one dict per k, and
    ``root``. ``solver_values`` [P] the roots' exact values, ``search_moves`` [P] the search's
    choices."""
    k1 = real.inside.shape[1]
    value_err = np.abs(model.values - real.values)
    reward_err = np.abs(model.rewards - real.rewards)
    best = model.best_moves
    best_legal = np.take_along_axis(real.legal, best[..., None], 2)[..., 0]  # [P, K+1]
    by_step = []
    for k in range(k1):
        inside, real_move = real.inside[:, k], real.inside[:, k - 1] if k else None
        by_step.append({
            "k": k, "inside": int(inside.sum()),
            "value_error": _mean(value_err[:, k], inside),
            "reward_error": None if k == 0 else _mean(reward_err[:, k], real_move),
            "value_past_end": _mean(value_err[:, k], ~inside),
            "reward_past_end": None if k == 0 else _mean(reward_err[:, k], ~real_move),
            "illegal_argmax": _mean(~best_legal[:, k], inside),
        })
    has_win = real.wins.any(1)
    rows = np.arange(len(best))
    root = {"positions": len(best), "with_win_in_one": int(has_win.sum()),
            "argmax_legal": _mean(best_legal[:, 0], np.ones(len(best), bool)),
            "argmax_wins": _mean(real.wins[rows, best[:, 0]], has_win)}
    # What the reward head predicts for the lines whose first move wins at once (real: 1).
    first_wins = real.wins[rows, real.actions[:, 0]]
    root["reward_of_winning_first_move"] = _mean(model.rewards[:, 1], first_wins)
    if solver_values is not None:
        root["value_error_vs_solver"] = _mean(np.abs(model.values[:, 0] - solver_values),
                                              np.ones(len(best), bool))
    if search_moves is not None:
        root["search_legal"] = _mean(real.legal[rows, 0, search_moves], np.ones(len(best), bool))
        root["search_wins"] = _mean(real.wins[rows, search_moves], has_win)
    return {"by_step": by_step, "root": root}


def _fmt(x) -> str:
    return "     -" if x is None else f"{x:6.3f}"


def print_table(report: dict) -> None:
    print(" k  inside  value_err  reward_err  illegal_argmax  value_past_end  reward_past_end")
    for s in report["by_step"]:
        print(f"{s['k']:2d}  {s['inside']:6d}     {_fmt(s['value_error'])}      "
              f"{_fmt(s['reward_error'])}          {_fmt(s['illegal_argmax'])}          "
              f"{_fmt(s['value_past_end'])}           {_fmt(s['reward_past_end'])}")
    print_figures("root", report["root"])


def print_figures(prefix: str, figures: dict) -> None:
    """One line per named figure: counts as they are, shares and errors as _fmt writes them."""
    for name, value in figures.items():
        print(f"{prefix} {name}: {value if isinstance(value, int) else _fmt(value).strip()}")


def pons_roots(game, benchmark: str, limit: int):
    """(states, solver's best first moves [P], solver values [P], the labelled positions) of a
    Pons set."""
    from selfplay.commands.evaluate import benchmark_files, read_benchmark

    positions = [p for f in benchmark_files([benchmark]) for p in read_benchmark(f.path, limit)]
    states = [games.play_actions(game, p.actions) for p in positions]
    scores = [np.array([-1e9 if s is None else s for s in p.move_scores]) for p in positions]
    first = np.array([int(s.argmax()) for s in scores])  # the best score wins soonest
    return states, first, np.array([np.sign(s.max()) for s in scores], np.float32), positions


def random_roots(game, count: int, rng: np.random.Generator, max_plies: int = 40):
    """``count`` non-terminal positions after a random number of uniformly random moves."""
    states = []
    while len(states) < count:
        state, plies = game.new_initial_state(), int(rng.integers(0, max_plies))
        for _ in range(plies):
            if state.is_terminal():
                break
            state.apply_action(int(rng.choice(np.flatnonzero(state.legal_actions_mask()))))
        if not state.is_terminal():
            states.append(state)
    return states


def threat_roots(game, count: int, rng: np.random.Generator, plies=(6, 16)):
    """``count`` positions of random play (``plies[0]`` to ``plies[1] - 1`` moves) where the player to move has no win
    in one, at least three legal moves, and exactly one move after which the opponent has no
    win in one. Returns (states, the blocking moves [P], a losing line per root [P, 2]: a move
    that does not block and the opponent's win after it)."""
    states, blocks, lines = [], [], []
    while len(states) < count:
        state = random_roots(game, 1, rng, max_plies=plies[1])[0]
        if len(state.history()) < plies[0] or winning_moves(state).any():
            continue
        replies = {}
        for action in np.flatnonzero(state.legal_actions_mask()):
            child = state.clone()
            child.apply_action(int(action))
            if not child.is_terminal():
                replies[int(action)] = winning_moves(child)
        safe = [a for a, wins in replies.items() if not wins.any()]
        if len(safe) == 1 and len(replies) >= 3:
            losing = next(a for a, wins in replies.items() if wins.any())
            states.append(state)
            blocks.append(safe[0])
            lines.append((losing, int(replies[losing].argmax())))
    return states, np.array(blocks), np.array(lines, np.int64)


@torch.no_grad()
def threat_report(net, game, states, blocks: np.ndarray, lines: np.ndarray, sims: int,
                  rng: np.random.Generator) -> dict:
    """The ``--threats`` figures for the roots of :func:`threat_roots`."""
    from selfplay.algorithms import muzero

    report = {"positions": len(states),
              "argmax_blocks": float(np.mean(policy_best_legal(net, states) == blocks))}
    if sims > 0:
        chosen = muzero.player(game, net, sims, name="model").choose(states, rng)
        report["search_blocks"] = float(np.mean(chosen == blocks))
    first = net.initial_inference(torch.as_tensor(_observations(states)))
    after = net.recurrent_inference(first.hidden, torch.as_tensor(lines[:, 0]))
    win = net.recurrent_inference(after.hidden, torch.as_tensor(lines[:, 1]))
    prior = torch.softmax(after.policy_logits.float(), -1)
    rows = torch.arange(len(states))
    report.update({
        "value_for_opponent_after_no_block": float(after.value_scalar.float().mean()),
        "reward_of_the_opponents_win": float(win.reward_scalar.float().mean()),
        "reward_of_the_opponents_win_above_half": float(
            (win.reward_scalar.float() > 0.5).float().mean()),
        "prior_of_the_opponents_win": float(prior[rows, torch.as_tensor(lines[:, 1])].mean()),
    })
    return report


def danger_roots(game, count: int, rng: np.random.Generator, choose, *, games_at_once: int = 16,
                 explore: float = 0.25, max_steps: int = 200_000):
    """``count`` positions of a single-player game with cloneable states where some moves end
    the episode at once (terminated, not cut by the step cap) and others do not: the positions
    that ``choose(states) -> actions`` reaches with a uniformly random move instead at rate
    ``explore``, ``games_at_once`` episodes played side by side. Returns (states, deadly [P, A]
    bool: the moves that end it, on a clone that shares the state's random draws, so that
    "ends" is what the real emulator, and a search on its clones, would see)."""
    a = game.num_actions
    lines = [game.new_initial_state(seed=int(rng.integers(2**31))) for _ in range(games_at_once)]
    states, deadly, steps = [], [], 0
    while len(states) < count:
        if steps >= max_steps:
            raise ValueError(f"found {len(states)} of {count} positions with a move that ends "
                             f"{game.name}'s episode in {max_steps} steps of play")
        for line in lines:
            ends = np.zeros(a, bool)
            for action in range(a):
                child = line.clone()
                child.apply_action(action)
                ends[action] = child.terminated
            if ends.any() and not ends.all() and len(states) < count:
                states.append(line.clone())
                deadly.append(ends)
        moves = np.asarray(choose(lines))
        random_moves = rng.integers(0, a, size=len(lines))
        moves = np.where(rng.random(len(lines)) < explore, random_moves, moves)
        for i, move in enumerate(moves):
            lines[i].apply_action(int(move))
            if lines[i].is_terminal():
                lines[i] = game.new_initial_state(seed=int(rng.integers(2**31)))
        steps += len(lines)
    return states, np.stack(deadly)


@torch.no_grad()
def danger_report(net, game, states, deadly: np.ndarray, sims: int, rng: np.random.Generator,
                  others: dict | None = None) -> dict:
    """The ``--dangers`` figures for the roots of :func:`danger_roots`: whether the policy head,
    the search at ``sims`` (and each player of ``others``, name -> ``engine.Player``) play a move
    that survives, and what the model predicts one step down each move: its value v_a (real:
    0 after a move that ends the episode, the absorbing steps' target), reward r_a and
    Q_a = r_a + discount c_a v_a, the search's view of the move (c_a = 1, or with an end head
    the chance the episode goes on, whose complement the report gives too)."""
    from selfplay.algorithms import muzero

    rows = np.arange(len(states))
    safe = ~deadly
    report = {"positions": len(states), "deadly_share": float(deadly.mean()),
              "argmax_safe": float(np.mean(safe[rows, policy_best_legal(net, states)]))}
    players = {"search": muzero.player(game, net, sims, name="model")} if sims > 0 else {}
    for name, player in {**players, **(others or {})}.items():
        chosen = np.concatenate([player.choose(states[i:i + CHUNK], rng)
                                 for i in range(0, len(states), CHUNK)])
        report[f"{name}_safe"] = float(np.mean(safe[rows, chosen]))
    observations = _observations(states)
    values, rewards, goes_on = [], [], []
    for start in range(0, len(states), CHUNK):
        first = net.initial_inference(torch.as_tensor(observations[start:start + CHUNK]))
        n = len(first.hidden)
        step_v, step_r, step_c = [], [], []
        for action in range(game.num_actions):
            step = net.recurrent_inference(first.hidden, torch.full((n,), action))
            step_v.append(step.value_scalar.float())
            step_r.append(step.reward_scalar.float())
            end = getattr(step, "end_logit", None)  # an end head: the chance it goes on
            step_c.append(torch.ones(n) if end is None else 1 - torch.sigmoid(end.float()))
        values.append(torch.stack(step_v, 1))
        rewards.append(torch.stack(step_r, 1))
        goes_on.append(torch.stack(step_c, 1))
    v, r = torch.cat(values).numpy(), torch.cat(rewards).numpy()  # [P, A]
    c = torch.cat(goes_on).numpy()
    q = r + game.discount * c * v  # the search's Q of each move
    # pairs (safe move, deadly move) of one position where Q ranks the safe one higher; ties half
    above = (q[:, :, None] > q[:, None, :]) + 0.5 * (q[:, :, None] == q[:, None, :])
    pairs = safe[:, :, None] & deadly[:, None, :]
    report.update({
        "q_argmax_safe": float(np.mean(safe[rows, q.argmax(1)])),
        "q_safe_above_deadly": float(above[pairs].mean()),
        "value_after_deadly": float(v[deadly].mean()),
        "value_after_safe": float(v[safe].mean()),
        "reward_after_deadly": float(r[deadly].mean()),
        "reward_after_safe": float(r[safe].mean()),
    })
    if getattr(net, "end_head", None) is not None:
        report.update({"end_chance_after_deadly": float(1 - c[deadly].mean()),
                       "end_chance_after_safe": float(1 - c[safe].mean())})
    return report


def run(args) -> dict:
    from selfplay.algorithms import muzero
    from selfplay.checkpoint import load_checkpoint
    from selfplay.model_io import network_from_checkpoint

    checkpoint = load_checkpoint(args.checkpoint)
    if checkpoint.network_spec.get("kind") != "muzero":
        raise ValueError(f"{args.checkpoint} holds a {checkpoint.network_spec.get('kind')} "
                         f"network; this script reads MuZero checkpoints")
    game = games.make(checkpoint.game, **checkpoint.game_options)
    net = network_from_checkpoint(checkpoint)
    rng = np.random.default_rng(args.seed)
    if args.dangers:
        if game.num_players != 1 or not hasattr(game.new_initial_state(), "terminated"):
            raise ValueError(f"--dangers measures single-player Gymnasium games; {game.name} "
                             f"has {game.num_players} player(s)")
        from selfplay.arena.players import load_player

        states, deadly = danger_roots(game, args.dangers, rng,
                                      lambda s: policy_best_legal(net, s))
        others = {f"compare{i}_{Path(p).stem}": load_player(p, game, args.sims)
                  for i, p in enumerate(args.compare)}
        return {"checkpoint": str(args.checkpoint), "game": game.name, "step": checkpoint.step,
                "sims": args.sims, "compare": args.compare,
                "dangers": danger_report(net, game, states, deadly, args.sims, rng, others)}
    if game.num_players != 2:
        raise ValueError(f"this script measures two-player board games; {game.name} has "
                         f"{game.num_players} player(s); --dangers N for single-player games")
    if args.threats:
        states, blocks, lines = threat_roots(game, args.threats, rng)
        return {"checkpoint": str(args.checkpoint), "game": game.name, "step": checkpoint.step,
                "sims": args.sims, "threats": threat_report(net, game, states, blocks, lines,
                                                            args.sims, rng)}
    first = solver_values = None
    labelled = []
    if args.random:
        states = random_roots(game, args.random, rng)
        # the real rules' best first move where they know it: a win in one
        wins = np.stack([winning_moves(state) for state in states])
        first = np.where(wins.any(1), wins.argmax(1), policy_best_legal(net, states))
    else:
        if game.name != "connect4":
            raise ValueError(f"Pons sets are connect4 positions; use --random N for {game.name}")
        states, first, solver_values, labelled = pons_roots(game, args.benchmark, args.limit)
    if args.line == "model":
        first = None
    unroll = args.unroll or checkpoint.config["muzero"]["unroll_steps"]
    if unroll < 1:
        raise ValueError(f"--unroll must be >= 1, got {unroll}")
    real = real_lines(game, states, unroll, rng, first_moves=first,
                      choose=lambda s: policy_best_legal(net, s))
    if args.batch_statistics:  # batch norm as in training: each step's batch normalised alone
        net.train()
    model = model_rollouts(net, real.observations, real.actions)
    net.eval()
    search = None
    if args.sims > 0:
        player = muzero.player(game, net, args.sims, name="model")
        search = np.concatenate([player.choose(states[i:i + CHUNK], rng)
                                 for i in range(0, len(states), CHUNK)])
    report = measures(real, model, solver_values=solver_values, search_moves=search)
    if labelled:  # Pons' mistake rates, as `zeroplay eval` counts them
        moves = {"argmax_mistakes": model.best_moves[:, 0], "search_mistakes": search}
        for name, chosen in moves.items():
            if chosen is not None:
                report["root"][name] = float(np.mean([p.mistake(int(a))
                                                      for p, a in zip(labelled, chosen)]))
    return {"checkpoint": str(args.checkpoint), "game": game.name, "step": checkpoint.step,
            "positions": args.benchmark if not args.random else f"random {args.random}",
            "line": "model" if first is None else "solver", "unroll_steps": unroll,
            "sims": args.sims, "batch_statistics": args.batch_statistics, **report}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--benchmark", default="pons_L3_R1_end_easy",
                        help="a Pons set's name or file (connect4)")
    parser.add_argument("--random", type=int, default=0,
                        help="N positions of random play instead (any two-player board game)")
    parser.add_argument("--threats", type=int, default=0,
                        help="N positions of random play with one threat to block instead")
    parser.add_argument("--dangers", type=int, default=0,
                        help="N positions of a single-player game's play where some moves end "
                             "the episode at once instead")
    parser.add_argument("--compare", action="append", default=[], metavar="CKPT",
                        help="with --dangers: another checkpoint (either algorithm) whose search "
                             "at --sims plays the same positions")
    parser.add_argument("--limit", type=int, default=1000, help="the set's first N positions")
    parser.add_argument("--unroll", type=int, default=0, help="K (default: the checkpoint's)")
    parser.add_argument("--line", choices=("solver", "model"), default="solver",
                        help="the first move of each line: the solver's best (Pons) or the model's")
    parser.add_argument("--sims", type=int, default=100, help="the search's simulations; 0: none")
    parser.add_argument("--batch-statistics", action="store_true",
                        help="unroll with batch norm over each step's batch (as the learner "
                             "does) instead of the running statistics that search uses")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        report = run(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if "threats" in report:
        print_figures("threats", report["threats"])
    elif "dangers" in report:
        print_figures("dangers", report["dangers"])
    else:
        print_table(report)
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
