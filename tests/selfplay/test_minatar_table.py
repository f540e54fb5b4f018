"""bench/minatar_table.py: reports of bench/single_player.py into the MinAtar table against the
paper's baselines, and one-line errors for what is not a report."""

import json

import pytest

from tests.conftest import bench_script


@pytest.fixture(scope="module")
def bench():
    return bench_script("minatar_table")


def _report(game, algo, returns, frames):
    mean = sum(returns) / len(returns)
    std = (sum((r - mean) ** 2 for r in returns) / len(returns)) ** 0.5
    return {"game": f"minatar:{game}", "algo": algo, "checkpoint": "ckpt.pt", "mean_return": mean,
            "std_return": std, "returns": returns,
            "curve": [{"step": 1, "frames": frames // 2, "minutes": 1.0, "return": 1.0},
                      {"step": 2, "frames": frames, "minutes": 2.0, "return": 2.0}]}


def test_reports_make_rows_in_the_papers_order_with_the_verdict_against_dqn(bench, tmp_path):
    logs = []
    for name, report in (("a", _report("freeway", "muzero", [40.0, 50.0], 600_000)),
                         ("b", _report("breakout", "muzero", [12.0, 8.0, 13.0], 610_000)),
                         ("c", _report("breakout", "alphazero", [30.0, 34.0], 20_000))):
        path = tmp_path / f"{name}.log"
        path.write_text(f"trained ...\nstep 1 ...\n{json.dumps(report)}\n", encoding="utf-8")
        logs.append(path)
    rows, markdown = bench.table([bench.read_report(p) for p in logs])
    assert [r["game"] for r in rows] == list(bench.GAMES)
    breakout, freeway = rows[0], rows[2]
    assert breakout["muzero"]["mean_return"] == pytest.approx(11.0)
    assert breakout["muzero"]["frames"] == 610_000 and breakout["alphazero"]["frames"] == 20_000
    assert breakout["muzero_at_or_above_dqn"] is True  # 11 >= DQN's 10
    assert freeway["muzero"]["mean_return"] == 45.0 and freeway["muzero_at_or_above_dqn"] is False
    assert rows[1]["muzero"] is None and rows[1]["muzero_at_or_above_dqn"] is None
    assert ("| breakout | 11.0 +- 2.2 | puct |  | 610k | 32.0 +- 2.0 | 20k | 10 | 17.5 | yes |"
            in markdown)
    assert "1 of 2 games measured" in markdown


def test_the_row_is_the_first_search_with_the_others_beside_it(bench, tmp_path):
    """A report of ``--search gumbel puct``: the row and its verdict are Gumbel's, PUCT's figure
    for the same checkpoint stands beside it."""
    report = {**_report("asterix", "muzero", [18.0, 20.0], 1_000_000), "search": "gumbel",
              "by_search": {"gumbel": {"mean_return": 19.0, "std_return": 1.0},
                            "puct": {"mean_return": 6.0, "std_return": 2.5}}}
    path = tmp_path / "mz_asterix.log"
    path.write_text(json.dumps(report) + "\n", encoding="utf-8")
    rows, markdown = bench.table([bench.read_report(path)])
    assert rows[1]["muzero"]["search"] == "gumbel"
    assert rows[1]["muzero"]["other_searches"] == {"puct": {"mean_return": 6.0, "std_return": 2.5}}
    assert rows[1]["muzero_at_or_above_dqn"] is True  # Gumbel's 19 against DQN's 17
    assert "| asterix | 19.0 +- 1.0 | gumbel | puct 6.0 +- 2.5 | 1,000k |" in markdown


def test_a_run_without_a_curve_takes_its_frames_from_the_training_summary(bench, tmp_path):
    # no episode ended in the hour (AlphaZero's Freeway: 64 games of 2,500 moves): no curve
    report = {**_report("freeway", "alphazero", [34.0, 35.0], 1), "curve": []}
    path = tmp_path / "az_freeway.log"
    path.write_text("trained minatar:freeway: 2200 steps (network v2200), 0 games, 140800 "
                    "positions in 60.0 min (39 positions/s, learner 534 samples/s)\n"
                    f"{json.dumps(report)}\n", encoding="utf-8")
    rows, markdown = bench.table([bench.read_report(path)])
    assert rows[2]["alphazero"]["frames"] == 140_800
    assert "| freeway |  |  |  |  | 34.5 +- 0.5 | 141k |" in markdown
    # a curve's last point stays the frames where there is one
    curved = tmp_path / "b.log"
    curved.write_text("trained minatar:breakout: 9 steps (network v9), 3 games, 999 positions in "
                      f"1.0 min\n{json.dumps(_report('breakout', 'muzero', [1.0], 500))}\n",
                      encoding="utf-8")
    assert bench.final_frames(bench.read_report(curved)) == 500


def test_what_is_not_a_report_is_a_one_line_error(bench, tmp_path, capsys):
    path = tmp_path / "x.log"
    path.write_text('trained ...\n{"game": "tictactoe"}\n', encoding="utf-8")
    assert bench.main([str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected a bench/single_player.py report" in err[0]
    twice = [_report("breakout", "muzero", [1.0], 10)] * 2
    with pytest.raises(ValueError, match="two reports"):
        bench.table(twice)
