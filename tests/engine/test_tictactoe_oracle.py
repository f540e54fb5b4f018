"""Pure MCTS (random rollouts) on tic-tac-toe against the minimax oracle, and against random play."""

import numpy as np
import pytest

import games
from engine import RandomBot, search_states
from games.minimax import Minimax, reachable_states

BATCH = 256


@pytest.fixture(scope="module")
def game():
    return games.make("tictactoe")


def test_reachable_position_count(game):
    assert len(reachable_states(game)) == 4520


def test_pure_mcts_picks_minimax_optimal_moves(game):
    oracle = Minimax()
    positions = []
    for state in reachable_states(game):
        optimal = oracle.optimal_actions(state)
        if len(optimal) < len(state.legal_actions()):  # only positions where a move can be wrong
            positions.append((state, optimal))
    rng = np.random.default_rng(0)
    correct = 0
    for start in range(0, len(positions), BATCH):
        chunk = positions[start:start + BATCH]
        out = search_states(game, [s for s, _ in chunk], num_simulations=1000, rng=rng,
                            dirichlet_fraction=0.0, temperature=0.0)
        correct += sum(int(a) in optimal for a, (_, optimal) in zip(out.action, chunk))
    share = correct / len(positions)
    assert share >= 0.99, f"{correct}/{len(positions)} optimal"


def test_pure_mcts_never_loses_to_random(game):
    rng = np.random.default_rng(1)
    random_bot = RandomBot(np.random.default_rng(2))
    num_games = 100
    states = [game.new_initial_state() for _ in range(num_games)]
    mcts_player = np.arange(num_games) % 2  # colours alternate
    while True:
        live = [i for i, s in enumerate(states) if not s.is_terminal()]
        if not live:
            break
        to_search = [i for i in live if states[i].current_player() == mcts_player[i]]
        for i in live:
            if states[i].current_player() != mcts_player[i]:
                states[i].apply_action(random_bot.step(states[i]))
        to_search = [i for i in to_search if not states[i].is_terminal()]
        if to_search:
            out = search_states(game, [states[i] for i in to_search], num_simulations=1000,
                                rng=rng, dirichlet_fraction=0.0, temperature=0.0)
            for i, action in zip(to_search, out.action):
                states[i].apply_action(int(action))
    losses = sum(states[i].returns()[mcts_player[i]] < 0 for i in range(num_games))
    assert losses == 0
