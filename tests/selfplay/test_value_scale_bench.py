"""bench/value_scale.py: a buffer's returns, stored root values and n-step targets on a
hand-built game, and a run folder's report, with one-line errors for what is not one."""

import json

import numpy as np
import pytest

from tests.conftest import bench_script


@pytest.fixture(scope="module")
def bench():
    return bench_script("value_scale")


def test_the_buffer_figures_are_the_stored_ones_and_the_learners_targets(bench):
    """One terminated game of 4 moves, rewards 0, 1, 0, 2 at discount 0.5: returns to the end
    0.75, 1.5, 1, 2; root values 0.1-0.4; one-step targets r + 0.5 v' = 0.1, 1.15, 0.2, 2."""
    from selfplay.replay.buffer import ReplayBuffer

    buffer = ReplayBuffer(10, (1,), 2)
    legal = np.ones((4, 2), bool)
    buffer.add(np.zeros((4, 1), np.float32), legal, legal / 2.0,
               np.array([0.75, 1.5, 1.0, 2.0], np.float32), np.zeros(4, np.int64),
               rewards=np.array([0, 1, 0, 2], np.float32),
               root_values=np.array([0.1, 0.2, 0.3, 0.4], np.float32), actions=np.zeros(4))
    report = bench.buffer_scale(buffer, td_steps=1, discount=0.5, num_players=1, limit=20000,
                                rng=np.random.default_rng(0))
    assert report["return_to_end"] == pytest.approx(np.mean([0.75, 1.5, 1.0, 2.0]), abs=0.02)
    assert report["root_value"] == pytest.approx(0.25, abs=0.01)
    assert report["n_step_target"] == pytest.approx(np.mean([0.1, 1.15, 0.2, 2.0]), abs=0.02)
    assert report["root_value_over_target"] == pytest.approx(0.25 / 0.8625, abs=0.01)
    assert report["reward_per_move"] == pytest.approx(0.75, abs=0.02)
    to_end = bench.buffer_scale(buffer, td_steps=0, discount=0.5, num_players=1, limit=20000,
                                rng=np.random.default_rng(0))
    assert to_end["n_step_target"] == pytest.approx(to_end["return_to_end"])


def test_a_run_folder_reports_its_buffer_and_its_episodes(bench, tmp_path, capsys):
    """A tiny CartPole run with an end head: every figure present and in range; the episodes'
    ends are counted (CartPole's pole falls: each episode terminates once); a folder with no
    checkpoint is one line and exit 2."""
    from selfplay.config import load_config
    from selfplay.training.trainer import train
    from tests.conftest import TINY_TRAIN

    config = load_config("gym:CartPole-v1", None, [
        *TINY_TRAIN, "selfplay.segment_moves=8", "muzero.end_loss_weight=1"], algorithm="muzero")
    train("gym:CartPole-v1", config, tmp_path / "run", steps=3, progress=False)
    assert bench.main([str(tmp_path / "run"), "--episodes", "2", "--sims", "2",
                       "--limit", "50"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["game"] == "gym:CartPole-v1" and report["buffer"]["drawn"] == 50
    assert report["buffer"]["td_steps"] == config.muzero.td_steps
    play = report["play"]
    assert play["episodes"] == 2 and play["search"] == "gumbel"
    assert play["ended_share"] == pytest.approx(2 / play["moves"])
    assert 0 < play["end_chance_played"] < 1  # the end head's chance, not 0 or 1
    assert play["return_to_go"] > 0
    (tmp_path / "empty").mkdir()
    assert bench.main([str(tmp_path / "empty")]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "expected a run folder with checkpoints" in error
