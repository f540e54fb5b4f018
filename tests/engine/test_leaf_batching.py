"""Leaf batching inside one tree (``leaves_per_step``): L = 1 is today's search exactly; with
L > 1 every tree still gets its simulations, no leaf is evaluated twice in a step, the model is
called with up to L leaves per tree, and the search still finds the right moves. Gumbel's
rounds in one call (``batch_rounds``): the same tree where no phase drops an action, one call
per round of sequential halving, the right moves."""

import numpy as np
import pytest

import games
from engine import KnownRulesModel, RolloutEvaluator, RootOutput, StepOutput, \
    considered_visit_schedule, gumbel_search, puct_search, search_states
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


def _tictactoe_positions_with_a_wrong_move(count):
    """Tic-tac-toe and the first ``count`` reachable positions where some legal move is not
    minimax-optimal, each with its optimal moves."""
    game = games.make("tictactoe")
    oracle = Minimax()
    positions = [(s, oracle.optimal_actions(s)) for s in reachable_states(game)]
    return game, [(s, o) for s, o in positions if len(o) < len(s.legal_actions())][:count]


def test_many_leaves_per_step_still_find_the_best_moves():
    game, positions = _tictactoe_positions_with_a_wrong_move(300)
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


# --- Gumbel: a round of sequential halving per model call (batch_rounds) ---------------------

class PathModel:
    """A learned-model-shaped SearchModel (rewards on edges, a discount, no terminals) whose
    rewards, values and priors are fixed functions of each node's action path, so the tree it
    grows does not depend on the order its leaves are evaluated in; it records its calls."""

    def __init__(self, batch_size, num_actions, capacity):
        self.batch_size, self.num_actions, self.node_capacity = batch_size, num_actions, capacity
        self.values_bounded = False
        self.path = np.zeros((batch_size, capacity), np.int64)  # the path's code, per node
        self.calls = []

    def _draw(self, code, salt):  # a fixed pseudo-random number in (-1, 1) per code and salt
        return np.modf(np.sin(code * 12.9898 + salt * 78.233) * 43758.5453)[0]

    def _priors(self, code):
        return np.stack([self._draw(code, 3 + a) for a in range(self.num_actions)], axis=-1)

    def root(self, rows):
        self.path[rows, 0] = np.asarray(rows) + 1
        code = self.path[rows, 0].astype(np.float64)
        return RootOutput(prior_logits=self._priors(code), value=self._draw(code, 1),
                          legal_mask=np.ones((len(rows), self.num_actions), bool))

    def step(self, rows, nodes, actions, children):
        self.calls.append((np.array(rows), np.array(children)))
        code = self.path[rows, nodes] * (self.num_actions + 1) + actions + 1
        self.path[rows, children] = code
        code = code.astype(np.float64)
        return StepOutput(reward=0.5 * self._draw(code, 2), discount=np.full(len(rows), 0.9),
                          prior_logits=self._priors(code), value=self._draw(code, 1))


def _gumbel(model, batch_rounds, **knobs):
    return gumbel_search(model, rng=np.random.default_rng(3), batch_rounds=batch_rounds, **knobs)


@pytest.mark.parametrize("q_bounds", [None, (-1.0, 1.0)])
def test_rounds_in_one_call_are_the_search_one_by_one_where_no_phase_drops_an_action(q_bounds):
    # Two considered actions: every round visits both, so no pick depends on another's backup.
    knobs = dict(num_simulations=24, max_considered_actions=2, q_bounds=q_bounds)
    one, rounds = (_gumbel(PathModel(6, 4, 25), batch, **knobs) for batch in (False, True))
    np.testing.assert_array_equal(one.visit_counts, rounds.visit_counts)
    np.testing.assert_array_equal(one.action, rounds.action)
    np.testing.assert_allclose(one.q_values, rounds.q_values, rtol=1e-12)
    np.testing.assert_allclose(one.policy, rounds.policy, rtol=1e-12)
    np.testing.assert_allclose(one.root_value, rounds.root_value, rtol=1e-12)


def test_rounds_make_one_call_per_round_and_evaluate_every_leaf_once():
    sims, m = 16, 5
    model = PathModel(4, m, sims + 1)
    out = _gumbel(model, True, num_simulations=sims, max_considered_actions=m)
    np.testing.assert_array_equal(out.visit_counts.sum(axis=1), [sims] * 4)
    schedule = considered_visit_schedule(m, sims)
    rounds = 1 + sum(a != b for a, b in zip(schedule, schedule[1:]))
    assert len(model.calls) == rounds == 7  # 5 + 2 x 5 + 1: one call of 5 leaves a row, then 2s, 1
    first_rows, first_children = model.calls[0]
    np.testing.assert_array_equal(np.bincount(first_rows), [m] * 4)  # every considered action
    seen = set()
    for rows, children in model.calls:
        new = set(zip(rows.tolist(), children.tolist()))
        assert len(new) == len(rows) and not new & seen
        seen |= new
    assert len(seen) == int((out.tree.num_nodes - 1).sum())


def test_rounds_in_one_call_still_find_the_best_moves():
    game, positions = _tictactoe_positions_with_a_wrong_move(200)
    shares = {}
    for batch in (False, True):
        model = KnownRulesModel(game, len(positions), 65, RolloutEvaluator(game.num_actions),
                                np.random.default_rng(0))
        for row, (state, _) in enumerate(positions):
            model.set_root(row, state)
        out = gumbel_search(model, num_simulations=64, rng=np.random.default_rng(0),
                            q_bounds=(-1.0, 1.0), batch_rounds=batch)
        shares[batch] = np.mean([int(a) in o for a, (_, o) in zip(out.action, positions)])
    assert shares[True] >= 0.9 and shares[True] >= shares[False] - 0.03, shares
