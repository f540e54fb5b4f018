"""bench/single_player.py's stability measure: of the checkpoints after the first that reaches
the bar, the share that stay there."""

import pytest

from tests.conftest import bench_script


@pytest.fixture(scope="module")
def bench():
    return bench_script("single_player")


def test_stability_counts_the_checkpoints_after_the_first_at_the_bar(bench):
    scores = [(500, 120.0), (1000, 480.0), (1500, 500.0), (2000, 230.0), (2500, 475.0),
              (3000, 500.0)]
    assert bench.stability(scores, 475) == {"bar": 475, "first_step_at_bar": 1000,
                                            "checkpoints_after": 4, "share_at_bar_after": 0.75}
    assert bench.stability(scores[:1], 475)["first_step_at_bar"] is None
    last_only = bench.stability([(500, 100.0), (1000, 490.0)], 475)
    assert last_only["checkpoints_after"] == 0 and last_only["share_at_bar_after"] is None


def test_zero_episodes_give_the_curve_alone_and_no_mean_of_nothing(bench, tmp_path, monkeypatch,
                                                                   capsys):
    """--skip-train --episodes 0 (a plot of a finished run): no evaluation line, and the JSON's
    mean is null, not NaN; a negative count is refused on one line."""
    import json
    import sys

    from selfplay.config import load_config
    from selfplay.training.trainer import train
    from tests.conftest import TINY_TRAIN

    config = load_config("gym:CartPole-v1", None, [*TINY_TRAIN, "selfplay.segment_moves=4"],
                         algorithm="muzero")
    train("gym:CartPole-v1", config, tmp_path / "run", steps=2, progress=False)
    argv = ["single_player.py", "gym:CartPole-v1", "--run-dir", str(tmp_path / "run"),
            "--skip-train", "--episodes"]
    monkeypatch.setattr(sys, "argv", [*argv, "0"])
    bench.main()
    out = capsys.readouterr().out
    assert "mean return" not in out
    report = json.loads(out.strip().splitlines()[-1])
    assert report["mean_return"] is None and report["returns"] == [] and "curve" in report
    monkeypatch.setattr(sys, "argv", [*argv, "-1"])
    with pytest.raises(SystemExit) as exit_info:
        bench.main()
    assert exit_info.value.code == 2 and "--episodes" in capsys.readouterr().err


def test_game_options_reach_the_run_and_its_evaluation(bench, tmp_path, monkeypatch, capsys):
    """--game-option discount=0.9 trains with that discount (the checkpoint keeps it) and the
    evaluation builds the game with it, as does scoring the run again without the option; a pair
    without '=' is refused on one line."""
    import json
    import sys

    from selfplay.checkpoint import latest_checkpoint, load_checkpoint
    from tests.conftest import TINY_TRAIN

    assert bench.game_option_values(["discount=0.9", "frameskip=true", "mode=x"]) == {
        "discount": 0.9, "frameskip": True, "mode": "x"}
    made = []
    original = bench.games.make
    monkeypatch.setattr(bench.games, "make",
                        lambda name, **options: made.append(options) or original(name, **options))
    sets = [item for kv in TINY_TRAIN for item in ("--set", kv)]
    monkeypatch.setattr(sys, "argv", ["single_player.py", "gym:CartPole-v1", "--run-dir",
                                      str(tmp_path / "run"), "--episodes", "1", "--minutes", "0.05",
                                      "--game-option", "discount=0.9", *sets])
    bench.main()
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(report["returns"]) == 1
    assert load_checkpoint(latest_checkpoint(tmp_path / "run")).game_options["discount"] == 0.9
    assert made and made[-1] == {"discount": 0.9}  # the evaluation's game
    # Scoring the run again without the option builds the game as the run did.
    monkeypatch.setattr(sys, "argv", ["single_player.py", "gym:CartPole-v1", "--run-dir",
                                      str(tmp_path / "run"), "--skip-train", "--episodes", "1"])
    bench.main()
    capsys.readouterr()
    assert made[-1] == {"discount": 0.9}
    monkeypatch.setattr(sys, "argv", ["single_player.py", "gym:CartPole-v1", "--game-option",
                                      "discount"])
    with pytest.raises(SystemExit) as exit_info:
        bench.main()
    assert exit_info.value.code == 2 and "KEY=VALUE" in capsys.readouterr().err


def test_each_search_scores_the_final_checkpoint(bench, tmp_path, monkeypatch, capsys):
    """--search puct gumbel: one line and one by_search entry per search, the first the JSON's
    mean_return; the players load with those searches."""
    import json
    import sys

    from selfplay.config import load_config
    from selfplay.training.trainer import train
    from tests.conftest import TINY_TRAIN

    config = load_config("gym:CartPole-v1", None, [*TINY_TRAIN, "selfplay.segment_moves=4"],
                         algorithm="muzero")
    train("gym:CartPole-v1", config, tmp_path / "run", steps=2, progress=False)
    searches = []
    original = bench.load_player
    monkeypatch.setattr(bench, "load_player", lambda *a, **k: searches.append(k["search"])
                        or original(*a, **k))
    monkeypatch.setattr(sys, "argv", ["single_player.py", "gym:CartPole-v1", "--run-dir",
                                      str(tmp_path / "run"), "--skip-train", "--episodes", "2",
                                      "--sims", "4", "--search", "puct", "gumbel"])
    bench.main()
    out = capsys.readouterr().out
    assert "puct search" in out and "gumbel search" in out and searches == ["puct", "gumbel"]
    report = json.loads(out.strip().splitlines()[-1])
    assert list(report["by_search"]) == ["puct", "gumbel"] and report["search"] == "puct"
    assert report["mean_return"] == report["by_search"]["puct"]["mean_return"]
    assert all(len(each["returns"]) == 2 for each in report["by_search"].values())
