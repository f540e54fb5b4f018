"""Self-play actor: B games in lockstep, one batched search per move for all of them.

The actor is a plain class (Ray wraps it elsewhere): it owns its games, its copy of the network
weights (through an evaluator) and its random generator, and hands out finished trajectories.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine import KnownRulesModel, MixedEvaluator, RolloutEvaluator, search


@dataclass(frozen=True)
class Trajectory:
    """One finished game, position by position."""

    observations: np.ndarray  # [T, *observation_shape] float32, for the player to move
    legal_masks: np.ndarray  # [T, A] bool
    actions: np.ndarray  # [T] int64, the moves played
    policies: np.ndarray  # [T, A] float32, search policy targets
    root_values: np.ndarray  # [T] float32, search value for the player to move
    players: np.ndarray  # [T] int64, the player to move
    returns: np.ndarray  # [P] float64, final outcome per player (after a resignation too)
    resigned: bool  # ended by a resignation

    @property
    def value_targets(self) -> np.ndarray:
        """[T] float32: the outcome z for the player to move at each position."""
        return self.returns[self.players].astype(np.float32)

    def __len__(self) -> int:
        return len(self.actions)


@dataclass
class ResignStats:
    """False positives of resignation, from the games played out with resignation disabled."""

    would_resign: int = 0  # check games in which a player fell below the threshold
    false_positives: int = 0  # ... and that player did not lose

    @property
    def false_positive_rate(self) -> float:
        return self.false_positives / self.would_resign if self.would_resign else 0.0


class _GameRecord:
    __slots__ = ("observations", "legal", "actions", "policies", "values", "players",
                 "resign_allowed", "would_resign")

    def __init__(self, resign_allowed: bool):
        self.observations, self.legal, self.actions = [], [], []
        self.policies, self.values, self.players = [], [], []
        self.resign_allowed = resign_allowed
        self.would_resign: int | None = None  # the player who would have resigned first


class Actor:
    """Plays ``selfplay.num_parallel_games`` games at once with known-rules search.

    Args:
      game: the Game.
      network_evaluator: leaf evaluator with the current network (``networks.NetworkEvaluator``).
      search_config: a SearchConfig (simulations, PUCT or Gumbel, noise, rollout mix).
      selfplay_config: a SelfPlayConfig (B, temperature moves, resignation).
      rng: this actor's random generator.
    """

    def __init__(self, game, network_evaluator, search_config, selfplay_config,
                 rng: np.random.Generator):
        self.game = game
        self.search_config = search_config
        self.config = selfplay_config
        self.rng = rng
        self.batch_size = selfplay_config.num_parallel_games
        evaluator = network_evaluator
        if search_config.rollout_mix > 0:
            evaluator = MixedEvaluator(network_evaluator, RolloutEvaluator(game.num_actions),
                                       search_config.rollout_mix)
        self.model = KnownRulesModel(game, self.batch_size, search_config.num_simulations + 1,
                                     evaluator, rng)
        self.states = [game.new_initial_state() for _ in range(self.batch_size)]
        self.records = [self._new_record() for _ in range(self.batch_size)]
        self.resign_stats = ResignStats()
        self.games_finished = 0
        self.positions_played = 0

    def _new_record(self) -> _GameRecord:
        threshold = self.config.resign_threshold
        check = self.rng.random() < self.config.resign_check_fraction
        return _GameRecord(resign_allowed=threshold is not None and not check)

    def play_move(self) -> list[Trajectory]:
        """Advances every game by one move; returns the games that finished."""
        game, cfg, scfg = self.game, self.config, self.search_config
        for row, state in enumerate(self.states):
            self.model.set_root(row, state)
        out = search(self.model, num_simulations=scfg.num_simulations, rng=self.rng,
                     gumbel=scfg.gumbel, max_considered_actions=scfg.max_considered_actions,
                     pb_c_init=scfg.pb_c_init, pb_c_base=scfg.pb_c_base,
                     dirichlet_alpha=scfg.dirichlet_alpha,
                     dirichlet_fraction=scfg.dirichlet_fraction, temperature=1.0)
        finished = []
        for row, state in enumerate(self.states):
            record = self.records[row]
            player = state.current_player()
            value = float(out.root_value[row])
            if self._resigns(record, player, value):
                finished.append(self._finish(row, resigned_player=player))
                continue
            move_number = len(record.actions)
            if scfg.gumbel or move_number < cfg.temperature_moves:
                action = int(out.action[row])
            else:
                action = int(np.argmax(out.visit_counts[row] + 0.5 * out.policy[row]))
            record.observations.append(state.observation(player))
            record.legal.append(state.legal_actions_mask())
            record.actions.append(action)
            record.policies.append(out.policy[row].astype(np.float32))
            record.values.append(value)
            record.players.append(player)
            state.apply_action(action)
            self.positions_played += 1
            if state.is_terminal():
                finished.append(self._finish(row))
        return finished

    def _resigns(self, record: _GameRecord, player: int, value: float) -> bool:
        threshold = self.config.resign_threshold
        if threshold is None or value >= threshold or self.game.num_players != 2:
            return False
        if record.resign_allowed:
            return True
        if record.would_resign is None:
            record.would_resign = player
        return False

    def _finish(self, row: int, resigned_player: int | None = None) -> Trajectory:
        record = self.records[row]
        if resigned_player is not None:
            returns = np.full(self.game.num_players, 1.0)
            returns[resigned_player] = -1.0
        else:
            returns = np.asarray(self.states[row].returns(), np.float64)
            if record.would_resign is not None:
                self.resign_stats.would_resign += 1
                if returns[record.would_resign] >= 0:
                    self.resign_stats.false_positives += 1
        shape = self.game.observation_shape
        trajectory = Trajectory(
            observations=np.asarray(record.observations, np.float32).reshape(-1, *shape),
            legal_masks=np.asarray(record.legal, bool).reshape(-1, self.game.num_actions),
            actions=np.asarray(record.actions, np.int64),
            policies=np.asarray(record.policies, np.float32).reshape(-1, self.game.num_actions),
            root_values=np.asarray(record.values, np.float32),
            players=np.asarray(record.players, np.int64),
            returns=returns,
            resigned=resigned_player is not None,
        )
        self.states[row] = self.game.new_initial_state()
        self.records[row] = self._new_record()
        self.games_finished += 1
        return trajectory
