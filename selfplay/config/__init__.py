"""Configuration of an AlphaZero training run: frozen dataclasses, one per section.

Three layers make a run's configuration, each holding only the keys it changes:

1. the dataclass defaults (:mod:`selfplay.config.sections`): the published AlphaZero values
   where a paper gives one (each field's comment names it); at that scale they are a reference,
   not something to run here;
2. ``selfplay/configs/default.json``, a CPU-sized setup that applies to every game, then
   the game's family file and its own (``selfplay/configs/<family>.json``, ``<game>.json``;
   MuZero's under ``configs/muzero/``) where there is one (:func:`default_config`);
3. a user's config file (JSON, or TOML for a ``.toml`` suffix) and ``--set section.key=value``
   overrides (:func:`load_config`).

A config file is ``{section: {key: value}}``; a top-level ``"_comment"`` key is ignored (JSON has
no comments), every other unknown key is an error.

Facts about the game (board size, number of actions, symmetries) are never here: they live on
the game. Unknown keys are rejected everywhere with the closest valid keys named, and every
value is checked against its field's type and range when a section is built
(:mod:`selfplay.config.fields`), so a bad value fails at once with a one-line
:class:`ConfigError`.
"""

from selfplay.config.loading import (
    CONFIG_DIR,
    FAMILY_PREFIXES,
    apply_overrides,
    config_from_dict,
    config_keys,
    config_to_dict,
    default_config,
    game_family,
    json_or_text,
    load_config,
)
from selfplay.config.sections import (
    BufferConfig,
    LearnerConfig,
    MuZeroConfig,
    NetworkConfig,
    RayConfig,
    RunConfig,
    SearchConfig,
    SelfPlayConfig,
    TrainConfig,
)
from selfplay.errors import ConfigError

__all__ = [
    "NetworkConfig",
    "SearchConfig",
    "SelfPlayConfig",
    "LearnerConfig",
    "MuZeroConfig",
    "BufferConfig",
    "RunConfig",
    "TrainConfig",
    "ConfigError",
    "default_config",
    "load_config",
    "apply_overrides",
    "config_to_dict",
    "config_from_dict",
    "config_keys",
    "json_or_text",
    "CONFIG_DIR",
]
