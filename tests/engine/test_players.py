"""Players: every move chooser has the one Player protocol, returns legal moves for a batch, and
a search player's batch of one agrees with its batched result."""

import numpy as np
import pytest

import games
from engine import Player, RandomPlayer, SearchPlayer, SearchOutput
from games.minimax import MinimaxPlayer


class ObservationEvaluator:
    """A deterministic stand-in for a network: priors and value from the observation alone."""

    def __init__(self, game, seed=0):
        size = int(np.prod(game.observation_shape))
        r = np.random.default_rng(seed)
        self.w_policy = r.normal(size=(size, game.num_actions))
        self.w_value = r.normal(size=size) * 0.3

    def evaluate(self, pool, slots, rng):
        obs = pool.observations(slots).reshape(len(slots), -1)
        return (obs @ self.w_policy).astype(np.float32), np.tanh(obs @ self.w_value)


@pytest.fixture(scope="module")
def tictactoe():
    return games.make("tictactoe")


@pytest.fixture(scope="module")
def positions(tictactoe):
    lines = [[], [4], [0, 4], [0, 1, 3], [4, 0, 8, 2], [0, 4, 8, 2, 6]]
    return [tictactoe.state_from_actions(moves) for moves in lines]


def all_players(game):
    return [RandomPlayer(), MinimaxPlayer(),
            SearchPlayer(game, None, 50, name="mcts"),
            SearchPlayer(game, ObservationEvaluator(game), 20, name="net")]


def test_every_player_has_the_protocol_and_plays_legal_moves(tictactoe, positions):
    before = [s.history() for s in positions]
    for player in all_players(tictactoe):
        assert isinstance(player, Player), type(player).__name__
        assert isinstance(player.name, str)
        actions = player.choose(positions, np.random.default_rng(0))
        assert isinstance(actions, np.ndarray) and actions.dtype == np.int64
        assert actions.shape == (len(positions),)
        for state, action in zip(positions, actions):
            assert state.legal_actions_mask()[action], (player.name, state.history(), action)
        assert [s.history() for s in positions] == before  # the states are not modified


def test_things_without_choose_or_name_are_not_players():
    class NoName:
        def choose(self, states, rng):
            return np.zeros(len(states), np.int64)

    assert not isinstance(NoName(), Player)
    assert not isinstance(object(), Player)


def test_same_seed_same_moves(tictactoe, positions):
    for player in all_players(tictactoe):
        a = player.choose(positions, np.random.default_rng(5))
        b = player.choose(positions, np.random.default_rng(5))
        np.testing.assert_array_equal(a, b)


def test_search_player_batch_of_one_equals_the_batch(tictactoe, positions):
    # A deterministic evaluator, no noise, temperature 0: each row's search is independent of
    # the other rows and of the random stream.
    player = SearchPlayer(tictactoe, ObservationEvaluator(tictactoe), 40)
    together = player.choose(positions, np.random.default_rng(0))
    alone = [player.choose([state], np.random.default_rng(0))[0] for state in positions]
    np.testing.assert_array_equal(together, alone)


def test_search_player_search_is_what_choose_plays(tictactoe, positions):
    player = SearchPlayer(tictactoe, None, 30, name="mcts")
    out = player.search(positions, np.random.default_rng(3))
    assert isinstance(out, SearchOutput)
    assert out.visit_counts.shape == (len(positions), tictactoe.num_actions)
    assert (out.visit_counts.sum(axis=1) == 30).all()
    np.testing.assert_array_equal(out.action, player.choose(positions, np.random.default_rng(3)))


def test_search_player_defaults_and_knobs(tictactoe):
    from engine import RolloutEvaluator

    pure = SearchPlayer(tictactoe, None, 10)
    assert isinstance(pure.evaluator, RolloutEvaluator)  # no evaluator: random rollouts
    assert pure.search_kwargs == {"dirichlet_fraction": 0.0, "temperature": 0.0}
    noisy = SearchPlayer(tictactoe, None, 10, dirichlet_fraction=0.25, gumbel=True)
    assert noisy.search_kwargs == {"dirichlet_fraction": 0.25, "temperature": 0.0, "gumbel": True}
    assert pure.choose([], np.random.default_rng(0)).shape == (0,)
