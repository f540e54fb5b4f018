"""Gumbel's rescaling of the completed Q: per node (mctx, the default) a 1e-5 gap between two Q
values becomes a full unit and interior selection locks onto one child; fixed bounds
(``q_bounds=(-1, 1)``) keep the gap tiny. By hand on a four-leaf tree, then the tic-tac-toe
check with noisy leaf values (random rollouts) against minimax."""

import numpy as np
import pytest

import games
from engine import gumbel_search, search_states
from games.minimax import Minimax, reachable_states
from tests.engine.fixtures import ExplicitTreeModel

GUMBEL = dict(gumbel_scale=0.0, max_considered_actions=2)


def trap():
    """P0 moves A (0) or B (1). B ends the game at once, a hair worse than a draw for P0
    (-0.001). After A, P1 replies r0 (prior 0.6: ends the game, worth 1e-5 to P1) or r1 (prior
    0.4: P1 wins). Minimax: B; A loses to r1."""
    return {
        "root": {"value": 0.0, "edges": {0: ("NA", 0.0, -1.0), 1: ("tB", -0.001, 1.0)}},
        "NA": {"value": 0.0, "logits": [np.log(0.6), np.log(0.4)],
               "edges": {0: ("t0", 1e-5, -1.0), 1: ("t1", 1.0, -1.0)}},
        "tB": {}, "t0": {}, "t1": {},
    }


def test_per_node_rescaling_locks_onto_a_hair_and_fixed_bounds_do_not():
    # Per node: once r0 is visited its Q (1e-5) tops v_mix (5e-6), is rescaled to 1 against 0,
    # sigma = 51 makes pi'(r1) ~ e^-51, and r1 is never visited: A looks worth -1e-5 > -0.001.
    # Fixed bounds: the gap is 51 * 2.5e-6 in logits, pi' stays the prior, r1 is visited
    # second and A is seen to lose.
    for bounds, action, r1_visited in ((None, 0, False), ((-1.0, 1.0), 1, True)):
        out = gumbel_search(ExplicitTreeModel(trap(), 2), num_simulations=16,
                            rng=np.random.default_rng(0), q_bounds=bounds, **GUMBEL)
        tree = out.tree
        node_a = tree.children_index[0, 0, 0]
        assert out.visit_counts[0].tolist() == [8, 8]
        assert (tree.children_index[0, node_a, 1] >= 0) == r1_visited, bounds
        assert out.action[0] == action, bounds
        assert np.argmax(out.policy[0]) == action


def test_q_bounds_default_is_the_rescaling_of_before_and_bad_bounds_are_refused():
    model = ExplicitTreeModel(trap(), 2)
    a = gumbel_search(model, num_simulations=16, rng=np.random.default_rng(0), **GUMBEL)
    b = gumbel_search(ExplicitTreeModel(trap(), 2), num_simulations=16,
                      rng=np.random.default_rng(0), q_bounds=None, **GUMBEL)
    np.testing.assert_array_equal(a.policy, b.policy)
    for bad in ((1.0, -1.0), (0.0, 0.0), (0.0, np.inf), (1.0,), "ab"):
        with pytest.raises(ValueError, match="q_bounds"):
            gumbel_search(model, num_simulations=4, rng=np.random.default_rng(0), q_bounds=bad,
                          **GUMBEL)


def losing_moves_chosen(game, positions, oracle, **kwargs) -> int:
    out = search_states(game, [s for s, _ in positions], rng=np.random.default_rng(0),
                        gumbel=True, **kwargs)
    return sum(oracle.action_value(s, int(a), s.current_player()) == -1.0
               for a, (s, _) in zip(out.action, positions))


def test_tictactoe_with_rollouts_fixed_bounds_choose_fewer_losing_moves():
    # Pure MCTS (one random rollout per leaf), positions where a move can be wrong; the solver
    # off, as the check was first made.
    game = games.make("tictactoe")
    oracle = Minimax()
    positions = [(s, oracle.optimal_actions(s)) for s in reachable_states(game)]
    positions = [(s, o) for s, o in positions if len(o) < len(s.legal_actions())][:300]
    per_node = losing_moves_chosen(game, positions, oracle, num_simulations=400, solver=False)
    fixed = losing_moves_chosen(game, positions, oracle, num_simulations=400, solver=False,
                                q_bounds=(-1.0, 1.0))
    assert per_node >= 8 and 3 * fixed <= per_node, (per_node, fixed)  # measured: 10 and 2
