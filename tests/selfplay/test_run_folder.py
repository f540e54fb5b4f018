"""A run folder without a training run: resume-or-refuse, what a checkpoint carries for a resume,
retention, and the logs."""

import json

import numpy as np
import pytest
import torch

from selfplay.arena.matches import PairResult
from selfplay.checkpoint import list_checkpoints, load_checkpoint
from selfplay.config import load_config
from selfplay.training.run_folder import (BUFFER_FILE, GAMES_FILE, METRICS_FILE,
                                          SELFPLAY_GAMES_KEPT, TRAINED_WEIGHTS_KEY, RunFolder,
                                          Snapshot)

SPEC = {"kind": "alphazero", "kwargs": {"channels": 8}}


def _folder(path, *overrides, spec=SPEC, game="tictactoe") -> RunFolder:
    config = load_config("tictactoe", None, list(overrides))
    return RunFolder(path, config, game=game, game_options={}, network_spec=spec)


def _snapshot(step, results=(), trained=None, positions=0) -> Snapshot:
    return Snapshot(step=step, network_version=step, model_state={"w": torch.full((2,), step)},
                    optimizer_state={"state": {}}, trained_state=trained,
                    elapsed_seconds=10.0 * step, positions=positions,
                    arena_results=tuple(results))


def _files(path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


def test_a_fresh_run_into_a_run_is_refused_and_a_resume_needs_a_checkpoint(tmp_path):
    assert _folder(tmp_path / "new").open(resume=False) is None
    assert (tmp_path / "new").is_dir() and not list((tmp_path / "new").iterdir())
    with pytest.raises(ValueError, match="--resume: no checkpoint in"):
        _folder(tmp_path / "new").open(resume=True)

    _folder(tmp_path / "run").save_checkpoint(_snapshot(0))
    before = _files(tmp_path / "run")
    with pytest.raises(ValueError, match=r"already holds a run \(last checkpoint "
                                         r"ckpt_000000.pt\); pass --resume"):
        _folder(tmp_path / "run").open(resume=False)
    with pytest.raises(ValueError, match="is for game 'tictactoe', not 'connect4'"):
        _folder(tmp_path / "run", game="connect4").open(resume=True)
    with pytest.raises(ValueError, match=r"--resume keeps the run's network; the config asks "
                                         r"for another: channels: 8, not 16$"):
        _folder(tmp_path / "run", spec={"kind": "alphazero", "kwargs": {"channels": 16}}).open(
            resume=True)
    with pytest.raises(ValueError, match=r"another: kind: 'alphazero', not 'muzero'; "
                                         r"end_head: absent, not True$"):
        _folder(tmp_path / "run", spec={"kind": "muzero", "kwargs": {"channels": 8,
                                                                     "end_head": True}}).open(
            resume=True)
    assert _files(tmp_path / "run") == before  # refused, nothing written


def test_a_resume_reads_what_the_newest_checkpoint_and_the_buffer_file_hold(tmp_path):
    first = _folder(tmp_path)
    results = [PairResult("ckpt_000005.pt", "ckpt_000000.pt", 1, 0, 1)]
    for step in (0, 5):
        first.save_checkpoint(_snapshot(step, results[:step // 5]))
    (tmp_path / "ckpt_000000.pt").unlink()  # pruned: gone from the history, not the results
    first.save_checkpoint(_snapshot(9, results, trained={"w": torch.zeros(2)}, positions=77))
    assert first.history == [(0, tmp_path / "ckpt_000000.pt"), (5, tmp_path / "ckpt_000005.pt"),
                             (9, tmp_path / "ckpt_000009.pt")]
    saved = load_checkpoint(tmp_path / "ckpt_000009.pt").extra
    assert saved["checkpoints"] == [[0, "ckpt_000000.pt"], [5, "ckpt_000005.pt"],
                                    [9, "ckpt_000009.pt"]]

    again = _folder(tmp_path)
    resumed = again.open(resume=True)
    assert resumed.checkpoint.step == 9 and torch.equal(resumed.checkpoint.model_state["w"],
                                                        torch.full((2,), 9))
    assert torch.equal(resumed.trained_state["w"], torch.zeros(2))
    assert resumed.arena_results == results and again.results_saved == 1
    assert (resumed.elapsed_seconds, resumed.positions) == (90.0, 77)
    assert resumed.buffer is None  # no buffer file in this folder
    assert again.history == [(5, tmp_path / "ckpt_000005.pt"), (9, tmp_path / "ckpt_000009.pt")]
    assert TRAINED_WEIGHTS_KEY in saved and BUFFER_FILE not in _files(tmp_path)


def test_a_checkpoint_without_positions_resumes_the_count_from_the_metrics(tmp_path):
    folder = _folder(tmp_path)
    folder.open_logs()
    folder.log_scalars(3, {"selfplay/frames": 120})
    folder.log_scalars(4, {"loss/total": 1.0})
    folder.close_logs()
    with open(tmp_path / METRICS_FILE, "a") as metrics:
        metrics.write("not json\n")
    folder.save_checkpoint(_snapshot(4))
    path = tmp_path / "ckpt_000004.pt"
    raw = torch.load(path, weights_only=True)
    del raw["extra"]["positions"]  # as checkpoints were written before they kept the count
    torch.save(raw, path)
    assert _folder(tmp_path).open(resume=True).positions == 120


def test_prune_keeps_retentions_checkpoints_and_the_named_steps(tmp_path):
    folder = _folder(tmp_path, "run.keep_checkpoints=1", "run.keep_every=10")
    for step in range(0, 35, 5):
        folder.save_checkpoint(_snapshot(step))
    folder.prune(keep_steps=(0, 15))
    assert [s for s, _ in list_checkpoints(tmp_path)] == [0, 10, 15, 20, 30]
    assert len(folder.history) == 7  # the ratings still name the pruned ones


def test_the_logs_hold_one_line_per_record_and_a_few_self_play_games_per_checkpoint(tmp_path):
    folder = _folder(tmp_path)
    with pytest.raises(RuntimeError, match="not open"):
        folder.log_scalars(0, {"x": 1.0})
    folder.open_logs()
    folder.log_scalars(2, {"loss/total": 0.5})
    game = type("Game", (), {"__len__": lambda self: 2, "actions": np.array([4, 0]),
                             "returns": np.array([1.0, -1.0]), "end": "terminated"})()
    empty = type("Empty", (), {"__len__": lambda self: 0})()
    folder.log_selfplay_game(2, empty)  # a resignation before the first move: nothing to show
    for _ in range(SELFPLAY_GAMES_KEPT + 1):
        folder.log_selfplay_game(2, game)
    folder.save_checkpoint(_snapshot(5))
    folder.log_selfplay_game(5, game)
    folder.log_game(5, "arena", {"players": ["a", "b"], "actions": [1], "returns": [0, 0]})
    folder.close_logs()

    metrics = [json.loads(line) for line in (tmp_path / METRICS_FILE).read_text().splitlines()]
    assert len(metrics) == 1 and metrics[0]["step"] == 2 and metrics[0]["loss/total"] == 0.5
    assert isinstance(metrics[0]["time"], float)
    kept = [json.loads(line) for line in (tmp_path / GAMES_FILE).read_text().splitlines()]
    assert [(g["kind"], g["step"]) for g in kept] == [
        *[("selfplay", 2)] * SELFPLAY_GAMES_KEPT, ("selfplay", 5), ("arena", 5)]
    assert kept[0] | {"time": 0} == {"kind": "selfplay", "step": 2, "game": "tictactoe", "time": 0,
                                     "players": ["self-play", "self-play"], "actions": [4, 0],
                                     "returns": [1.0, -1.0], "end": "terminated"}
