"""Checkpoints: weights_only round-trip, atomic saves, one-line errors, finding the latest."""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest
import torch

from selfplay.checkpoint import (
    FORMAT_KEY,
    Checkpoint,
    CheckpointError,
    checkpoint_path,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from selfplay.config import config_from_dict, config_to_dict, default_config


def _model_and_optimizer():
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.BatchNorm1d(8), torch.nn.Linear(8, 3))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(5, 4)).sum().backward()
    optimizer.step()  # so the optimizer has state (exp_avg, step, ...)
    return model, optimizer


def _save(path, *, game="tictactoe", step=7, model=None, optimizer=None, **kwargs):
    if model is None:
        model, optimizer = _model_and_optimizer()
    return save_checkpoint(
        path, model_state=model.state_dict(),
        optimizer_state=None if optimizer is None else optimizer.state_dict(),
        config=config_to_dict(default_config(game)), game=game, game_options={"size": 3},
        step=step, network_version=3, network_spec={"kind": "resnet", "blocks": 1, "channels": 32},
        **kwargs)


def test_checkpoint_error_is_a_value_error():
    assert issubclass(CheckpointError, ValueError)


def test_round_trip(tmp_path):
    model, optimizer = _model_and_optimizer()
    path = _save(checkpoint_path(tmp_path / "run", 7), model=model, optimizer=optimizer,
                 extra={"elo": [0.0, 12.5], "note": None})
    ckpt = load_checkpoint(path, expected_game="tictactoe")
    assert isinstance(ckpt, Checkpoint) and ckpt.path == path
    assert (ckpt.game, ckpt.step, ckpt.network_version, ckpt.format_version) == ("tictactoe", 7, 3, 1)
    assert ckpt.game_options == {"size": 3}
    assert ckpt.network_spec == {"kind": "resnet", "blocks": 1, "channels": 32}
    assert config_from_dict(ckpt.config) == default_config("tictactoe")
    assert ckpt.extra == {"elo": [0.0, 12.5], "note": None}
    for key, value in model.state_dict().items():
        assert torch.equal(ckpt.model_state[key], value)
    # the optimizer state loads back into a fresh optimizer
    fresh_model, _ = _model_and_optimizer()
    fresh_model.load_state_dict(ckpt.model_state)
    fresh = torch.optim.Adam(fresh_model.parameters(), lr=1e-3)
    fresh.load_state_dict(ckpt.optimizer_state)
    assert fresh.state_dict()["state"][0]["step"] == optimizer.state_dict()["state"][0]["step"]


def test_file_loads_with_weights_only(tmp_path):
    path = _save(tmp_path / "ckpt_000001.pt")
    payload = torch.load(path, weights_only=True)
    assert payload[FORMAT_KEY] == 1 and payload["game"] == "tictactoe"
    assert payload["optimizer_state"] is not None


def test_optimizer_state_is_optional(tmp_path):
    model, _ = _model_and_optimizer()
    ckpt = load_checkpoint(_save(tmp_path / "c.pt", model=model, optimizer=None))
    assert ckpt.optimizer_state is None and ckpt.extra == {}


@pytest.mark.parametrize("extra, where", [
    ({"array": np.zeros(3)}, "extra['array'] is a numpy.ndarray"),
    ({"nested": [1, {"obj": object()}]}, "extra['nested'][1]['obj'] is a builtins.object"),
    ({(1, 2): 3}, "extra has a key (1, 2)"),
])
def test_refuses_what_weights_only_cannot_load(tmp_path, extra, where):
    with pytest.raises(TypeError, match=where.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        _save(tmp_path / "c.pt", extra=extra)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_crash_during_save_keeps_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "ckpt_000001.pt"
    _save(path, step=1)
    before = path.read_bytes()

    def failing_save(obj, f, *args, **kwargs):
        f.write(b"PK\x03\x04 partial bytes of a zip archive")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError, match="disk full"):
        _save(path, step=2)  # overwriting the same file
    with pytest.raises(OSError, match="disk full"):
        _save(tmp_path / "ckpt_000002.pt", step=2)
    monkeypatch.undo()

    assert path.read_bytes() == before
    assert load_checkpoint(path).step == 1
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt_000001.pt"]  # no temporary file left
    assert latest_checkpoint(tmp_path) == path


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(CheckpointError, match="is a directory"):
        load_checkpoint(tmp_path)


def _one_line_error(path, match, **kwargs):
    with pytest.raises(CheckpointError, match=match) as info:
        load_checkpoint(path, **kwargs)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_corrupt_truncated_and_empty_files(tmp_path):
    good = _save(tmp_path / "good.pt").read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good[: len(good) // 2])
    _one_line_error(truncated, "is not a torch file .*not a zip archive")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"this is not a torch file at all" * 10)
    _one_line_error(garbage, "is not a torch file .*not a zip archive")
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    _one_line_error(empty, r"is not a torch file \(0 bytes")
    damaged = tmp_path / "damaged.pt"  # a valid zip directory around damaged contents
    damaged.write_bytes(good[:200] + bytes(200) + good[400:])
    _one_line_error(damaged, "damaged")


class _Custom:
    pass


def test_file_with_code_objects_is_refused(tmp_path):
    path = tmp_path / "pickled.pt"
    torch.save({"model": _Custom()}, path)
    _one_line_error(path, "weights_only=True: .*objects other than tensors .*Unsupported global: GLOBAL .*_Custom")


def test_bare_state_dict_is_not_a_checkpoint(tmp_path):
    model, _ = _model_and_optimizer()
    path = tmp_path / "weights.pt"
    torch.save(model.state_dict(), path)
    _one_line_error(path, "not a zeroplay checkpoint .*bare state_dict")
    torch.save([1, 2], path)
    _one_line_error(path, "not a zeroplay checkpoint .*list")


def test_other_format_version_and_missing_fields(tmp_path):
    path = tmp_path / "v2.pt"
    torch.save({FORMAT_KEY: 2, "game": "tictactoe"}, path)
    _one_line_error(path, "format version 2; this zeroplay reads version 1")
    torch.save({FORMAT_KEY: 1, "game": "tictactoe"}, path)
    _one_line_error(path, "lacks game_options")


def test_checkpoint_for_another_game(tmp_path):
    path = _save(tmp_path / "c4.pt", game="connect4")
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path, expected_game="tictactoe")
    assert str(info.value) == f"checkpoint {str(path)!r} is for game 'connect4', not 'tictactoe'"
    assert load_checkpoint(path, expected_game="connect4").game == "connect4"


def test_checkpoint_paths_and_latest(tmp_path):
    assert checkpoint_path(tmp_path, 123) == tmp_path / "ckpt_000123.pt"
    assert checkpoint_path(tmp_path, 12_345_678).name == "ckpt_12345678.pt"
    with pytest.raises(ValueError):
        checkpoint_path(tmp_path, -1)
    assert latest_checkpoint(tmp_path / "missing") is None
    assert latest_checkpoint(tmp_path) is None
    for step in (5, 1_000_000, 40):
        checkpoint_path(tmp_path, step).write_bytes(b"x")
    (tmp_path / ".ckpt_2000000.pt.abc123.tmp").write_bytes(b"x")  # a save that never finished
    (tmp_path / "ckpt_999.pt.bak").write_bytes(b"x")
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "ckpt_3000000.pt").mkdir()  # not a file
    assert [s for s, _ in list_checkpoints(tmp_path)] == [5, 40, 1_000_000]
    assert latest_checkpoint(tmp_path) == checkpoint_path(tmp_path, 1_000_000)  # by step, not by name


def test_state_dict_ordered_dict_is_plain(tmp_path):
    # state_dict() returns an OrderedDict; the saved payload must still load with weights_only
    state = collections.OrderedDict(w=torch.ones(2))
    path = save_checkpoint(tmp_path / "c.pt", model_state=state, config={}, game="g",
                           game_options={}, step=0, network_version=0, network_spec={})
    assert isinstance(path, Path)
    assert torch.equal(load_checkpoint(path).model_state["w"], torch.ones(2))
