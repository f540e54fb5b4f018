"""Search on hand-built worlds: hand-computed visits and values, signs, masks, terminals,
Gumbel, determinism, batch independence, subtree reuse."""

import numpy as np
import pytest

from engine import considered_visit_schedule, gumbel_search, keep_subtree, masked_softmax, \
    puct_search
from tests.engine.fixtures import ExplicitTreeModel, bandit, three_move_game

PLAIN = dict(pb_c_base=None, pb_c_init=1.0, dirichlet_fraction=0.0, temperature=0.0)


def test_bandit_hand_computed_visits_and_value():
    # Sim 1: tie -> arm 0 (Q 1). Sim 2: arm0 1+0.5*sqrt2/2=1.354 > arm1 fpu 0.5+0.707.
    # Sim 3: arm0 1+0.5*sqrt3/3=1.289 < arm1 0.667+0.866. Sim 4: arm0 1.333 > arm1 0+0.5.
    # Root mean of (0, 1, 1, 0, 1) = 0.6.
    model = ExplicitTreeModel(bandit(), 2)
    out = puct_search(model, num_simulations=4, rng=np.random.default_rng(0), min_max_q=False,
                      **PLAIN)
    assert out.visit_counts.tolist() == [[3, 1]]
    assert out.root_value[0] == pytest.approx(0.6)
    assert out.q_values[0].tolist() == [1.0, 0.0]
    assert out.action[0] == 0


def test_three_move_game_hand_computed():
    # Sims: L (expand, v 0), R (terminal draw), L-l (P0 wins: L's mean -0.5), L-r.
    model = ExplicitTreeModel(three_move_game(), 2)
    out = puct_search(model, num_simulations=4, rng=np.random.default_rng(0), **PLAIN)
    assert out.visit_counts.tolist() == [[3, 1]]
    assert out.root_value[0] == pytest.approx(0.0)
    tree = out.tree
    node_l = tree.children_index[0, 0, 0]
    assert tree.node_visits[0, node_l] == 3
    assert tree.node_value[0, node_l] == pytest.approx(0.0)  # mean of 0, -1, +1 for player 1
    # Edge values in each mover's point of view: player 1 gets -1 for l and +1 for r.
    assert tree.children_reward[0, node_l].tolist() == [-1.0, 1.0]


def test_three_move_game_converges_to_minimax():
    model = ExplicitTreeModel(three_move_game(), 2)
    out = puct_search(model, num_simulations=400, rng=np.random.default_rng(0),
                      dirichlet_fraction=0.0, temperature=0.0)
    assert out.action[0] == 1  # R, the draw
    assert out.visit_counts[0, 1] > 0.8 * 400
    assert abs(out.root_value[0]) < 0.1
    assert out.q_values[0, 0] < -0.5  # L loses to r


def test_signs_single_agent_discount():
    # root -a-> a -b-> terminal, reward 1 on each edge, discount 0.5 on the first.
    # Sims: expand a (v 0); expand b (a's mean (0+1)/2); revisit b (a's mean 2/3).
    # Q(root, a) = 1 + 0.5 * 2/3.
    nodes = {"root": {"edges": {0: ("a", 1.0, 0.5)}},
             "a": {"value": 0.0, "edges": {0: ("b", 1.0, 0.5)}},
             "b": {}}
    model = ExplicitTreeModel(nodes, 1, values_bounded=False)
    out = puct_search(model, num_simulations=3, rng=np.random.default_rng(0), **PLAIN)
    assert out.q_values[0, 0] == pytest.approx(1.0 + 0.5 * 2 / 3)
    a = out.tree.children_index[0, 0, 0]
    assert out.tree.node_value[0, a] == pytest.approx(2 / 3)
    # Root: its own value 0, then 1, 1.5, 1.5.
    assert out.root_value[0] == pytest.approx((0 + 1 + 1.5 + 1.5) / 4)


def test_masks_illegal_actions_never_visited_even_with_huge_logits():
    nodes = {"root": {"value": 0.0, "logits": [100.0, 0.0, 0.0], "legal": [False, True, True],
                      "edges": {1: ("x", 0.0, 1.0), 2: ("y", 1.0, 1.0)}},
             "x": {}, "y": {}}
    model = ExplicitTreeModel(nodes, 3, values_bounded=False)
    for search in (puct_search, gumbel_search):
        out = search(model, num_simulations=30, rng=np.random.default_rng(1))
        assert out.visit_counts[0, 0] == 0
        assert out.policy[0, 0] == 0.0
        assert out.action[0] in (1, 2)
        assert np.isfinite(out.policy).all()


def test_masked_softmax_no_legal_action_gives_no_nan():
    p = masked_softmax(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[False, False], [True, False]]))
    assert np.isfinite(p).all()
    assert p[1].tolist() == [1.0, 0.0]


def test_terminal_nodes_are_not_expanded_past_the_end():
    model = ExplicitTreeModel(bandit(), 2)
    out = puct_search(model, num_simulations=50, rng=np.random.default_rng(0), **PLAIN)
    # Only the two arms are ever created; every other simulation revisits a terminal node.
    assert model.steps == 2
    assert out.tree.num_nodes[0] == 3
    assert out.visit_counts.sum() == 50
    assert out.tree.node_value[0, 1] == 0.0 and out.tree.node_value[0, 2] == 0.0


def test_terminal_root_gives_no_action():
    nodes = {"root": {"value": 0.0, "legal": [False, False]}}
    model = ExplicitTreeModel(nodes, 2)
    out = puct_search(model, num_simulations=5, rng=np.random.default_rng(0))
    assert out.action[0] == -1
    assert out.visit_counts.sum() == 0
    assert np.isfinite(out.policy).all()


def test_temperature_zero_plays_most_visited_and_one_samples():
    model = ExplicitTreeModel(three_move_game(), 2, batch_size=64)
    out = puct_search(model, num_simulations=40, rng=np.random.default_rng(0),
                      dirichlet_fraction=0.0, temperature=1.0)
    assert set(out.action.tolist()) == {0, 1}  # both moves get drawn over 64 rows
    np.testing.assert_allclose(out.action_policy, out.policy)
    greedy = puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=40,
                         rng=np.random.default_rng(0), dirichlet_fraction=0.0, temperature=0.0)
    assert greedy.action[0] == np.argmax(greedy.visit_counts[0])


def test_dirichlet_noise_changes_visits_but_keeps_masks():
    nodes = {"root": {"value": 0.0, "legal": [True] * 4 + [False],
                      "edges": {a: (f"t{a}", 0.0, 1.0) for a in range(4)}}}
    nodes.update({f"t{a}": {} for a in range(4)})
    model = ExplicitTreeModel(nodes, 5, batch_size=8, values_bounded=False)
    out = puct_search(model, num_simulations=20, rng=np.random.default_rng(0), dirichlet_alpha=0.3,
                      dirichlet_fraction=0.9, temperature=0.0)
    assert out.visit_counts[:, 4].sum() == 0
    assert len({tuple(v) for v in out.visit_counts.tolist()}) > 1  # rows got different noise


def test_same_seed_same_result_and_batch_independence():
    def run(batch, seed):
        model = ExplicitTreeModel(three_move_game(), 2, batch_size=batch)
        return puct_search(model, num_simulations=30, rng=np.random.default_rng(seed),
                           dirichlet_fraction=0.25, temperature=1.0)

    a, b = run(4, 7), run(4, 7)
    np.testing.assert_array_equal(a.visit_counts, b.visit_counts)
    np.testing.assert_array_equal(a.action, b.action)
    # Same world in every row: a row's search (without noise) does not depend on the others.
    model = ExplicitTreeModel(three_move_game(), 2, batch_size=5)
    out = puct_search(model, num_simulations=30, rng=np.random.default_rng(0), **PLAIN)
    assert (out.visit_counts == out.visit_counts[0]).all()


def test_gumbel_schedule_sequential_halving():
    schedule = considered_visit_schedule(4, 16)
    assert len(schedule) == 16
    assert schedule[:4] == (0, 0, 0, 0)  # each considered action once first
    # 4 actions -> 2 phases of 8 sims: 2 rounds of 4, then the best 2 get 4 more each.
    assert schedule == (0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5)
    assert considered_visit_schedule(1, 3) == (0, 1, 2)


def test_gumbel_finds_the_good_arm_and_improved_policy():
    nodes = {"root": {"value": 0.0, "edges": {a: (f"t{a}", float(a == 5), 1.0) for a in range(8)}}}
    nodes.update({f"t{a}": {} for a in range(8)})
    model = ExplicitTreeModel(nodes, 8, batch_size=16, values_bounded=False)
    out = gumbel_search(model, num_simulations=16, rng=np.random.default_rng(3),
                        max_considered_actions=8)
    assert (out.action == 5).all()
    assert (out.policy.argmax(axis=1) == 5).all()
    np.testing.assert_allclose(out.policy.sum(axis=1), 1.0)
    assert (out.visit_counts.sum(axis=1) == 16).all()


@pytest.mark.parametrize("q_bounds, c_scale", [((-1.0, 1.0), 1.0), (None, 1.0), (None, 0.1)])
def test_gumbel_policy_target_is_the_completed_q_improved_policy(q_bounds, c_scale):
    """Gumbel MuZero's policy target, recomputed here from its definition: softmax(logits +
    sigma(completed Q)), sigma(q) = (c_visit + max N) * c_scale * q; an unvisited action's Q is
    v_mix, the root's value mixed with the prior-weighted Q of the visited ones; Q rescaled by
    the fixed bounds, or by the node's own min and max."""
    logits = np.array([0.5, 0.0, -0.5])
    rewards = np.array([0.1, -0.2, 0.3])
    raw_value = 0.2
    nodes = {"root": {"value": raw_value, "logits": list(logits),
                      "edges": {a: (f"t{a}", float(rewards[a]), 1.0) for a in range(3)}}}
    nodes.update({f"t{a}": {} for a in range(3)})  # terminal: Q = the reward
    model = ExplicitTreeModel(nodes, 3, batch_size=32, values_bounded=False)
    out = gumbel_search(model, num_simulations=2, rng=np.random.default_rng(0),
                        max_considered_actions=3, q_bounds=q_bounds, c_scale=c_scale)
    prior = np.exp(logits) / np.exp(logits).sum()
    unvisited_seen = set()
    for row in range(32):
        visits = out.visit_counts[row]
        visited = visits > 0
        unvisited_seen.update(np.flatnonzero(~visited).tolist())
        v_mix = (raw_value + visits.sum() * (prior[visited] * rewards[visited]).sum()
                 / prior[visited].sum()) / (1 + visits.sum())
        completed = np.where(visited, rewards, v_mix)
        if q_bounds is None:
            scaled = (completed - completed.min()) / (completed.max() - completed.min())
        else:
            scaled = (np.clip(completed, -1, 1) + 1) / 2
        improved = np.log(prior) + (50.0 + visits.max()) * c_scale * scaled
        expected = np.exp(improved - improved.max())
        np.testing.assert_allclose(out.policy[row], expected / expected.sum(), rtol=1e-6,
                                   atol=1e-9)
    assert len(unvisited_seen) >= 2  # the Gumbel draws left different actions unvisited


def a_tree_wider_than_its_root() -> dict:
    """Two root moves of equal prior: a0 leads to a node whose one likely move is worth 3, a1
    ends the game at once with reward 0; the tree's Q range is wider than the root's gap."""
    return {"root": {"value": 0.0, "logits": [0.0, 0.0],
                     "edges": {0: ("m", 0.0, 1.0), 1: ("t1", 0.0, 1.0)}},
            "m": {"value": 0.1, "logits": [0.0, -30.0], "edges": {0: ("u", 3.0, 1.0),
                                                                 1: ("w", 0.0, 1.0)}},
            "t1": {}, "u": {}, "w": {}}


def test_gumbel_tree_bounds_widen_a_nodes_rescaling_to_the_trees_range():
    """q_bounds="tree": the root's completed Q is rescaled over its own values widened to the
    min and max Q the search backed up anywhere in the tree (MuZero's MinMaxStats), so a gap
    between two root moves counts against a larger gap below them; per node it is a full unit."""
    nodes = a_tree_wider_than_its_root()
    policies = {}
    for q_bounds in (None, "tree"):
        model = ExplicitTreeModel(nodes, 2, batch_size=8, values_bounded=False)
        out = gumbel_search(model, num_simulations=4, rng=np.random.default_rng(0),
                            max_considered_actions=2, q_bounds=q_bounds, c_scale=0.1)
        q = out.q_values
        assert np.isfinite(q).all()  # both root moves visited
        assert (q[:, 0] > q[:, 1]).all()
        if q_bounds is None:
            scaled = (q - q.min(axis=1, keepdims=True)) / np.ptp(q, axis=1, keepdims=True)
        else:
            lo = np.minimum(q.min(axis=1), out.tree.q_min_max[:, 0])[:, None]
            hi = np.maximum(q.max(axis=1), out.tree.q_min_max[:, 1])[:, None]
            assert (hi[:, 0] >= 3.0).all() and (q.max(axis=1) < 3.0).all()  # the tree is wider
            scaled = (q - lo) / (hi - lo)
        sigma = (50.0 + out.visit_counts.max(axis=1, keepdims=True)) * 0.1
        improved = np.log(0.5) + sigma * scaled
        expected = np.exp(improved - improved.max(axis=1, keepdims=True))
        np.testing.assert_allclose(out.policy, expected / expected.sum(axis=1, keepdims=True),
                                   rtol=1e-6, atol=1e-9)
        policies[q_bounds] = out.policy
    # Per node the better move takes all the mass; against the tree's range less of it.
    assert (policies[None][:, 0] > 0.99).all()
    assert (policies["tree"][:, 0] < 0.97).all()


def test_gumbel_target_q_bounds_rescale_the_policy_target_alone():
    """target_q_bounds: the search descends, halves and picks its move over the tree's range,
    and its policy target rescales the same completed Q over the root's own min and max."""
    nodes = a_tree_wider_than_its_root()

    def search(**bounds):
        model = ExplicitTreeModel(nodes, 2, batch_size=8, values_bounded=False)
        return gumbel_search(model, num_simulations=4, rng=np.random.default_rng(0),
                             max_considered_actions=2, c_scale=0.1, **bounds)

    tree, mixed = search(q_bounds="tree"), search(q_bounds="tree", target_q_bounds=None)
    assert search(q_bounds="tree", target_q_bounds="same").policy.tolist() == tree.policy.tolist()
    # The same search: its visits, values and moves are the tree's range's ...
    np.testing.assert_array_equal(mixed.visit_counts, tree.visit_counts)
    np.testing.assert_array_equal(mixed.action, tree.action)
    np.testing.assert_array_equal(mixed.q_values, tree.q_values)
    # ... and its target is the per-node rescaling of those Q values.
    q = mixed.q_values
    scaled = (q - q.min(axis=1, keepdims=True)) / np.ptp(q, axis=1, keepdims=True)
    improved = np.log(0.5) + (50.0 + mixed.visit_counts.max(axis=1, keepdims=True)) * 0.1 * scaled
    expected = np.exp(improved - improved.max(axis=1, keepdims=True))
    np.testing.assert_allclose(mixed.policy, expected / expected.sum(axis=1, keepdims=True),
                               rtol=1e-6, atol=1e-9)
    assert (mixed.policy[:, 0] > 0.99).all() and (tree.policy[:, 0] < 0.97).all()
    with pytest.raises(ValueError, match="q_bounds must be None"):
        search(q_bounds="tree", target_q_bounds="global")


def test_gumbel_q_bounds_refuses_an_unknown_mode():
    model = ExplicitTreeModel(three_move_game(), 2)
    with pytest.raises(ValueError, match="q_bounds must be None, \"tree\" or a pair"):
        gumbel_search(model, num_simulations=4, rng=np.random.default_rng(0), q_bounds="global")


def test_keep_subtree_reroots_the_chosen_child():
    model = ExplicitTreeModel(three_move_game(), 2, batch_size=2)
    out = puct_search(model, num_simulations=20, rng=np.random.default_rng(0), node_capacity=64,
                      **PLAIN)
    tree = out.tree
    l_node = tree.children_index[0, 0, 0]
    l_visits = tree.node_visits[0, l_node]
    l_value = tree.node_value[0, l_node]
    l_children_visits = tree.child_visits(l_node)[0].copy()
    kept = keep_subtree(tree, np.array([0, 1]), model, max_kept_nodes=40)
    # Row 0 keeps L's subtree at node 0; row 1 chose the terminal R: one terminal node kept.
    assert kept.node_visits[0, 0] == l_visits
    assert kept.node_value[0, 0] == pytest.approx(l_value)
    assert kept.child_visits(0)[0].tolist() == l_children_visits.tolist()
    assert model.where[0, 0] == "L"
    assert kept.num_nodes[0] == 1 + (l_children_visits > 0).sum()
    assert kept.node_terminal[1, 0]
    # The next search continues from the kept statistics.
    more = puct_search(model, num_simulations=5, rng=np.random.default_rng(0), tree=kept, **PLAIN)
    assert more.visit_counts[0].sum() == l_visits - 1 + 5


def test_keep_subtree_drops_rows_that_do_not_fit():
    model = ExplicitTreeModel(three_move_game(), 2)
    out = puct_search(model, num_simulations=20, rng=np.random.default_rng(0), node_capacity=64,
                      **PLAIN)
    kept = keep_subtree(out.tree, np.array([0]), model, max_kept_nodes=1)
    assert kept.num_nodes[0] == 0  # evaluated afresh next time


def test_bad_arguments():
    model = ExplicitTreeModel(bandit(), 2)
    with pytest.raises(ValueError, match="num_simulations"):
        puct_search(model, num_simulations=0, rng=np.random.default_rng(0))
