"""bench/eval_players.py: one checkpoint played by several players over the same episodes, the
figures of ``zeroplay eval``'s for the players it has, and one-line errors."""

import json

import numpy as np
import pytest

from tests.conftest import bench_script


@pytest.fixture(scope="module")
def bench():
    return bench_script("eval_players")


@pytest.fixture(scope="module")
def cartpole_checkpoint(tmp_path_factory):
    from selfplay.checkpoint import latest_checkpoint
    from selfplay.config import load_config
    from selfplay.training.trainer import train
    from tests.conftest import TINY_TRAIN

    run = tmp_path_factory.mktemp("run") / "run"
    config = load_config("gym:CartPole-v1", None, [*TINY_TRAIN, "selfplay.segment_moves=8"],
                         algorithm="muzero")
    train("gym:CartPole-v1", config, run, steps=3, progress=False)
    return str(latest_checkpoint(run))


def test_each_player_plays_the_evals_episodes(bench, cartpole_checkpoint, capsys):
    """puct and gumbel return exactly what ``zeroplay eval``'s episodes give those players; the
    prior player is always on the prior's argmax."""
    import games
    from selfplay.arena.players import load_player
    from selfplay.commands.evaluate import episode_returns

    players = ["puct", "prior", "gumbel", "gumbel:c_scale=0.1,q_bounds=tree"]
    assert bench.main([cartpole_checkpoint, "--episodes", "3", "--sims", "4", "--json",
                       "--players", *players]) == 0
    rows = {row["player"]: row for row in map(json.loads, capsys.readouterr().out.splitlines())}
    assert list(rows) == players
    game = games.make("gym:CartPole-v1")
    for spec, search in (("puct", "puct"), ("gumbel", "gumbel")):
        expected = episode_returns(game, load_player(cartpole_checkpoint, game, 4, search=search),
                                   3, seed=0)
        assert rows[spec]["returns"] == [float(r) for r in expected]
    assert rows["prior"]["on_prior"] == 1.0 and rows["prior"]["off_prior_at_the_end"] == 0.0
    assert rows["prior"]["sims"] == 0
    for row in rows.values():
        assert 0.0 <= row["on_prior"] <= 1.0
        assert row["mean_return"] == pytest.approx(np.mean(row["returns"]))


def test_a_players_knobs_reach_its_search(bench, cartpole_checkpoint):
    """``gumbel:KNOB=VALUE`` overrides the checkpoint's knob for that player only; the others
    keep the checkpoint's Gumbel settings (no draws), PUCT none of them."""
    import games

    game = games.make("gym:CartPole-v1")
    changed = bench.make_player(cartpole_checkpoint, game, "gumbel:c_scale=0.1,q_bounds=tree", 4)
    own = bench.make_player(cartpole_checkpoint, game, "gumbel", 4)
    assert changed.player.search_kwargs["c_scale"] == 0.1
    assert changed.player.search_kwargs["q_bounds"] == "tree"
    knobs = own.player.search_kwargs
    assert knobs["c_scale"] == 1.0 and knobs["q_bounds"] is None and knobs["gumbel_scale"] == 0.0
    puct = bench.make_player(cartpole_checkpoint, game, "puct", 4)
    assert "c_scale" not in puct.player.search_kwargs
    prior = bench.make_player(cartpole_checkpoint, game, "prior", 4)
    assert prior.prior_only and prior.player.num_simulations == 1
    assert bench.parse_player("gumbel:q_bounds=per_node") == ("gumbel", {"q_bounds": None})


@pytest.mark.parametrize("spec", ["random", "puct:c_scale=1", "gumbel:cscale=1",
                                  "gumbel:q_bounds=fixed", "gumbel:c_scale=big"])
def test_a_bad_player_is_one_line_and_exit_2(bench, cartpole_checkpoint, capsys, spec):
    assert bench.main([cartpole_checkpoint, "--players", "puct", spec]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert spec in captured.err and "expected" in captured.err


def test_a_board_games_checkpoint_is_one_line_and_exit_2(bench, tmp_path, capsys):
    from selfplay.checkpoint import latest_checkpoint
    from selfplay.config import load_config
    from selfplay.training.trainer import train
    from tests.conftest import TINY_TRAIN

    config = load_config("tictactoe", None, list(TINY_TRAIN), algorithm="muzero")
    train("tictactoe", config, tmp_path / "run", steps=1, progress=False)
    assert bench.main([str(latest_checkpoint(tmp_path / "run"))]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "single-player" in error
