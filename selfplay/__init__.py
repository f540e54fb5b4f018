"""Self-play training, arena, checkpoints and the command line: the package that wires the rest.

The names below are imported lazily (PEP 562), so that ``zeroplay games`` or ``zeroplay analyze``
do not pay for torch at start-up.
"""

import importlib

_EXPORTS = {
    "train": "selfplay.train", "Trainer": "selfplay.train", "TrainSummary": "selfplay.train",
    "TrainConfig": "selfplay.config", "load_config": "selfplay.config",
    "default_config": "selfplay.config", "ConfigError": "selfplay.errors",
    "Actor": "selfplay.actor", "Trajectory": "selfplay.trajectory",
    "Learner": "selfplay.learner", "ReplayBuffer": "selfplay.replay",
    "save_checkpoint": "selfplay.checkpoint", "load_checkpoint": "selfplay.checkpoint",
    "CheckpointError": "selfplay.errors",
    "play_match": "selfplay.arena", "round_robin": "selfplay.arena", "fit_elo": "selfplay.elo",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'selfplay' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
