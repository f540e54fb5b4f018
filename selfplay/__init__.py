"""Self-play training, arena, checkpoints and the command line: the package that wires the rest.

The names below are imported lazily (PEP 562), so that ``zeroplay games`` or ``zeroplay analyze``
do not pay for torch at start-up.
"""

import importlib

_EXPORTS = {
    "train": "selfplay.training.trainer", "Trainer": "selfplay.training.trainer", "TrainSummary": "selfplay.training.trainer",
    "TrainConfig": "selfplay.config", "load_config": "selfplay.config",
    "default_config": "selfplay.config", "ConfigError": "selfplay.errors",
    "Actor": "selfplay.sources.actor", "Trajectory": "selfplay.trajectory",
    "Learner": "selfplay.training.learner", "ReplayBuffer": "selfplay.replay.buffer",
    "save_checkpoint": "selfplay.checkpoint", "load_checkpoint": "selfplay.checkpoint",
    "CheckpointError": "selfplay.errors",
    "play_match": "selfplay.arena.matches", "round_robin": "selfplay.arena.matches", "fit_elo": "selfplay.arena.elo",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'selfplay' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
