"""Known-rules search on real games: batch independence, determinism, signs at terminal moves,
rollout mixing and custom rollout policies."""

import numpy as np
import pytest

import games
from engine import KnownRulesModel, MixedEvaluator, RolloutEvaluator, keep_subtree, puct_search, \
    search_states


class ObservationEvaluator:
    """A deterministic stand-in for a network: priors and value from the observation alone."""

    def __init__(self, num_actions, seed=0):
        self.w_policy = None
        self.num_actions = num_actions
        self.seed = seed

    def evaluate(self, pool, slots, rng):
        obs = pool.observations(slots).reshape(len(slots), -1)
        if self.w_policy is None:
            r = np.random.default_rng(self.seed)
            self.w_policy = r.normal(size=(obs.shape[1], self.num_actions))
            self.w_value = r.normal(size=obs.shape[1]) * 0.3
        return (obs @ self.w_policy).astype(np.float32), np.tanh(obs @ self.w_value)


@pytest.fixture(scope="module")
def connect4():
    return games.make("connect4")


def test_row_results_do_not_depend_on_other_rows(connect4):
    positions = [[], [3, 3, 3], [0, 1, 2, 3, 4, 5], [6, 6, 5, 5, 4]]
    states = [connect4.state_from_actions(p) for p in positions]
    evaluator = ObservationEvaluator(7)
    together = search_states(connect4, states, evaluator, num_simulations=60,
                             rng=np.random.default_rng(0), dirichlet_fraction=0.0,
                             temperature=0.0)
    for i, state in enumerate(states):
        alone = search_states(connect4, [state], evaluator, num_simulations=60,
                              rng=np.random.default_rng(0), dirichlet_fraction=0.0,
                              temperature=0.0)
        np.testing.assert_array_equal(alone.visit_counts[0], together.visit_counts[i])
        assert alone.root_value[0] == pytest.approx(together.root_value[i])


def test_same_seed_same_search_with_rollouts_and_noise(connect4):
    states = [connect4.state_from_actions([3, 2]) for _ in range(3)]

    def run():
        return search_states(connect4, states, num_simulations=100, rng=np.random.default_rng(9))

    a, b = run(), run()
    np.testing.assert_array_equal(a.visit_counts, b.visit_counts)
    np.testing.assert_array_equal(a.action, b.action)


def test_winning_move_found_and_valued_for_the_side_to_move(connect4):
    # Player 0 has three in column 0 (moves 0, 1 alternate): playing 0 again wins.
    state = connect4.state_from_actions([0, 1, 0, 1, 0, 1])
    out = search_states(connect4, [state], num_simulations=300, rng=np.random.default_rng(0),
                        dirichlet_fraction=0.0, temperature=0.0)
    assert out.action[0] == 0
    assert out.q_values[0, 0] == pytest.approx(1.0)  # a terminal win: reward 1, nothing after
    assert out.root_value[0] > 0.5
    tree = out.tree
    child = tree.children_index[0, 0, 0]
    assert tree.node_terminal[0, child]
    assert tree.children_discount[0, 0, 0] == 0.0
    # the opponent's non-winning replies are seen from the opponent's side: negative for it
    assert tree.children_discount[0, 0, 1] == -1.0


def test_must_block_or_lose(connect4):
    # Player 1 threatens column 6 (three stacked); player 0 (0, 2, 4 on the bottom row, no win
    # in one) must block at 6.
    state = connect4.state_from_actions([0, 6, 2, 6, 4, 6])
    out = search_states(connect4, [state], num_simulations=2000, rng=np.random.default_rng(0),
                        dirichlet_fraction=0.0, temperature=0.0)
    assert out.action[0] == 6


def test_rollout_mixing_endpoints(connect4):
    state = connect4.state_from_actions([3, 3])
    pool = connect4.new_pool(4)
    pool.set_state(0, state)
    slots = np.array([0], np.int64)
    network = ObservationEvaluator(7)
    rollouts = RolloutEvaluator(7, num_rollouts=8)
    logits_net, value_net = network.evaluate(pool, slots, None)
    _, value_pure_net = MixedEvaluator(network, rollouts, 0.0).evaluate(
        pool, slots, np.random.default_rng(0))
    assert value_pure_net[0] == pytest.approx(value_net[0])
    logits, value_rollout = MixedEvaluator(network, rollouts, 1.0).evaluate(
        pool, slots, np.random.default_rng(0))
    _, z = rollouts.evaluate(pool, slots, np.random.default_rng(0))
    assert value_rollout[0] == pytest.approx(z[0])
    np.testing.assert_array_equal(logits, logits_net)  # priors always come from the network
    _, half = MixedEvaluator(network, rollouts, 0.5).evaluate(pool, slots, np.random.default_rng(0))
    assert half[0] == pytest.approx(0.5 * value_net[0] + 0.5 * z[0])
    with pytest.raises(ValueError, match="lambda"):
        MixedEvaluator(network, rollouts, 1.5)


def test_custom_rollout_policy_is_used_and_scored_for_the_side_to_move():
    game = games.make("tictactoe")
    # X to move with two in a row (0, 1); a policy that always takes the lowest legal cell wins
    # at once for X: z = +1 for the side to move.
    state = game.state_from_actions([0, 3, 1, 4])
    pool = game.new_pool(1)
    pool.set_state(0, state)
    lowest = lambda legal, obs, rng: legal.argmax(axis=1)  # noqa: E731
    evaluator = RolloutEvaluator(9, policy=lowest, game=game)
    _, value = evaluator.evaluate(pool, np.array([0], np.int64), np.random.default_rng(0))
    assert value[0] == 1.0
    # O to move after X's 0, 1; the policy plays both sides: O 2, X 3, O 4, X 5, O 6, and O
    # completes the 2-4-6 diagonal.
    state = game.state_from_actions([0, 1])
    pool.set_state(0, state)
    _, value = evaluator.evaluate(pool, np.array([0], np.int64), np.random.default_rng(0))
    assert value[0] == 1.0  # O (to move) completes the 2-4-6 diagonal
    with pytest.raises(ValueError, match="game"):
        RolloutEvaluator(9, policy=lowest)


def test_subtree_reuse_with_known_rules_keeps_the_child_state(connect4):
    model = KnownRulesModel(connect4, 2, 201, RolloutEvaluator(7), np.random.default_rng(0))
    for row in range(2):
        model.set_root(row, connect4.state_from_actions([3]))
    out = puct_search(model, num_simulations=100, rng=np.random.default_rng(0), temperature=0.0,
                      dirichlet_fraction=0.0)
    kept = keep_subtree(out.tree, out.action, model, max_kept_nodes=100)
    for row in range(2):
        expected = connect4.state_from_actions([3, int(out.action[row])])
        assert model.root_state(row).history() == expected.history()
    more = puct_search(model, num_simulations=100, rng=np.random.default_rng(1), tree=kept,
                       temperature=0.0, dirichlet_fraction=0.0)
    assert (more.tree.node_visits[:, 0] >= 101).all()
