"""Checkpoints and a run directory for the ``zeroplay serve`` tests.

``data/serve_run`` holds the ``metrics.jsonl`` and ``games.jsonl`` that a 12-step tic-tac-toe run
wrote (``zeroplay train tictactoe --steps 12`` with tests/selfplay/test_train.py's TINY
settings); :func:`run_dir` copies them beside a fresh checkpoint."""

from __future__ import annotations

import shutil
from pathlib import Path

import games
from selfplay.checkpoint import save_checkpoint
from selfplay.config import config_to_dict, load_config
from selfplay.model_io import build_network, network_spec
from tests.conftest import TINY_NET

DATA = Path(__file__).parent / "data" / "serve_run"


def checkpoint(path: Path, game_name: str, overrides=(), *, algorithm: str = "alphazero",
               step: int = 0) -> Path:
    """A freshly initialised network of ``game_name`` (the game's default config with
    ``overrides``) saved as a checkpoint at ``path``."""
    game = games.make(game_name)
    config = load_config(game_name, None, list(overrides), algorithm=algorithm)
    net = build_network(game, config, seed=0)
    save_checkpoint(path, model_state=net.state_dict(), config=config_to_dict(config),
                    game=game.name, game_options={}, step=step, network_version=step,
                    network_spec=network_spec(net))
    return path


def run_dir(path: Path) -> Path:
    """A run directory: the recorded run's metrics and kept games, and a tic-tac-toe
    checkpoint at its last step."""
    path.mkdir(parents=True, exist_ok=True)
    for name in ("metrics.jsonl", "games.jsonl"):
        shutil.copy(DATA / name, path / name)
    checkpoint(path / "ckpt_000012.pt", "tictactoe", TINY_NET, step=12)
    return path
