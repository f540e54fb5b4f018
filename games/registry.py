"""Games by name: ``make("connect4")``, ``make("gomoku", size=7, k=4)``,
``make("pettingzoo:connect_four_v3")``, ``make("gym:CartPole-v1")``, ``make("minatar:breakout")``,
``make("atari:Pong")``.

Native games are imported when first made, so that importing games stays cheap (no numba, no
gymnasium). Names with the prefix ``pettingzoo:`` go to games.adapters.pettingzoo_game; names
with ``gym:``, ``minatar:`` or ``atari:`` to games.adapters.gymnasium.
"""

from __future__ import annotations

import importlib
import inspect

from .base import Game

PETTINGZOO_PREFIX = "pettingzoo:"
# Single-player Gymnasium envs: any discrete-action gym id, MinAtar's games, ALE's v5 games.
GYMNASIUM_PREFIXES = ("gym:", "minatar:", "atari:")
_GYMNASIUM_FORMS = "gym:<id>, minatar:<game>, atari:<Game>"

_NATIVE = {  # name -> (module, class)
    "connect4": ("games.connect4", "Connect4"),
    "gomoku": ("games.gomoku", "Gomoku"),
    "othello": ("games.othello", "Othello"),
    "tictactoe": ("games.tictactoe", "TicTacToe"),
}


def _pettingzoo_names() -> list[str]:
    try:
        from games.adapters.pettingzoo_game import SUPPORTED
    except ImportError:
        return []
    return [PETTINGZOO_PREFIX + name for name in SUPPORTED]


def available() -> list[str]:
    """The names ``make`` accepts: the native games, then the supported PettingZoo
    environments (when the adapter imports)."""
    return sorted(_NATIVE) + _pettingzoo_names()


# (name prefixes, module, class, whether the class takes the whole name or what follows the ':')
_ADAPTERS = (
    ((PETTINGZOO_PREFIX,), "games.adapters.pettingzoo_game", "PettingZooGame", False),
    (GYMNASIUM_PREFIXES, "games.adapters.gymnasium", "GymnasiumGame", True),
)


def make(name: str, **options) -> Game:
    """The game called ``name``, built with ``options``.

    Raises:
        ValueError: for an unknown name, an option the game does not take, or a bad value.
    """
    for prefixes, module, class_name, keep_prefix in _ADAPTERS:
        if isinstance(name, str) and name.startswith(prefixes):
            try:
                cls = getattr(importlib.import_module(module), class_name)
            except ImportError as error:
                raise ValueError(f"game {name!r} needs the adapter {module}, which failed to "
                                 f"import: {error}") from error
            return cls(name if keep_prefix else name.split(":", 1)[1], **options)
    if name not in _NATIVE:
        expected = ", ".join(available() or sorted(_NATIVE))
        if not _pettingzoo_names():
            expected += f", {PETTINGZOO_PREFIX}<env>"
        expected += f", {_GYMNASIUM_FORMS}"
        raise ValueError(f"unknown game {name!r}; expected one of: {expected}")
    module, class_name = _NATIVE[name]
    cls = getattr(importlib.import_module(module), class_name)
    parameters = inspect.signature(cls).parameters
    unknown = sorted(set(options) - set(parameters))
    if unknown:
        takes = (f"takes the options {', '.join(parameters)}" if parameters
                 else "takes no options")
        raise ValueError(f"game {name!r} {takes}; got {', '.join(unknown)}")
    return cls(**options)
