"""Training configuration: defaults per game, files, overrides, round-trip and error messages."""

from __future__ import annotations

import dataclasses
import json
import sys

import pytest

from selfplay.config import (
    CONFIG_DIR,
    ConfigError,
    SearchConfig,
    TrainConfig,
    apply_overrides,
    config_from_dict,
    config_keys,
    config_to_dict,
    default_config,
    load_config,
)

GAMES = ["tictactoe", "connect4", "gomoku", "othello"]


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_configs_are_frozen():
    cfg = TrainConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.search.num_simulations = 3  # type: ignore[misc]


@pytest.mark.parametrize("game", GAMES)
def test_every_game_file_is_valid_and_only_overrides(game):
    data = json.loads((CONFIG_DIR / f"{game}.json").read_text())
    cfg = default_config(game)
    for section, values in data.items():
        if section == "_comment":
            continue
        for key, value in values.items():
            assert getattr(getattr(cfg, section), key) == value
    # a per-game file holds only what differs from default.json
    base = json.loads((CONFIG_DIR / "default.json").read_text())
    for section, values in data.items():
        if section != "_comment":
            for key, value in values.items():
                assert base.get(section, {}).get(key, object()) != value, f"{game}: {section}.{key} repeats default.json"


@pytest.mark.parametrize("game, algorithm", [
    *[(g, "alphazero") for g in GAMES],
    ("tictactoe", "muzero"), ("gym:CartPole-v1", "muzero"), ("minatar:breakout", "muzero"),
])
def test_every_default_config_builds_its_network_and_plays_a_move(game, algorithm):
    """The shipped defaults fit their games: the network builds, and one self-play move of a
    few games runs through the algorithm's search (sizes shrunk only where they cost time)."""
    import numpy as np

    import games
    from selfplay import algorithms
    from selfplay.sources.actor import Actor
    from selfplay.model_io import build_network

    if game.startswith("minatar:"):
        pytest.importorskip("minatar")
    config = default_config(game, algorithm)
    assert config.run.algorithm == algorithm
    played = games.make(game)
    algorithms.get(algorithm).check_game(played)
    net = build_network(played, config, seed=0)
    small = dataclasses.replace(config.selfplay, num_parallel_games=2)
    search = dataclasses.replace(config.search, num_simulations=4)
    actor = Actor(played, net, search, small, np.random.default_rng(0),
                  algorithm=algorithms.get(algorithm))
    actor.play_move()
    assert actor.positions_played == 2


def test_muzero_family_files_are_valid_and_chosen_by_game_family():
    from selfplay.config import game_family

    assert [game_family(g) for g in ("tictactoe", "gym:CartPole-v1", "minatar:breakout",
                                     "atari:Pong", "pettingzoo:go_v6")] == [
        "board", "classic", "minatar", "atari", "board"]
    for family in ("board", "classic", "minatar", "atari"):
        data = json.loads((CONFIG_DIR / "muzero" / f"{family}.json").read_text())
        example = {"board": "othello", "classic": "gym:Acrobot-v1", "minatar": "minatar:asterix",
                   "atari": "atari:Pong"}[family]
        cfg = default_config(example, "muzero")
        for section, values in data.items():
            if section != "_comment":
                for key, value in values.items():
                    assert getattr(getattr(cfg, section), key) == value, (family, section, key)
    # the AlphaZero file of a game does not leak into its MuZero defaults, and back
    assert default_config("othello", "muzero").network.blocks == 2
    assert default_config("othello").network.blocks == 6
    # a game's own MuZero file goes over its family's
    assert default_config("connect4", "muzero").network.blocks == 3
    assert default_config("connect4", "muzero").run.backend == "process"
    assert default_config("tictactoe", "muzero").buffer.capacity_positions == 50_000
    assert default_config("tictactoe", "muzero").selfplay.temperature_moves == 9


def test_alphazero_family_file_applies_to_its_family_only():
    # configs/minatar.json: AlphaZero's MinAtar runs cut episodes into segments; MuZero's
    # MinAtar defaults come from muzero/minatar.json alone, and board games never see the file
    assert default_config("minatar:asterix").selfplay.segment_moves == 200
    assert default_config("minatar:asterix").network.blocks == 4  # default.json under it
    assert default_config("minatar:asterix", "muzero").selfplay.segment_moves == 0
    assert default_config("minatar:seaquest", "muzero").selfplay.segment_moves == 200  # its own file
    assert default_config("connect4").selfplay.segment_moves == 0
    assert default_config("gym:CartPole-v1").selfplay.segment_moves == 0


def test_other_games_get_default_json():
    cfg = default_config("some_game_without_a_file")
    base = json.loads((CONFIG_DIR / "default.json").read_text())
    assert cfg.search.num_simulations == base["search"]["num_simulations"]
    assert default_config("../tictactoe") == cfg  # never a path outside the config folder


def test_overrides_parse_json_values():
    cfg = load_config("tictactoe", overrides=[
        "search.num_simulations=50", "search.gumbel=true", "learner.lr=3e-4",
        "selfplay.resign_threshold=-0.9", "learner.optimizer=sgd", "buffer.capacity_positions=1e5",
    ])
    assert cfg.search.num_simulations == 50 and cfg.search.gumbel is True
    assert cfg.learner.lr == 3e-4 and cfg.learner.optimizer == "sgd"
    assert cfg.selfplay.resign_threshold == -0.9
    assert cfg.buffer.capacity_positions == 100_000 and isinstance(cfg.buffer.capacity_positions, int)
    cfg = apply_overrides(cfg, ["selfplay.resign_threshold=null", "search.num_simulations=7"])
    assert cfg.selfplay.resign_threshold is None and cfg.search.num_simulations == 7
    assert isinstance(load_config("tictactoe", overrides=["learner.lr=1"]).learner.lr, float)


def test_overrides_checked_across_sections_only_at_the_end():
    # min_buffer_positions above the default capacity is fine once capacity is raised too
    cfg = load_config("tictactoe", overrides=["learner.min_buffer_positions=50000",
                                              "buffer.capacity_positions=100000"])
    assert cfg.learner.min_buffer_positions == 50_000
    with pytest.raises(ConfigError, match="min_buffer_positions .* exceeds buffer.capacity_positions"):
        load_config("tictactoe", overrides=["learner.min_buffer_positions=50000"])


@pytest.mark.parametrize("override, message", [
    ("search.num_simulation=5", "unknown config key 'search.num_simulation'; did you mean 'search.num_simulations'?"),
    ("serch.num_simulations=5", "did you mean 'search.num_simulations'?"),
    ("seed=3", "did you mean 'run.seed'?"),
    ("xyz.abc=1", "sections: network, search"),
    ("search.num_simulations", "malformed override 'search.num_simulations': expected section.key=value"),
    ("search.num_simulations=abc", "search.num_simulations must be an integer, got 'abc'"),
    ("search.num_simulations=2.5", "search.num_simulations must be an integer, got 2.5"),
    ("search.num_simulations=-5", "search.num_simulations must be >= 1, got -5"),
    ("search.dirichlet_fraction=1.5", "search.dirichlet_fraction must be <= 1, got 1.5"),
    ("selfplay.resign_check_fraction=-0.1", "must be >= 0"),
    ("selfplay.augment_symmetries=yes", "must be true or false, got 'yes'"),
    ("learner.optimizer=adm", "learner.optimizer must be one of 'adam', 'sgd', got 'adm'"),
    ("learner.lr=NaN", "learner.lr must be a finite number"),
    ("search.gumbel=1", "search.gumbel must be true or false, got 1"),
])
def test_bad_overrides_name_the_problem_on_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        load_config("tictactoe", overrides=[override])
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_alphazero_only_learner_keys_are_refused_for_muzero():
    """A key MuZero's learner would ignore is an error, not a silent no-op."""
    with pytest.raises(ConfigError, match="reply_loss_weight = 0.15 adds AlphaZero's reply head; "
                                          "run.algorithm = 'muzero' has none"):
        load_config("tictactoe", None, ["learner.reply_loss_weight=0.15"], algorithm="muzero")
    assert load_config("tictactoe", None, ["learner.reply_loss_weight=0.15"]).learner.reply_loss_weight == 0.15


def test_end_windows_need_muzero_and_uniform_replay():
    """muzero.end_window_fraction mixes uniform draws with windows near the ends: an error under
    AlphaZero (which would ignore it) and with prioritised replay (which draws by priority)."""
    assert load_config("minatar:asterix", None, ["muzero.end_window_fraction=0.25"],
                       algorithm="muzero").muzero.end_window_fraction == 0.25
    for overrides, algorithm in ((["muzero.end_window_fraction=0.25"], "alphazero"),
                                 (["muzero.end_window_fraction=0.25", "buffer.prioritized=true"],
                                  "muzero")):
        with pytest.raises(ConfigError, match="end_window_fraction = 0.25 mixes MuZero's uniform"):
            load_config("tictactoe", None, overrides, algorithm=algorithm)


def test_overrides_must_be_a_list():
    with pytest.raises(TypeError):
        apply_overrides(TrainConfig(), "search.num_simulations=5")  # type: ignore[arg-type]


def test_json_config_file(tmp_path):
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"_comment": "mine", "search": {"num_simulations": 12},
                                "run": {"seed": 9}}))
    cfg = load_config("connect4", path, overrides=["run.seed=10"])
    assert cfg.search.num_simulations == 12 and cfg.run.seed == 10  # overrides beat the file
    assert cfg.network == default_config("connect4").network  # the rest from the game defaults


@pytest.mark.skipif(sys.version_info < (3, 11), reason="tomllib needs Python 3.11")
def test_toml_config_file(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("[search]\nnum_simulations = 40\ngumbel = true\n[learner]\nlr = 0.01\n")
    cfg = load_config("tictactoe", path)
    assert cfg.search.num_simulations == 40 and cfg.search.gumbel and cfg.learner.lr == 0.01


@pytest.mark.parametrize("content, message", [
    ('{"search": {"num_simulatons": 3}}', "did you mean 'search.num_simulations'?"),
    ('{"serch": {"num_simulations": 3}}', "unknown config key 'serch.num_simulations'"),
    ('{"search": 3}', "config section 'search' must be a mapping"),
    ('[1, 2]', "must be a mapping of sections"),
    ('{"search": {"num_simulations": "many"}}', "search.num_simulations must be an integer"),
    ('{"search": {', "is not valid JSON"),
])
def test_bad_config_files(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ConfigError) as info:
        load_config("tictactoe", path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config("tictactoe", tmp_path / "nope.json")


@pytest.mark.parametrize("game", GAMES + ["other"])
def test_dict_round_trip(game):
    cfg = apply_overrides(default_config(game), ["selfplay.resign_threshold=-0.8"])
    data = config_to_dict(cfg)
    assert config_from_dict(json.loads(json.dumps(data))) == cfg  # plain JSON-able values
    assert sorted(f"{s}.{k}" for s, v in data.items() for k in v) == sorted(config_keys())


def test_from_dict_rejects_unknown_and_fills_missing_keys():
    with pytest.raises(ConfigError, match="did you mean 'search.gumbel'"):
        config_from_dict({"search": {"gumbl": True}})
    cfg = config_from_dict({"search": {"num_simulations": 3}})
    assert cfg.search == dataclasses.replace(SearchConfig(), num_simulations=3)


def test_direct_construction_is_checked():
    with pytest.raises(ConfigError, match="search.num_simulations must be >= 1"):
        SearchConfig(num_simulations=0)
    with pytest.raises(ConfigError, match="search.pb_c_init must be a number"):
        SearchConfig(pb_c_init="big")  # type: ignore[arg-type]


def test_run_device_is_checked():
    assert load_config("tictactoe", None, ["run.device=cuda:1"]).run.device == "cuda:1"
    with pytest.raises(ConfigError, match="run.device must be 'cpu', 'cuda' or 'cuda:N', got 'tpu'"):
        load_config("tictactoe", None, ["run.device=tpu"])


def test_train_on_a_missing_cuda_device_is_a_one_line_error(tmp_path, capfd):
    import torch

    from selfplay.cli import main

    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    assert main(["train", "tictactoe", "--device", "cuda", "--steps", "1",
                 "--run-dir", str(tmp_path / "run")]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "torch sees no CUDA device here" in err[0]
    assert not (tmp_path / "run").exists()
    # the inference verbs take --device too, and refuse a missing one the same way
    for argv in (["analyze", "tictactoe", "--device", "cuda"],
                 ["arena", "random", "mcts:4", "--game", "tictactoe", "--device", "cuda:0"],
                 ["eval", "gym:CartPole-v1", "--checkpoint", "x.pt", "--device", "cuda"],
                 ["play", "tictactoe", "--checkpoint", "x.pt", "--device", "cuda"]):
        assert main(argv) == 2
        err = capfd.readouterr().err.strip().splitlines()
        assert err == [f"zeroplay {argv[0]}: error: device {argv[argv.index('--device') + 1]!r}: "
                       "torch sees no CUDA device here (use cpu)"]


def test_the_end_window_correction_needs_end_windows():
    # the MinAtar family draws windows
    assert load_config("minatar:asterix", None, ["muzero.end_window_correction=value"],
                       algorithm="muzero").muzero.end_window_correction == "value"
    with pytest.raises(ConfigError, match="muzero.end_window_correction = 'all' weights the end "
                                          "windows' samples; muzero.end_window_fraction = 0"):
        load_config("minatar:asterix", None, ["muzero.end_window_correction=all",
                                              "muzero.end_window_fraction=0"], algorithm="muzero")
    with pytest.raises(ConfigError, match="end_window_correction"):
        load_config("minatar:asterix", None, ["muzero.end_window_correction=some"],
                    algorithm="muzero")
