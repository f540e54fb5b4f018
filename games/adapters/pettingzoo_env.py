"""Any games.base.Game as a PettingZoo AEC environment.

``to_pettingzoo(games.make("connect4"))`` presents a native (or any other) turn-based game the way
PettingZoo's classic environments do: agents ``player_0 .. player_{P-1}``, observations
``{"observation": float32 [*observation_shape], "action_mask": int8 [A]}`` (the mask is all
zeros for every agent but the one to move), ``Discrete(A)`` actions, the reward of a finished game
given to every agent on the move that ends it, and one final ``step(None)`` per agent after the
end (AEC's dead step).

An illegal action raises ValueError (as everywhere in zeroplay). For PettingZoo's classic
convention instead, where an illegal move ends the game with a loss for the mover, wrap the env:
``pettingzoo.utils.wrappers.TerminateIllegalWrapper(env, illegal_reward=-1)``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from ..base import TERMINAL, Game, State


class GameAECEnv(AECEnv):
    """A games.base.Game as a PettingZoo AECEnv; agent ``player_i`` is the game's player i.

    Args:
        game: the game; turn-based, with ``num_players`` players.
        render_mode: None, "ansi" (``render()`` returns the board as text) or "human" (prints it).
    """

    def __init__(self, game: Game, render_mode: str | None = None):
        super().__init__()
        self.metadata = {
            "render_modes": ["human", "ansi"],
            "name": game.name,
            "is_parallelizable": False,
        }
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of None, 'human', 'ansi'; "
                             f"got {render_mode!r}")
        self.game = game
        self.render_mode = render_mode
        self.possible_agents = [f"player_{i}" for i in range(game.num_players)]
        self.agents = self.possible_agents[:]
        num_actions = game.num_actions
        self.observation_spaces = {
            agent: spaces.Dict({
                # Observation bounds are not part of the Game protocol: unbounded.
                "observation": spaces.Box(low=-np.inf, high=np.inf,
                                          shape=tuple(game.observation_shape), dtype=np.float32),
                "action_mask": spaces.Box(low=0, high=1, shape=(num_actions,), dtype=np.int8),
            })
            for agent in self.possible_agents
        }
        self.action_spaces = {agent: spaces.Discrete(num_actions)
                              for agent in self.possible_agents}
        self.game_state: State | None = None  # the game state; `state` is AECEnv's global-view method

    # ---------------------------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    # ----------------------------------------------------------------------------------- cycle
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        # The games are deterministic: the seed only seeds the spaces' samplers, as in gymnasium.
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(seed + i)
                self.observation_spaces[agent].seed(seed + i)
        self.game_state = self.game.new_initial_state()
        self.agents = self.possible_agents[:]
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = {agent: {} for agent in self.agents}
        self._paid = np.zeros(self.game.num_players)  # rewards handed out so far, per player
        self._skip_agent_selection = None
        self.agent_selection = self.possible_agents[self.game_state.current_player()]
        if self.render_mode == "human":
            self.render()

    def step(self, action) -> None:
        if self.game_state is None:
            raise ValueError("call reset() before step()")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        if action is None:
            raise ValueError(f"{agent} is still playing: expected an action, got None")
        action = int(action)
        state = self.game_state
        legal = state.legal_actions_mask()
        if not 0 <= action < self.game.num_actions or not legal[action]:
            raise ValueError(f"{agent}: action {action} is illegal here; legal actions are "
                             f"{np.flatnonzero(legal).tolist()}")
        self._cumulative_rewards[agent] = 0.0
        state.apply_action(action)

        if state.is_terminal():
            # Whatever of the final outcome was not handed out as per-step rewards yet.
            reward = state.returns() - self._paid
            self.terminations = dict.fromkeys(self.agents, True)
        else:
            reward = np.asarray(state.rewards(), dtype=np.float64)
        self._paid = self._paid + reward
        for i, name in enumerate(self.possible_agents):
            if name in self.rewards:
                self.rewards[name] = float(reward[i])
        self._accumulate_rewards()

        player = state.current_player()
        if player == TERMINAL:
            # The next agent in turn order takes the first dead step (as the classic envs do).
            position = self.agents.index(agent)
            self.agent_selection = self.agents[(position + 1) % len(self.agents)]
        else:
            self.agent_selection = self.possible_agents[player]
        if self.render_mode == "human":
            self.render()

    def observe(self, agent: str) -> dict[str, np.ndarray]:
        player = self.possible_agents.index(agent)
        observation = np.asarray(self.game_state.observation(player), dtype=np.float32)
        mask = np.zeros(self.game.num_actions, dtype=np.int8)
        if self.game_state.current_player() == player:
            mask[self.game_state.legal_actions_mask()] = 1
        return {"observation": observation, "action_mask": mask}

    def state(self) -> np.ndarray:
        """The observation from the point of view of player 0."""
        return np.asarray(self.game_state.observation(0), dtype=np.float32)

    # ---------------------------------------------------------------------------------- render
    def render(self) -> str | None:
        if self.render_mode is None:
            gymnasium.logger.warn(
                "You are calling render method without specifying any render mode.")
            return None
        text = str(self.game_state)
        if self.render_mode == "human":
            print(text)
            return None
        return text

    def close(self) -> None:
        pass

    def __str__(self) -> str:
        return self.metadata["name"]


def to_pettingzoo(game: Game, render_mode: str | None = None) -> GameAECEnv:
    """``game`` as a PettingZoo AEC environment (see GameAECEnv); call ``reset()`` first."""
    return GameAECEnv(game, render_mode=render_mode)
