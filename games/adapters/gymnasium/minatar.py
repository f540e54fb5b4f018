"""The ``minatar:<game>`` backend: a MinAtar ``Environment`` per state.

A state's ``Environment`` is deep-copied with its random generator. MinAtar seeds a Mersenne
Twister, whose copy costs ~250 us; the backend seeds the same ``RandomState`` API on a PCG64 bit
generator instead (~20 us per copy). Episodes are therefore not seed-for-seed MinAtar's own, but
have the same distribution.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from .backend import DEFAULT_MAX_EPISODE_STEPS, copy_rng, one_line

MINATAR_GAMES = ("asterix", "breakout", "freeway", "seaquest", "space_invaders")
MINATAR_OPTIONS = {"sticky_action_prob": 0.1, "difficulty_ramping": True,
                   "minimal_action_set": True}


class MinAtarBackend:
    """A MinAtar ``Environment`` per state (minatar.gym's BaseEnv without the gym layer)."""

    frame_stack = 1
    max_episode_steps = DEFAULT_MAX_EPISODE_STEPS

    def __init__(self, name: str, game: str, *, sticky_action_prob: float,
                 difficulty_ramping: bool, minimal_action_set: bool):
        if game not in MINATAR_GAMES:
            raise ValueError(f"unknown MinAtar game {game!r}; expected one of: "
                             f"{', '.join(MINATAR_GAMES)}")
        try:
            from minatar import Environment
        except ImportError as error:
            raise ValueError(f"game {name!r} needs the minatar package ({one_line(error)}); "
                             f"install it with: pip install 'zeroplay[minatar]'") from None
        self.name = name
        variant = "v1" if minimal_action_set else "v0"
        self.env_id = f"MinAtar/{game.title().replace('_', '')}-{variant}"
        self._template = Environment(game, sticky_action_prob=sticky_action_prob,
                                     difficulty_ramping=difficulty_ramping)
        self._actions = (list(self._template.minimal_action_set()) if minimal_action_set
                         else list(range(self._template.num_actions())))
        self.num_actions = len(self._actions)
        height, width, channels = self._template.state_shape()
        self.observation_shape = (int(channels), int(height), int(width))
        # Fields of the game's Env that never change: shared between copies.
        inner = self._template.env
        self._shared = [value for key, value in vars(inner).items()
                        if key in ("channels", "action_map")]

    def _memo(self, environment, rng) -> dict[int, Any]:
        memo = {id(value): value for value in self._shared}
        # Environment.random and its Env's random are one generator after seeding; both map to
        # the same copy, so the alias survives.
        memo[id(environment.random)] = rng
        memo[id(environment.env.random)] = rng
        return memo

    def reset(self, seed: int):
        # MinAtar's Environment.seed(k) would install RandomState(k) (a Mersenne Twister, slow
        # to copy); the same RandomState API on PCG64 copies much faster.
        rng = np.random.RandomState(np.random.PCG64(seed))
        environment = copy.deepcopy(self._template, self._memo(self._template, rng))
        environment.reset()
        return environment

    def step(self, environment, action: int) -> tuple[Any, float, bool, bool]:
        reward, done = environment.act(self._actions[action])
        return environment, float(reward), bool(done), False

    def copy(self, environment):
        return copy.deepcopy(environment, self._memo(environment, copy_rng(environment.random)))

    def observation(self, environment) -> np.ndarray:
        planes = environment.state()  # [10, 10, C] bool
        return np.ascontiguousarray(np.moveaxis(planes, -1, 0), dtype=np.float32)

    def frame(self, environment) -> None:
        return None

    def render(self, environment) -> np.ndarray:
        """The grid, each cell in the colour of the highest channel set there, 16 pixels a cell
        (MinAtar's own display needs matplotlib)."""
        planes = environment.state()  # [10, 10, C] bool
        top = planes.shape[-1] - 1 - np.argmax(planes[..., ::-1], axis=-1)
        palette = _channel_palette(planes.shape[-1])
        image = np.where(planes.any(axis=-1)[..., None], palette[top], 0).astype(np.uint8)
        return np.repeat(np.repeat(image, 16, axis=0), 16, axis=1)

    def text(self, environment) -> str:
        """The 10x10 grid: each cell the highest channel set there (its index in base 36)."""
        planes = environment.state()
        occupied = planes.any(axis=-1)
        top = planes.shape[-1] - 1 - np.argmax(planes[..., ::-1], axis=-1)
        digits = "0123456789abcdefghijklmnopqrstuvwxyz"
        rows = ["".join(digits[top[r, c]] if occupied[r, c] else "." for c in range(
            planes.shape[1])) for r in range(planes.shape[0])]
        names = sorted(environment.env.channels.items(), key=lambda item: item[1])
        legend = " ".join(f"{digits[index]}={channel}" for channel, index in names)
        return "\n".join(rows + [legend])


def _channel_palette(channels: int) -> np.ndarray:
    """[C, 3] uint8: a distinct bright colour per MinAtar channel."""
    hues = np.arange(channels) / max(channels, 1)
    rgb = 0.5 + 0.5 * np.cos(2 * np.pi * (hues[:, None] + np.array([0.0, 1 / 3, 2 / 3])))
    return (64 + 191 * rgb).astype(np.uint8)
