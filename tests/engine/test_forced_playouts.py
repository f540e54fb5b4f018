"""KataGo's forced playouts with policy target pruning (``puct_search(forced_playouts=k)``): every
root move gets at least sqrt(k P N) visits, and the policy target takes back the visits that
PUCT would not have given. By hand on a one-ply tree, then on tic-tac-toe with the solver."""

import math

import numpy as np
import pytest

import games
from engine import gumbel_search, puct_search, search_states
from engine.puct import pruned_visits
from tests.engine.fixtures import ExplicitTreeModel

PRIORS = [0.5, 0.3, 0.2]
SIMS = 200


def one_ply():
    """Three moves that end the game at once: 0 is worth 0.5 to the mover, 1 and 2 -0.5."""
    return {
        "root": {"value": 0.0, "logits": np.log(PRIORS).tolist(),
                 "edges": {0: ("t0", 0.5, 1.0), 1: ("t1", -0.5, 1.0), 2: ("t2", -0.5, 1.0)}},
        "t0": {}, "t1": {}, "t2": {},
    }


def run(**kwargs):
    return puct_search(ExplicitTreeModel(one_ply(), 3, capacity=SIMS + 1), num_simulations=SIMS,
                       rng=np.random.default_rng(0), dirichlet_fraction=0.0, **kwargs)


@pytest.mark.parametrize("leaves", [1, 16])
def test_every_root_move_gets_its_forced_visits(leaves):
    plain = run(leaves_per_step=leaves)
    forced = run(forced_playouts=2.0, leaves_per_step=leaves)
    owed = [math.sqrt(2.0 * p * (SIMS - 1)) for p in PRIORS]
    # Without forcing, PUCT gives the two bad moves about 4 and 2 visits, short of ~11 and ~9.
    assert all(plain.visit_counts[0, a] + 1 < owed[a] for a in (1, 2))
    # With it, each has (up to the last visit before the end) what it is owed.
    assert all(forced.visit_counts[0, a] + 1 >= owed[a] for a in range(3))
    assert forced.visit_counts[0].sum() == SIMS  # visit_counts stay the raw counts


@pytest.mark.parametrize("leaves", [1, 16])
def test_pruning_takes_back_the_forced_visits(leaves):
    plain = run(leaves_per_step=leaves)
    forced = run(forced_playouts=2.0, leaves_per_step=leaves)
    # The raw visits of the bad moves are inflated by forcing, the pruned target is not: it is
    # within a visit or two of what PUCT alone gives them.
    assert np.all(forced.visit_counts[0, 1:] >= plain.visit_counts[0, 1:] + 3)
    assert np.all(forced.policy[0, 1:] <= plain.policy[0, 1:] + 2.0 / SIMS)
    assert forced.policy[0].sum() == pytest.approx(1.0)
    assert np.argmax(forced.policy[0]) == 0


def test_pruned_edges_stay_below_the_best_edge_and_single_visits_go():
    out = run(forced_playouts=2.0)
    tree, prior = out.tree, np.array([PRIORS])
    pruned = pruned_visits(tree, prior, np.array([True]), 2.0, 1.25, 19652.0, False)[0]
    visits = out.visit_counts[0].astype(float)
    parent = tree.node_visits[0, 0]
    explore = (1.25 + math.log((parent + 19652.0 + 1) / 19652.0)) * math.sqrt(parent)
    q = np.nan_to_num(tree.child_q(0)[0])
    best = q[0] + explore * PRIORS[0] / (1 + visits[0])
    assert pruned[0] == visits[0]
    for a in (1, 2):
        kept = pruned[a]
        assert kept == 0 or kept > 1
        assert kept >= visits[a] - math.sqrt(2.0 * PRIORS[a] * (parent - 1)) - 1e-9
        if 0 < kept < visits[a]:  # pruned as far as the best edge's score allows, no further
            assert q[a] + explore * PRIORS[a] / (1 + kept) < best
            assert q[a] + explore * PRIORS[a] / kept >= best


def test_off_is_the_search_of_before_and_bad_values_are_refused():
    a, b = run(), run(forced_playouts=0.0)
    np.testing.assert_array_equal(a.visit_counts, b.visit_counts)
    np.testing.assert_array_equal(a.policy, b.policy)
    model = ExplicitTreeModel(one_ply(), 3)
    with pytest.raises(TypeError, match="forced_playouts"):  # a PUCT knob: not Gumbel's
        gumbel_search(model, num_simulations=8, rng=np.random.default_rng(0),
                      forced_playouts=2.0)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="forced_playouts must be"):
            puct_search(model, num_simulations=8, rng=np.random.default_rng(0), forced_playouts=bad)


def test_a_proven_win_is_still_the_whole_target():
    # X to move wins at once on 2 (X X . / O O . / . . .); every other move is not proven
    # lost, but the proven root keeps only its winning edges, forced visits or not.
    game = games.make("tictactoe")
    state = game.new_initial_state()
    for a in (0, 3, 1, 4):
        state.apply_action(a)
    out = search_states(game, [state], num_simulations=64, rng=np.random.default_rng(0),
                        forced_playouts=2.0, dirichlet_fraction=0.25, temperature=1.0)
    assert out.proven[0] == 1.0
    assert out.action[0] == 2
    assert out.policy[0, 2] == 1.0


def test_a_row_the_solver_narrows_leaves_the_other_rows_pruned():
    # Row 0 is proven won (its target keeps the winning edge), row 1 the empty board: row 1's
    # target is still its pruned visits, not its raw ones.
    game = games.make("tictactoe")
    won = game.new_initial_state()
    for a in (0, 3, 1, 4):
        won.apply_action(a)
    out = search_states(game, [won, game.new_initial_state()], num_simulations=200,
                        rng=np.random.default_rng(0), forced_playouts=2.0,
                        dirichlet_fraction=0.0)
    assert out.proven[0] == 1.0 and out.policy[0, 2] == 1.0
    prior = out.tree.children_prior[:, 0, :]
    pruned = pruned_visits(out.tree, prior, np.array([True, True]), 2.0, 1.25, 19652.0, False)[1]
    assert not np.array_equal(pruned, out.visit_counts[1])  # some visits were pruned
    np.testing.assert_allclose(out.policy[1], pruned / pruned.sum())
