"""Leaf batching inside one tree (``leaves_per_step``): L = 1 is today's search exactly; with
L > 1 every tree still gets its simulations, no leaf is evaluated twice in a step, the model is
called with up to L leaves per tree, and the search still finds the right moves."""

import numpy as np
import pytest

import games
from engine import KnownRulesModel, RolloutEvaluator, gumbel_search, puct_search, search_states
from games.minimax import Minimax, reachable_states
from tests.engine.fixtures import ExplicitTreeModel, three_move_game

ANALYSIS = dict(dirichlet_fraction=0.0, temperature=0.0)


class RecordingModel:
    """A KnownRulesModel that records every step's edges."""

    def __init__(self, inner):
        self.inner = inner
        self.calls = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def step(self, rows, nodes, actions, children):
        self.calls.append((np.array(rows), np.array(nodes), np.array(actions),
                           np.array(children)))
        return self.inner.step(rows, nodes, actions, children)


def _connect4_model(moves_per_row, sims, seed=0):
    game = games.make("connect4")
    model = KnownRulesModel(game, len(moves_per_row), sims + 1,
                            RolloutEvaluator(game.num_actions), np.random.default_rng(seed))
    for row, moves in enumerate(moves_per_row):
        model.set_root(row, game.state_from_actions(moves))
    return RecordingModel(model)


def test_one_leaf_per_step_is_the_search_of_before():
    # (leaves_per_step is PUCT's knob: Gumbel search is always one leaf per step)
    a = puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=50,
                    rng=np.random.default_rng(0), **ANALYSIS)
    b = puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=50,
                    rng=np.random.default_rng(0), leaves_per_step=1, **ANALYSIS)
    np.testing.assert_array_equal(a.visit_counts, b.visit_counts)
    np.testing.assert_array_equal(a.root_value, b.root_value)


@pytest.mark.parametrize("leaves", [2, 8, 32])
def test_many_leaves_per_step_keep_the_count_and_never_evaluate_a_leaf_twice(leaves):
    sims = 200
    model = _connect4_model([[], [3], [3, 3, 2]], sims)
    out = puct_search(model, num_simulations=sims, rng=np.random.default_rng(0),
                      leaves_per_step=leaves, **ANALYSIS)
    np.testing.assert_array_equal(out.visit_counts.sum(axis=1), [sims] * 3)
    np.testing.assert_array_equal(out.tree.node_visits[:, 0], sims + 1)
    assert (out.tree.num_nodes <= sims + 1).all()  # a new node per simulation, or a terminal
    seen = set()
    for rows, nodes, actions, children in model.calls:
        edges = set(zip(rows.tolist(), nodes.tolist(), actions.tolist()))
        assert len(edges) == len(rows)  # no edge twice in one call
        new = set(zip(rows.tolist(), children.tolist()))
        assert not new & seen  # no leaf evaluated twice
        seen |= new
        assert np.bincount(rows, minlength=3).max() <= leaves
    assert len(seen) == int((out.tree.num_nodes - 1).sum())  # every new node evaluated once
    # the calls batch several leaves per tree: far fewer calls than simulations
    assert len(model.calls) < sims / min(leaves, 4) + 10
    assert max(np.bincount(c[0]).max() for c in model.calls) > 1


def test_many_leaves_per_step_still_find_the_best_moves():
    game = games.make("tictactoe")
    oracle = Minimax()
    positions = [(s, oracle.optimal_actions(s)) for s in reachable_states(game)]
    positions = [(s, o) for s, o in positions if len(o) < len(s.legal_actions())][:300]
    shares = {}
    for leaves in (1, 16):
        out = search_states(game, [s for s, _ in positions], num_simulations=400,
                            rng=np.random.default_rng(0), leaves_per_step=leaves, **ANALYSIS)
        shares[leaves] = np.mean([int(a) in o for a, (_, o) in zip(out.action, positions)])
    assert shares[16] >= 0.95 and shares[16] >= shares[1] - 0.03, shares


def test_a_three_move_game_still_converges_to_minimax_with_virtual_loss():
    out = puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=400,
                      rng=np.random.default_rng(0), leaves_per_step=8, **ANALYSIS)
    assert out.action[0] == 1 and abs(out.root_value[0]) < 0.15


def test_bad_leaves_per_step():
    model = ExplicitTreeModel(three_move_game(), 2)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="leaves_per_step"):
            puct_search(model, num_simulations=4, rng=np.random.default_rng(0), leaves_per_step=bad)
    with pytest.raises(TypeError, match="leaves_per_step"):  # a PUCT knob: not Gumbel's
        gumbel_search(model, num_simulations=4, rng=np.random.default_rng(0),
                      leaves_per_step=4)
