"""Arena matches: players (random, pure MCTS, checkpoints) play each other with colours
alternated, many games in lockstep, and the results are fitted to Elo ratings.

Players are anything with the ``engine.Player`` protocol; ``Player``, ``RandomPlayer`` and
``SearchPlayer`` are re-exported here from the engine."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine import Player, RandomPlayer, SearchPlayer
from selfplay.arena.elo import EloResult, fit_elo

__all__ = ["Player", "RandomPlayer", "SearchPlayer", "PairResult", "ArenaTimeout",
           "random_openings", "play_match", "round_robin", "ratings", "parse_player",
           "player_simulations"]


@dataclass(frozen=True)
class PairResult:
    """Results of a match, from the first player's point of view."""

    first: str
    second: str
    wins: int
    draws: int
    losses: int

    @property
    def games(self) -> int:
        return self.wins + self.draws + self.losses

    @property
    def score(self) -> float:
        return (self.wins + 0.5 * self.draws) / self.games if self.games else 0.5


def random_openings(game, count: int, plies: int, rng: np.random.Generator) -> list:
    """``count`` positions after ``plies`` uniformly random moves (never a finished game)."""
    openings = []
    while len(openings) < count:
        state = game.new_initial_state()
        for _ in range(plies):
            legal = np.flatnonzero(state.legal_actions_mask())
            state.apply_action(int(legal[rng.integers(len(legal))]))
            if state.is_terminal():
                break
        if not state.is_terminal():
            openings.append(state)
    return openings


class ArenaTimeout(TimeoutError):
    """A match passed its deadline before its games ended (a training run's time budget)."""


def play_match(game, first: Player, second: Player, num_games: int, rng: np.random.Generator,
               *, opening_plies: int = 0, deadline: float | None = None,
               games: list | None = None) -> PairResult:
    """``num_games`` games, colours alternated: game 2i has ``first`` moving first, game 2i+1
    the same opening with colours swapped (so deterministic players still play distinct,
    balanced games when ``opening_plies`` > 0).

    ``deadline`` (a ``time.monotonic()`` value) abandons the match with :class:`ArenaTimeout`
    once passed: a half-played match has no result worth fitting.

    ``games``, when given, gets one dict per finished game: ``players`` (the names by player
    index, the first mover's first), ``actions`` (every move from the initial state, the
    opening's included) and ``returns`` (per player)."""
    openings = random_openings(game, (num_games + 1) // 2, opening_plies, rng)
    states = [openings[i // 2].clone() for i in range(num_games)]
    # seat[i][p]: the player object in seat p of game i
    starts = [openings[i // 2].current_player() for i in range(num_games)]
    first_seat = [starts[i] if i % 2 == 0 else 1 - starts[i] for i in range(num_games)]
    players = (first, second)
    while True:
        live = [i for i, s in enumerate(states) if not s.is_terminal()]
        if not live:
            break
        for which in (0, 1):
            if deadline is not None and time.monotonic() > deadline:
                raise ArenaTimeout(f"{first.name} vs {second.name}: deadline passed with "
                                   f"{len(live)} of {num_games} games unfinished")
            idx = [i for i in live if not states[i].is_terminal()
                   and (states[i].current_player() == first_seat[i]) == (which == 0)]
            if idx:
                actions = players[which].choose([states[i] for i in idx], rng)
                for i, action in zip(idx, actions):
                    states[i].apply_action(int(action))
    wins = draws = losses = 0
    for i, state in enumerate(states):
        if games is not None:
            names = [first.name if seat == first_seat[i] else second.name for seat in (0, 1)]
            games.append({"players": names, "actions": [int(a) for a in state.history()],
                          "returns": [float(r) for r in state.returns()]})
        outcome = state.returns()[first_seat[i]]
        wins += outcome > 0
        draws += outcome == 0
        losses += outcome < 0
    return PairResult(first.name, second.name, int(wins), int(draws), int(losses))


def round_robin(game, players: list[Player], num_games: int, rng: np.random.Generator,
                *, opening_plies: int = 0) -> tuple[list[PairResult], EloResult]:
    """Every pair plays ``num_games``; Elo ratings with 95% intervals fitted over all pairs."""
    results = [play_match(game, a, b, num_games, rng, opening_plies=opening_plies)
               for a, b in itertools.combinations(players, 2)]
    return results, ratings(results, [p.name for p in players])


def ratings(results: list[PairResult], names: list[str]) -> EloResult:
    """Elo over all pairs, anchored at ``names[0]`` (0 Elo)."""
    return fit_elo([(r.first, r.second, r.wins, r.draws, r.losses) for r in results],
                   anchor=names[0])


def player_simulations(spec: str, default_simulations: int) -> int | None:
    """The simulations a player spec searches with: ``mcts:SIMS`` or ``PATH:SIMS``'s own count,
    ``default_simulations`` for a bare ``mcts`` or ``PATH``, None for ``random`` and ``minimax``."""
    if spec in ("random", "minimax"):
        return None
    if spec == "mcts" or spec.startswith("mcts:"):
        _, _, sims = spec.partition(":")
        return _simulations(spec, sims or str(default_simulations))
    _, sims = _checkpoint_spec(spec, default_simulations)
    return _simulations(spec, sims)


def checkpoint_of(spec: str) -> str | None:
    """The checkpoint file a player spec plays, None for ``random``, ``minimax``, ``mcts[:SIMS]``
    and a path that names no file (``parse_player`` says what it expected)."""
    if spec in ("random", "minimax") or spec == "mcts" or spec.startswith("mcts:"):
        return None
    path, _ = _checkpoint_spec(spec, 1)
    return path if Path(path).is_file() else None


def _checkpoint_spec(spec: str, default_simulations: int) -> tuple[str, str]:
    """``PATH[:SIMS]`` -> (PATH, SIMS as written, or the default)."""
    head, sep, tail = spec.rpartition(":")
    return (head, tail) if sep and tail.isdigit() else (spec, str(default_simulations))


def parse_player(spec: str, game, *, default_simulations: int, device: str = "cpu",
                 search: str = "puct", **search_kwargs) -> Player:
    """``random``, ``minimax`` (tic-tac-toe's perfect player), ``mcts:SIMS`` (pure MCTS with
    rollouts), or ``PATH[:SIMS]`` (a checkpoint, its network on ``device``, searching with
    ``search``: see ``load_player``); the searching ones take ``search_kwargs`` (e.g.
    ``leaves_per_step``)."""
    from selfplay.arena.players import load_player

    if spec == "random":
        return RandomPlayer()
    if spec == "minimax":
        if game.name != "tictactoe":
            raise ValueError(f"player 'minimax' (exact search) is for tictactoe only, not "
                             f"{game.name!r}")
        from games.minimax import MinimaxPlayer

        return MinimaxPlayer()
    if spec == "mcts" or spec.startswith("mcts:"):
        return SearchPlayer(game, None, player_simulations(spec, default_simulations), name=spec,
                            **search_kwargs)  # no evaluator: random rollouts
    path, sims = _checkpoint_spec(spec, default_simulations)
    if not Path(path).exists():
        raise ValueError(f"player {spec!r}: expected 'random', 'minimax', 'mcts:SIMS' or a checkpoint "
                         f"path[:SIMS]; no file {path!r}")
    return load_player(path, game, _simulations(spec, sims), name=spec, device=device,
                       search=search, **search_kwargs)


def _simulations(spec: str, text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"player {spec!r}: simulations must be a positive integer, got {text!r}")
    return int(text)
