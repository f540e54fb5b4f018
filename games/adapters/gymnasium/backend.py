"""What the three simulator backends share: the names of the kinds, the Backend protocol
GymnasiumState steps through, one-line errors, and copying numpy random generators."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

GYM_PREFIX = "gym:"
MINATAR_PREFIX = "minatar:"
ATARI_PREFIX = "atari:"
PREFIXES = (GYM_PREFIX, MINATAR_PREFIX, ATARI_PREFIX)

# Episode cap of envs that have none of their own (MinAtar, Blackjack, CliffWalking): MinAtar
# breakout never ends for a player who keeps the ball.
DEFAULT_MAX_EPISODE_STEPS = 10_000


def one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def copy_rng(rng):
    """A copy of a numpy Generator or RandomState through its bit generator's state."""
    if isinstance(rng, np.random.Generator):
        bit_generator = type(rng.bit_generator)(0)
        bit_generator.state = rng.bit_generator.state
        return np.random.Generator(bit_generator)
    state = rng.get_state(legacy=False)  # the bit generator's state and the cached Gaussian
    new = np.random.RandomState(getattr(np.random, state["bit_generator"])(0))
    new.set_state(state)
    return new


class Backend(Protocol):
    """What a game kind knows about its simulator. ``sim`` is opaque to the state."""

    num_actions: int
    observation_shape: tuple[int, ...]
    max_episode_steps: int  # default episode cap
    frame_stack: int  # frames per observation (1: observations are not stacked frames)
    env_id: str  # the Gymnasium id of the env

    def reset(self, seed: int) -> Any:
        """A simulator at the start of an episode seeded with ``seed``."""

    def step(self, sim: Any, action: int) -> tuple[Any, float, bool, bool]:
        """(sim after the step (may be ``sim`` changed in place), reward, terminated,
        truncated by the env itself)."""

    def copy(self, sim: Any) -> Any: ...

    def observation(self, sim: Any) -> np.ndarray:
        """A new float32 array of ``observation_shape``."""

    def frame(self, sim: Any) -> np.ndarray | None: ...

    def text(self, sim: Any) -> str: ...

    def render(self, sim: Any) -> np.ndarray:
        """[H, W, 3] uint8: the moment as a picture (``render_mode="rgb_array"``)."""
