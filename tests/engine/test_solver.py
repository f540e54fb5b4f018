"""MCTS-Solver: forced wins in 1, 3 and 5 plies proven and played, proven losses and draws, hand
computed on the three-move game, with PUCT, Gumbel, leaf batching and tree reuse; on exactly
where the model's terminals are exact; off gives the search of before. The oracle is minimax
on tic-tac-toe: no proven value in any tree may disagree with it."""

import numpy as np
import pytest

import games
from engine import KnownRulesModel, RolloutEvaluator, gumbel_search, keep_subtree, puct_search, \
    search_states
from games.minimax import Minimax, reachable_states
from tests.engine.fixtures import ExplicitTreeModel, three_move_game

ANALYSIS = dict(dirichlet_fraction=0.0, temperature=0.0)
PLAIN = dict(pb_c_base=None, pb_c_init=1.0, **ANALYSIS)


@pytest.fixture(scope="module")
def tictactoe():
    return games.make("tictactoe")


@pytest.fixture(scope="module")
def oracle():
    return Minimax()


def wins_within(state, plies: int) -> bool:
    """Whether the player to move can force a win within ``plies`` plies (own moves counted)."""
    me = state.current_player()
    for action in state.legal_actions():
        child = state.clone()
        child.apply_action(action)
        if child.is_terminal():
            if child.returns()[me] > 0:
                return True
        elif plies >= 3 and _every_reply_loses(child, plies - 1):
            return True
    return False


def _every_reply_loses(state, plies: int) -> bool:
    for reply in state.legal_actions():
        child = state.clone()
        child.apply_action(reply)
        if child.is_terminal() or not wins_within(child, plies - 1):
            return False
    return True


def shortest_forced_win(state, most: int = 9):
    return next((k for k in range(1, most + 1, 2) if wins_within(state, k)), None)


def exact(model):
    """A fixture model whose terminals are exact (the solver's condition)."""
    model.exact_terminals = True
    return model


class Opaque:
    """The same model without ``exact_terminals`` (as a learned model): solver off by default."""

    def __init__(self, inner):
        self._inner = inner

    def __getattr__(self, name):
        if name == "exact_terminals":
            raise AttributeError(name)
        return getattr(self._inner, name)


# --- hand-checked on the three-move game ---------------------------------------------------

def test_three_move_game_proven_draw_by_hand():
    # Sims: L (expand), R (terminal draw: proven, edge 0), L-l (P0 wins: proven, P1's edge -1),
    # L-r (P1 wins: edge +1, L proven won for P1, so the root's edge L is proven lost). Every
    # root edge is proven: the root is a proven draw, worth max(-1, 0) = 0.
    out = puct_search(exact(ExplicitTreeModel(three_move_game(), 2)), num_simulations=4,
                      rng=np.random.default_rng(0), **PLAIN)
    tree = out.tree
    assert out.visit_counts.tolist() == [[3, 1]]
    assert out.proven[0] == 0.0 and out.root_value[0] == 0.0
    node_l = tree.children_index[0, 0, 0]
    assert tree.node_proven[0, node_l] and tree.node_value[0, node_l] == 1.0
    assert out.q_values[0].tolist() == [-1.0, 0.0]  # exact Q through the proven children
    # At a proven root only the edges at its value count: the move and the target are R.
    assert out.action[0] == 1
    assert out.policy[0].tolist() == [0.0, 1.0]
    # The simulations after the proof go to R only, and cost no model step.
    model = exact(ExplicitTreeModel(three_move_game(), 2))
    more = puct_search(model, num_simulations=20, rng=np.random.default_rng(0), **PLAIN)
    assert more.visit_counts.tolist() == [[3, 17]] and model.steps == 4
    assert more.root_value[0] == 0.0 and more.proven[0] == 0.0


def test_three_move_game_without_the_solver_is_unchanged():
    out = puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=4,
                      rng=np.random.default_rng(0), **PLAIN)
    assert np.isnan(out.proven[0])
    assert not out.tree.node_proven.any()
    assert out.policy[0].tolist() == [0.75, 0.25]


def test_solver_default_follows_the_model_and_true_needs_exact_terminals():
    plain = puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=4,
                        rng=np.random.default_rng(0), **PLAIN)
    assert np.isnan(plain.proven[0])  # no exact_terminals: off
    on = puct_search(exact(ExplicitTreeModel(three_move_game(), 2)), num_simulations=4,
                     rng=np.random.default_rng(0), **PLAIN)
    assert on.proven[0] == 0.0  # exact_terminals: on by default
    with pytest.raises(ValueError, match="exact"):
        puct_search(ExplicitTreeModel(three_move_game(), 2), num_simulations=4,
                    rng=np.random.default_rng(0), solver=True)
    game = games.make("tictactoe")
    model = KnownRulesModel(game, 1, 8, RolloutEvaluator(9), np.random.default_rng(0))
    assert model.exact_terminals  # known rules of a two-player game


# --- forced wins, losses and draws on real games -------------------------------------------

WINS = [  # (moves, plies of the shortest forced win, simulations)
    ([0, 3, 1, 4], 1, 10),  # X takes 2
    ([8, 7, 6, 5], 3, 60),  # X forks
    ([4, 1], 5, 400),  # X in the centre, O on an edge
]


@pytest.mark.parametrize("moves,plies,sims", WINS)
@pytest.mark.parametrize("mode", ["puct", "gumbel", "leaves16"])
def test_forced_win_is_proven_and_played(tictactoe, oracle, moves, plies, sims, mode):
    state = tictactoe.state_from_actions(moves)
    assert oracle.value(state) == 1.0 and shortest_forced_win(state) == plies
    # Gumbel with fixed Q bounds: with per-node rescaling its interior selection locks onto one
    # child and, from [4, 1], never expands the win in one below (test_gumbel_bounds.py).
    kwargs = {"puct": ANALYSIS, "gumbel": {"gumbel": True, "q_bounds": (-1.0, 1.0)},
              "leaves16": {"leaves_per_step": 16, **ANALYSIS}}[mode]
    out = search_states(tictactoe, [state], num_simulations=sims, rng=np.random.default_rng(0),
                        **kwargs)
    player = state.current_player()
    assert out.proven[0] == 1.0 and out.root_value[0] == 1.0
    assert oracle.action_value(state, int(out.action[0]), player) == 1.0
    winning = {a for a in state.legal_actions() if oracle.action_value(state, a, player) == 1.0}
    assert set(np.flatnonzero(out.policy[0])) <= winning  # the target only on winning moves
    assert out.policy[0].sum() == pytest.approx(1.0)
    plain = search_states(tictactoe, [state], num_simulations=sims,
                          rng=np.random.default_rng(0), solver=False, **kwargs)
    assert np.isnan(plain.proven[0]) and plain.root_value[0] < 1.0


def test_forced_win_in_three_on_connect4():
    game = games.make("connect4")
    state = game.state_from_actions([2, 6, 3, 6])  # X: 2, 3 on the bottom row; 1, 4, 5 open
    assert not wins_within(state, 1) and wins_within(state, 3)
    out = search_states(game, [state], num_simulations=300, rng=np.random.default_rng(0),
                        **ANALYSIS)
    assert out.proven[0] == 1.0
    child = state.clone()
    child.apply_action(int(out.action[0]))
    assert _every_reply_loses(child, 4)  # the move played keeps a forced win (within 5 plies)


def test_a_winning_move_is_always_chosen_whatever_the_sampling(tictactoe, oracle):
    state = tictactoe.state_from_actions([4, 1])
    player = state.current_player()
    for kwargs in ({"temperature": 1.0, "dirichlet_fraction": 0.25},
                   {"temperature": 3.0, "dirichlet_fraction": 0.5, "dirichlet_alpha": 0.03},
                   {"gumbel": True, "gumbel_scale": 1.0, "q_bounds": (-1.0, 1.0)},
                   {"gumbel": True, "gumbel_scale": 10.0, "max_considered_actions": 4,
                    "q_bounds": (-1.0, 1.0)}):
        out = search_states(tictactoe, [state] * 32, num_simulations=600,
                            rng=np.random.default_rng(1), **kwargs)
        proven = out.proven == 1.0
        assert proven.mean() > 0.9, kwargs
        for row in np.flatnonzero(proven):
            assert oracle.action_value(state, int(out.action[row]), player) == 1.0, kwargs
            assert oracle.action_value(state, int(np.argmax(out.action_policy[row])),
                                       player) == 1.0


def test_every_move_loses_is_proven_lost(tictactoe, oracle):
    state = tictactoe.state_from_actions([8, 7, 5])  # O to move; X threatens 2 and forks after
    assert oracle.value(state) == -1.0
    out = search_states(tictactoe, [state], num_simulations=800, rng=np.random.default_rng(0),
                        **ANALYSIS)
    assert out.proven[0] == -1.0 and out.root_value[0] == -1.0
    assert (out.q_values[0][state.legal_actions()] == -1.0).all()
    assert out.policy[0].sum() == pytest.approx(1.0)  # every move lost: visit shares as usual


def test_proven_draw(tictactoe, oracle):
    state = tictactoe.state_from_actions([6, 7, 5, 2, 1])
    assert oracle.value(state) == 0.0
    # A draw is proven only once every node below is: PUCT keeps revisiting the proven draws.
    out = search_states(tictactoe, [state], num_simulations=2000, rng=np.random.default_rng(0),
                        **ANALYSIS)
    player = state.current_player()
    assert out.proven[0] == 0.0 and out.root_value[0] == 0.0
    assert oracle.action_value(state, int(out.action[0]), player) == 0.0
    drawing = {a for a in state.legal_actions() if oracle.action_value(state, a, player) == 0.0}
    assert set(np.flatnonzero(out.policy[0])) <= drawing


def test_proven_lost_moves_get_no_policy_mass(tictactoe):
    # O to move must block at 2 ([0, 4, 1]: X threatens 0-1-2): every other move loses at once.
    state = tictactoe.state_from_actions([0, 4, 1])
    for kwargs in (ANALYSIS, {"gumbel": True}, {"temperature": 1.0, "dirichlet_fraction": 0.25}):
        out = search_states(tictactoe, [state] * 8, num_simulations=200,
                            rng=np.random.default_rng(0), **kwargs)
        tree = out.tree
        lost_seen = 0
        for row in range(8):
            for a in state.legal_actions():
                child = tree.children_index[row, 0, a]
                if child >= 0 and tree.node_proven[row, child] and out.q_values[row, a] == -1.0:
                    lost_seen += 1
                    assert out.policy[row, a] == 0.0 and out.action_policy[row, a] == 0.0
                    assert out.action[row] != a
        assert lost_seen >= 8, kwargs
        if "temperature" not in kwargs:
            assert (out.action == 2).all(), kwargs


def test_tree_reuse_carries_the_proof(tictactoe):
    state = tictactoe.state_from_actions([4, 1])
    model = KnownRulesModel(tictactoe, 1, 1201, RolloutEvaluator(9), np.random.default_rng(0))
    model.set_root(0, state)
    out = puct_search(model, num_simulations=600, rng=np.random.default_rng(0), **ANALYSIS)
    assert out.proven[0] == 1.0
    tree = keep_subtree(out.tree, out.action, model, max_kept_nodes=600)
    assert tree.node_proven[0, 0] and tree.node_value[0, 0] == -1.0  # O to move, lost
    steps = []
    model.step = (lambda step: lambda *a: steps.append(1) or step(*a))(model.step)
    after = puct_search(model, num_simulations=50, rng=np.random.default_rng(1), tree=tree,
                        **ANALYSIS)
    assert after.proven[0] == -1.0 and not steps  # proven already: no model step needed
    tree = keep_subtree(after.tree, after.action, model, max_kept_nodes=600)
    assert tree.node_proven[0, 0] and tree.node_value[0, 0] == 1.0  # X again, won


def test_solver_off_is_the_search_of_before(tictactoe):
    # solver=False on known rules == the same model with no exact_terminals (solver None off),
    # PUCT with noise and sampling, Gumbel, leaf batching: bit for bit.
    states = [tictactoe.state_from_actions(m) for m in ([], [4], [4, 1], [8, 7, 5], [0, 4, 1])]
    for search, kwargs in ((puct_search, {"temperature": 1.0}), (gumbel_search, {}),
                           (puct_search, {"leaves_per_step": 8}),
                           (gumbel_search, {"q_bounds": None})):
        def run(wrap, **extra):
            model = KnownRulesModel(tictactoe, len(states), 301, RolloutEvaluator(9),
                                    np.random.default_rng(0))
            for row, s in enumerate(states):
                model.set_root(row, s)
            return search(wrap(model), num_simulations=300, rng=np.random.default_rng(0),
                          **kwargs, **extra)

        off, opaque = run(lambda m: m, solver=False), run(Opaque)
        for field in ("action", "visit_counts", "policy", "action_policy", "root_value",
                      "q_values", "proven"):
            np.testing.assert_array_equal(getattr(off, field), getattr(opaque, field), field)
        assert not off.tree.node_proven.any()


# --- the oracle sweep: no proven value may ever be wrong ------------------------------------

class NoisyEvaluator:
    """Random priors and random values in [-1, 1]: a proof must not depend on leaf values."""

    def evaluate(self, pool, slots, rng):
        return (rng.normal(size=(len(slots), 9)).astype(np.float32),
                rng.uniform(-1.0, 1.0, len(slots)))


def _node_states(tree, row, root):
    """The state at every node of ``row`` (parents come before their children)."""
    states = [root]
    for n in range(1, int(tree.num_nodes[row])):
        child = states[tree.parents[row, n]].clone()
        child.apply_action(int(tree.action_from_parent[row, n]))
        states.append(child)
    return states


SWEEPS = {
    "puct": dict(num_simulations=100, **ANALYSIS),
    "gumbel": dict(num_simulations=100, gumbel=True, max_considered_actions=4),
    "leaves16": dict(num_simulations=100, leaves_per_step=16, **ANALYSIS),
    "noisy": dict(num_simulations=60, evaluator=NoisyEvaluator(), temperature=1.0,
                  dirichlet_fraction=0.25),
}


@pytest.mark.parametrize("sweep", list(SWEEPS))
def test_no_proven_value_is_ever_wrong(tictactoe, oracle, sweep):
    kwargs = dict(SWEEPS[sweep])
    evaluator = kwargs.pop("evaluator", None)
    positions = reachable_states(tictactoe)
    sample = set(np.random.default_rng(0).choice(len(positions), 400, replace=False).tolist())
    rng = np.random.default_rng(1)
    roots_proven = nodes_checked = 0
    for start in range(0, len(positions), 512):
        chunk = positions[start:start + 512]
        out = search_states(tictactoe, chunk, evaluator, rng=rng, **kwargs)
        tree = out.tree
        for row, state in enumerate(chunk):
            player = state.current_player()
            if not np.isnan(out.proven[row]):
                roots_proven += 1
                assert out.proven[row] == oracle.value(state), state.history()
                best = oracle.value(state)
                assert oracle.action_value(state, int(out.action[row]), player) == best
            if start + row not in sample:
                continue
            for n, node_state in enumerate(_node_states(tree, row, state)):
                if tree.node_proven[row, n] and not node_state.is_terminal():
                    nodes_checked += 1
                    assert tree.node_value[row, n] == oracle.value(node_state), \
                        node_state.history()
    assert roots_proven > 1000 and nodes_checked > 2000, (roots_proven, nodes_checked)


def test_no_proven_value_is_wrong_across_moves_with_tree_reuse(tictactoe, oracle):
    # Games of self-play-like search with kept subtrees (a finished game starts again): every
    # proven root, searched or just kept, agrees with minimax.
    games_at_once = 64
    model = KnownRulesModel(tictactoe, games_at_once, 401, NoisyEvaluator(),
                            np.random.default_rng(0))
    states = [tictactoe.new_initial_state() for _ in range(games_at_once)]
    rng = np.random.default_rng(2)
    tree, checked = None, 0
    for _ in range(20):
        fresh = range(games_at_once) if tree is None else np.flatnonzero(tree.num_nodes == 0)
        for row in fresh:
            model.set_root(row, states[row])
        out = puct_search(model, num_simulations=150, rng=rng, tree=tree, temperature=1.0,
                          dirichlet_fraction=0.25)
        for row in np.flatnonzero(~np.isnan(out.proven)):
            checked += 1
            assert out.proven[row] == oracle.value(states[row]), states[row].history()
        for row, state in enumerate(states):
            state.apply_action(int(out.action[row]))
        tree = keep_subtree(out.tree, out.action, model, max_kept_nodes=250)
        for row, state in enumerate(states):
            if state.is_terminal():
                states[row] = tictactoe.new_initial_state()
                tree.reset_rows(np.array([row]))
            elif tree.num_nodes[row] and tree.node_proven[row, 0]:
                assert tree.node_value[row, 0] == oracle.value(state), state.history()
    assert checked > 200
