"""tictactoe and connect4 against PettingZoo's tictactoe_v3 and connect_four_v3 over random games:
the same legal moves at every step, the same last step and the same winner.

Action ids: connect4's are PettingZoo's (column from the left). PettingZoo's tic-tac-toe numbers
the cells column-major (its Board keeps ``squares`` as ``0 3 6 / 1 4 7 / 2 5 8``, and renders
square ``i`` at column ``i // 3``, row ``i % 3``), ours row-major, so our cell
``3 * row + col`` is its ``3 * col + row``: the transpose, which is its own inverse. (The rules
cannot tell the two apart, the transpose being a symmetry of the game. PettingZoo's observation
planes reshape ``squares`` row-major, so they show its board transposed, in our layout.)

The raw environments are used (no wrappers): they hold the rules, the wrappers only check calls.
"""

from __future__ import annotations

import numpy as np
import pytest

import games

pettingzoo = pytest.importorskip("pettingzoo")

TICTACTOE_TO_PETTINGZOO = np.array([3 * (a % 3) + a // 3 for a in range(9)])


def _raw_env(registry_id: str, module_name: str):
    """The unwrapped environment, from PettingZoo's registry where it has one (1.28 on), else
    from the classic module (which newer versions deprecate)."""
    if hasattr(pettingzoo, "make"):
        return pettingzoo.make("aec", registry_id).unwrapped
    import importlib
    return importlib.import_module(f"pettingzoo.classic.{module_name}").raw_env()


def _play_random_games(game, env, to_env: np.ndarray, num_games: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(num_games):
        env.reset()
        state = game.new_initial_state()
        steps = 0
        while True:
            agent = env.agent_selection
            assert env.agents.index(agent) == state.current_player()
            env_mask = env.observe(agent)["action_mask"].astype(bool)
            legal = state.legal_actions_mask()
            assert np.array_equal(env_mask[to_env], legal), (state.history(), env_mask)
            actions = np.flatnonzero(legal)
            action = int(actions[rng.integers(len(actions))])
            env.step(int(to_env[action]))
            state.apply_action(action)
            steps += 1
            done = all(env.terminations.values())
            assert done == state.is_terminal(), (state.history(), steps)
            if done:
                break
        env_returns = [env._cumulative_rewards[agent] for agent in env.possible_agents]
        assert np.array_equal(env_returns, state.returns()), (state.history(), env_returns)


def test_tictactoe_matches_pettingzoo():
    env = _raw_env("classic/tictactoe-v3", "tictactoe_v3")
    _play_random_games(games.make("tictactoe"), env, TICTACTOE_TO_PETTINGZOO, 1500, seed=0)


def test_connect4_matches_pettingzoo():
    env = _raw_env("classic/connect_four-v3", "connect_four_v3")
    _play_random_games(games.make("connect4"), env, np.arange(7), 1500, seed=1)

