"""Pure MCTS (random rollouts) on tic-tac-toe against the minimax oracle, and against random play."""

import numpy as np
import pytest

import games
from engine import RandomPlayer, SearchPlayer, search_states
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
    random_rng = np.random.default_rng(2)
    mcts, random_player = SearchPlayer(game, None, 1000, name="mcts"), RandomPlayer()
    num_games = 100
    states = [game.new_initial_state() for _ in range(num_games)]
    mcts_player = np.arange(num_games) % 2  # colours alternate
    while True:
        live = [i for i, s in enumerate(states) if not s.is_terminal()]
        if not live:
            break
        to_search = [i for i in live if states[i].current_player() == mcts_player[i]]
        at_random = [i for i in live if states[i].current_player() != mcts_player[i]]
        for i, action in zip(at_random, random_player.choose([states[i] for i in at_random],
                                                             random_rng)):
            states[i].apply_action(int(action))
        to_search = [i for i in to_search if not states[i].is_terminal()]
        if to_search:
            for i, action in zip(to_search, mcts.choose([states[i] for i in to_search], rng)):
                states[i].apply_action(int(action))
    losses = sum(states[i].returns()[mcts_player[i]] < 0 for i in range(num_games))
    assert losses == 0
