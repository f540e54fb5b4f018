"""Self-play actor: B games in lockstep, one batched search per move for all of them.

The actor is a plain class (Ray wraps it elsewhere): it owns its games, its copy of the network
weights, its random generator and the search model its algorithm builds for them (known rules or
the learned model: ``selfplay.algorithms``), and hands out finished trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selfplay.algorithms import gumbel_knobs, run_search
from selfplay.trajectory import Trajectory


@dataclass
class ResignStats:
    """False positives of resignation, from the games played out with resignation disabled."""

    would_resign: int = 0  # check games in which a player fell below the threshold
    false_positives: int = 0  # ... and that player did not lose

    @property
    def false_positive_rate(self) -> float:
        return self.false_positives / self.would_resign if self.would_resign else 0.0

    @classmethod
    def total(cls, parts) -> "ResignStats":
        """Several actors' checks together (process children, Ray actors)."""
        parts = list(parts)
        return cls(sum(s.would_resign for s in parts), sum(s.false_positives for s in parts))


class _GameRecord:
    MOVES = ("observations", "legal", "actions", "policies", "values", "players", "rewards",
             "discounts", "full_search")  # one entry per move played
    __slots__ = MOVES + ("resign_allowed", "would_resign")

    def __init__(self, resign_allowed: bool):
        self.observations, self.legal, self.actions = [], [], []
        self.policies, self.values, self.players = [], [], []
        self.rewards, self.discounts, self.full_search = [], [], []
        self.resign_allowed = resign_allowed
        self.would_resign: int | None = None  # the player who would have resigned first


def resignation_values(out, gumbel: bool) -> np.ndarray:
    """[B] the value a player resigns on, for the player to move.

    PUCT's root value is the mean of its visits, which go mostly to the best moves. Gumbel's
    root value also averages sequential halving's forced visits to weak moves (0.43 against
    PUCT's 0.95 on won tic-tac-toe positions), so under Gumbel a player resigns on the Q of the
    move it chose instead (the root value where that move was never visited).
    """
    if not gumbel:
        return out.root_value
    rows = np.arange(len(out.action))
    chosen_q = out.q_values[rows, np.maximum(out.action, 0)]
    return np.where(np.isfinite(chosen_q) & (out.action >= 0), chosen_q, out.root_value)


class Actor:
    """Plays ``selfplay.num_parallel_games`` games at once, searching with its algorithm's model.

    Args:
      game: the Game.
      net: the network the search uses (weights are loaded into it in place by the source).
      search_config: a SearchConfig (simulations, PUCT or Gumbel, noise, rollout mix).
      selfplay_config: a SelfPlayConfig (B, temperature moves, resignation).
      rng: this actor's random generator (the search's too).
      algorithm: a ``selfplay.algorithms`` module (default AlphaZero: known rules).
    """

    def __init__(self, game, net, search_config, selfplay_config, rng: np.random.Generator,
                 *, algorithm=None):
        if algorithm is None:
            from selfplay.algorithms import alphazero as algorithm
        self.game = game
        self.search_config = search_config
        self.config = selfplay_config
        self.rng = rng
        self.batch_size = selfplay_config.num_parallel_games
        self.roots = algorithm.search_roots(game, net, self.batch_size,
                                            search_config.num_simulations + 1, search_config, rng)
        self.model = self.roots.model
        self.gumbel_knobs = gumbel_knobs(game, search_config, self_play=True)
        self.frames = game.frame_stack > 1
        self.states = [self._new_state() for _ in range(self.batch_size)]
        self.records = [self._new_record() for _ in range(self.batch_size)]
        self.segment_moves = selfplay_config.segment_moves
        if self.segment_moves and game.num_players != 1:
            raise ValueError(f"selfplay.segment_moves = {self.segment_moves} cuts single-player "
                             f"episodes; {game.name} has {game.num_players} players, whose "
                             f"targets need the game's end: leave it 0")
        self.resign_stats = ResignStats()
        self.games_finished = 0
        self.positions_played = 0

    def _new_state(self):
        """A new game; an environment episode (Gymnasium) is seeded from the actor's stream,
        so every episode differs and a run's seed fixes them all."""
        if self.game.seeded_episodes:
            return self.game.new_initial_state(seed=int(self.rng.integers(2**31 - 1)))
        return self.game.new_initial_state()

    def _new_record(self) -> _GameRecord:
        threshold = self.config.resign_threshold
        check = self.rng.random() < self.config.resign_check_fraction
        return _GameRecord(resign_allowed=threshold is not None and not check)

    def play_move(self) -> list[Trajectory]:
        """Advances every game by one move; returns the games that finished."""
        game, cfg, scfg = self.game, self.config, self.search_config
        self.roots.set_roots(self.states)
        # Playout cap randomization: this move of all B games is a full search (a policy
        # target) or a fast one (value only). No draw when it is off keeps the seeded stream.
        full = cfg.full_search_fraction >= 1 or self.rng.random() < cfg.full_search_fraction
        simulations = scfg.num_simulations if full else min(cfg.fast_simulations,
                                                            scfg.num_simulations)
        out = run_search(
            self.model, gumbel=scfg.gumbel, num_simulations=simulations, rng=self.rng,
            solver=scfg.solver,
            gumbel_knobs=self.gumbel_knobs,
            puct_knobs=dict(pb_c_init=scfg.pb_c_init, pb_c_base=scfg.pb_c_base,
                            dirichlet_alpha=scfg.dirichlet_alpha,
                            # A fast search is for playing, as KataGo's: no root noise.
                            dirichlet_fraction=scfg.dirichlet_fraction if full else 0.0,
                            temperature=1.0,
                            # Forced playouts explore the noise, so they go with it: full searches.
                            forced_playouts=scfg.forced_playouts if full else 0.0))
        finished = []
        resign_values = resignation_values(out, scfg.gumbel)
        for row, state in enumerate(self.states):
            record = self.records[row]
            player = state.current_player()
            value = float(out.root_value[row])
            if self._resigns(record, player, float(resign_values[row])):
                finished.append(self._finish(row, resigned_player=player))
                continue
            move_number = len(record.actions)
            if scfg.gumbel or move_number < cfg.temperature_moves:
                action = int(out.action[row])
            else:
                # The most visited of the edges the target keeps: at a root the solver proved,
                # only the moves at its proven value (raw visits came before the proof).
                action = int(np.argmax(np.where(out.policy[row] > 0,
                                                out.visit_counts[row] + 0.5 * out.policy[row],
                                                -1.0)))
            # Stacked-frame games keep only the newest frame: the buffer rebuilds the stack.
            record.observations.append(state.frame() if self.frames else state.observation(player))
            record.legal.append(state.legal_actions_mask())
            record.actions.append(action)
            record.policies.append(out.policy[row].astype(np.float32))
            record.values.append(value)
            record.players.append(player)
            record.full_search.append(full)
            state.apply_action(action)
            terminal = state.is_terminal()
            truncated = terminal and state.truncated
            # The reward of the step for the player who acted: a board game's outcome at its end.
            if terminal and game.num_players > 1:
                record.rewards.append(float(state.returns()[player]))
            else:
                record.rewards.append(float(state.rewards()[player]))
            record.discounts.append(0.0 if terminal and not truncated else float(game.discount))
            self.positions_played += 1
            if terminal:
                finished.append(self._finish(row, truncated=truncated))
            elif self.segment_moves and len(record.actions) > self.segment_moves:
                finished.append(self._segment(row))
        return finished

    def _segment(self, row: int) -> Trajectory:
        """The first ``segment_moves`` moves of a game that goes on, bootstrapped from the root
        value of the position after them (the move kept, which starts the next segment)."""
        record, cut = self.records[row], self.segment_moves
        rest = _GameRecord(record.resign_allowed)
        for name in _GameRecord.MOVES:
            moves = getattr(record, name)
            setattr(rest, name, moves[cut:])
            del moves[cut:]
        final_value = float(rest.values[0])  # single-player: the same player's point of view
        trajectory = self._trajectory(record, np.asarray(self.states[row].returns(), np.float64),
                                      end="truncated", final_value=final_value, continues=True)
        self.records[row] = rest
        return trajectory

    def _resigns(self, record: _GameRecord, player: int, value: float) -> bool:
        threshold = self.config.resign_threshold
        if threshold is None or value >= threshold or self.game.num_players != 2:
            return False
        # A player resigns only once it has a position of its own in the record, so a resigned
        # game always leaves training data: as AlphaGo Zero, the positions before the
        # resignation, with the loss for the resigning player. Recording the position resigned
        # in instead would need a move that was never played (a trajectory's steps are moves
        # played, with their rewards and discounts, which MuZero unrolls). Without this, a
        # threshold above every first position's value resigned every game at its first move:
        # no position ever reached the buffer and the learner waited for ever.
        if player not in record.players:
            return False
        if record.resign_allowed:
            return True
        if record.would_resign is None:
            record.would_resign = player
        return False

    def _finish(self, row: int, resigned_player: int | None = None,
                truncated: bool = False) -> Trajectory:
        record = self.records[row]
        rewards = np.asarray(record.rewards, np.float32)
        final_value = 0.0
        if resigned_player is not None:
            returns = np.full(self.game.num_players, 1.0)
            returns[resigned_player] = -1.0
            # The outcome as the bootstrap after the last move, for its mover, as a truncated
            # end's: that move neither won nor ended the game (its reward and discount stay the
            # game's), so a learned model sees no reward or game end that did not happen.
            if len(rewards):
                final_value = float(returns[record.players[-1]])
        else:
            returns = np.asarray(self.states[row].returns(), np.float64)
            if record.would_resign is not None:
                self.resign_stats.would_resign += 1
                if returns[record.would_resign] >= 0:
                    self.resign_stats.false_positives += 1
        if truncated:
            # The bootstrap after the last step, from the last root value: v = r + discount v'.
            final_value = (record.values[-1] - float(rewards[-1])) / max(self.game.discount, 1e-6)
        trajectory = self._trajectory(
            record, returns, end="resigned" if resigned_player is not None else
            ("truncated" if truncated else "terminated"), final_value=float(final_value))
        self.states[row] = self._new_state()
        self.records[row] = self._new_record()
        self.games_finished += 1
        return trajectory

    def _trajectory(self, record: _GameRecord, returns: np.ndarray, *, end: str,
                    final_value: float, continues: bool = False) -> Trajectory:
        shape = self.game.observation_shape[1:] if self.frames else self.game.observation_shape
        return Trajectory(
            observations=np.asarray(record.observations,
                                    np.uint8 if self.frames else np.float32).reshape(-1, *shape),
            legal_masks=np.asarray(record.legal, bool).reshape(-1, self.game.num_actions),
            actions=np.asarray(record.actions, np.int64),
            policies=np.asarray(record.policies, np.float32).reshape(-1, self.game.num_actions),
            root_values=np.asarray(record.values, np.float32),
            players=np.asarray(record.players, np.int64),
            returns=returns,
            rewards=np.asarray(record.rewards, np.float32),
            discounts=np.asarray(record.discounts, np.float32),
            end=end, final_value=final_value,
            full_search=np.asarray(record.full_search, bool),
            continues=continues,
        )
