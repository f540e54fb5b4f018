"""The two entry points: each takes only its own knobs (the other's is a TypeError at the call),
and each gives what the one ``search(gumbel=False/True)`` they replace gave on fixed seeds, to
the last few bits (``search_outputs_1065511.json``, recorded with that function at commit
1065511: the model, seed, entry point and knobs of each case, and every array field of its
output)."""

import inspect
import json
from pathlib import Path

import numpy as np
import pytest

import engine
import games
from engine import KnownRulesModel, RolloutEvaluator, gumbel_search, puct_search
from tests.engine.fixtures import ExplicitTreeModel, LinearModel, three_move_game

RECORDED = json.loads((Path(__file__).parent / "search_outputs_1065511.json").read_text())
POSITIONS = ([], [4], [4, 1], [0, 4, 1])  # the tic-tac-toe rows of the recorded cases
SHARED = {"model", "num_simulations", "rng", "tree", "node_capacity", "solver"}
PUCT_ONLY = {"pb_c_init": 1.0, "pb_c_base": None, "dirichlet_alpha": 0.3,
             "dirichlet_fraction": 0.0, "temperature": 0.0, "forced_playouts": 2.0,
             "min_max_q": True, "leaves_per_step": 2}
GUMBEL_ONLY = {"max_considered_actions": 2, "gumbel_scale": 0.0, "c_visit": 50.0,
               "c_scale": 1.0, "q_bounds": (-1.0, 1.0), "target_q_bounds": None,
               "batch_rounds": True}


def knobs_of(entry_point) -> set[str]:
    return set(inspect.signature(entry_point).parameters)


def test_each_entry_point_has_the_shared_knobs_and_only_its_own():
    assert knobs_of(puct_search) == SHARED | set(PUCT_ONLY)
    assert knobs_of(gumbel_search) == SHARED | set(GUMBEL_ONLY)
    for entry_point in (puct_search, gumbel_search):
        params = inspect.signature(entry_point).parameters.values()
        assert all(p.kind is p.KEYWORD_ONLY for p in params if p.name != "model")
    assert not hasattr(engine, "search") or not callable(engine.search)
    assert "search" not in engine.__all__


@pytest.mark.parametrize("knob", sorted(GUMBEL_ONLY))
def test_puct_search_rejects_every_gumbel_knob(knob):
    model = ExplicitTreeModel(three_move_game(), 2)
    with pytest.raises(TypeError, match=knob):
        puct_search(model, num_simulations=4, rng=np.random.default_rng(0),
                    **{knob: GUMBEL_ONLY[knob]})
    assert model.steps == 0  # refused at the call, before any search


@pytest.mark.parametrize("knob", sorted(PUCT_ONLY) + ["gumbel"])
def test_gumbel_search_rejects_every_puct_knob(knob):
    model = ExplicitTreeModel(three_move_game(), 2)
    with pytest.raises(TypeError, match=knob):
        gumbel_search(model, num_simulations=4, rng=np.random.default_rng(0),
                      **{knob: PUCT_ONLY.get(knob, True)})
    assert model.steps == 0


def test_search_states_routes_gumbel_and_rejects_the_other_entry_points_knobs():
    game = games.make("tictactoe")
    states = [game.new_initial_state()]
    with pytest.raises(TypeError, match="dirichlet_fraction"):
        engine.search_states(game, states, num_simulations=4, rng=np.random.default_rng(0),
                             gumbel=True, dirichlet_fraction=0.25)
    with pytest.raises(TypeError, match="q_bounds"):
        engine.search_states(game, states, num_simulations=4, rng=np.random.default_rng(0),
                             q_bounds=(-1.0, 1.0))


def _model(kind: str, num_simulations: int):
    capacity = 2 * num_simulations + 1
    if kind == "linear":
        return LinearModel(capacity=capacity)
    game = games.make("tictactoe")
    model = KnownRulesModel(game, len(POSITIONS), capacity, RolloutEvaluator(9),
                            np.random.default_rng(0))
    for row, moves in enumerate(POSITIONS):
        model.set_root(row, game.state_from_actions(list(moves)))
    return model


@pytest.mark.parametrize("case", RECORDED["cases"], ids=lambda c: c["name"])
def test_entry_point_gives_what_search_gave(case):
    entry_point = {"puct_search": puct_search, "gumbel_search": gumbel_search}[case["entry_point"]]
    knobs = dict(case["knobs"])
    if "q_bounds" in knobs:
        knobs["q_bounds"] = tuple(knobs["q_bounds"])
    out = entry_point(_model(case["model"], case["num_simulations"]),
                      num_simulations=case["num_simulations"],
                      rng=np.random.default_rng(case["seed"]), **knobs)
    for field, expected in case["expected"].items():
        # Equal to the last few bits: the linear model's float64 arithmetic (matrix products,
        # tanh) need not round alike on every CPU and numpy build (1 ulp apart on the Zen 4
        # machine of 2026-12-21, numpy 2.4.6), while a search that differs at all (one visit
        # elsewhere) moves these figures far more.
        np.testing.assert_allclose(getattr(out, field), np.array(expected, dtype=float),
                                   rtol=1e-12, atol=1e-18, err_msg=f"{case['name']}: {field}")


def test_the_kernels_tree_group_is_the_trees_fields_in_order():
    import dataclasses

    from engine import Tree
    from engine.kernels import TreeArrays

    tree = Tree.empty(2, 5, 3)
    names = [f.name for f in dataclasses.fields(Tree)]
    assert list(TreeArrays._fields) == names
    assert all(a is getattr(tree, n) for a, n in zip(tree.arrays(), names, strict=True))
