"""Discrete-action Gymnasium environments as single-player games.base.Game.

Three kinds of names, all made by ``games.make``:

- ``gym:<id>``: any registered Gymnasium env with a ``Discrete`` action space
  (``gym:CartPole-v1``, ``gym:Acrobot-v1``, ``gym:FrozenLake-v1``). Box observations keep their
  shape; other observation spaces are flattened (``gymnasium.spaces.flatten``: one-hot for
  Discrete). Extra options go to the env's constructor.
- ``minatar:<game>`` (``asterix``, ``breakout``, ``freeway``, ``seaquest``, ``space_invaders``):
  MinAtar's ``Environment``, the same game as the gym id ``MinAtar/<Game>-v1`` (minimal action
  set), observations ``[C, 10, 10]`` channels-first.
- ``atari:<Game>``: ``ALE/<Game>-v5`` preprocessed as gymnasium's ``AtariPreprocessing`` with
  frame stacking does it (84x84 grayscale, frame skip 4 with a max over the last two frames, up
  to 30 no-ops at reset, 4 frames stacked), with ALE v5's sticky actions (p = 0.25).

Why an adapter of its own rather than gymnasium's wrapper stack: known-rules search clones a state
at every simulation, so a state must be copied exactly and cheaply. Each kind has a *backend*
that knows what its simulator state is and how to copy it:

- gym: each state owns its *unwrapped* env; a clone makes a new instance without running the
  constructor and deep-copies its ``__dict__`` (spaces, spec and renderer shared), with numpy
  random generators copied through their bit-generator state (4x faster than deepcopy). That
  bypasses ``EzPickle``'s ``__reduce__``, which would rebuild a fresh, reset env and silently
  lose the state. The time limit is the adapter's, not a ``TimeLimit`` wrapper's.
- minatar: each state owns a MinAtar ``Environment``, deep-copied with its random generator.
  MinAtar seeds a Mersenne Twister, whose copy costs ~250 us; the adapter seeds the same
  ``RandomState`` API on a PCG64 bit generator instead (~20 us per copy). Episodes are therefore
  not seed-for-seed MinAtar's own, but have the same distribution.
- atari: one emulator per game, shared by all its states; a state is an immutable record (the
  emulator snapshot ``clone_state(include_rng=True)``, the stacked frames, the last action taken)
  and a clone shares it. Every step restores the snapshot first. ALE's own sticky actions
  cannot be restored exactly (``restore_state`` keeps the emulator's current last action, not
  the snapshot's), so the adapter runs ALE with ``repeat_action_probability=0`` and applies
  stickiness itself, frame by frame as ALE v5 does: with probability p the previous frame's
  action is repeated. The draw for frame t of an episode is a hash of (episode seed, t), so no
  random generator needs copying. Not thread-safe: one game's states must be stepped from one
  thread (every process makes its own game).

An env whose state cannot be copied raises a one-line ValueError from ``clone()``;
``game.check_cloneable()`` plays a short game on a state and on its clone and raises the same
error when they differ (a check, not a proof), for callers that need known rules up front.

Episodes and seeds. ``new_initial_state(seed=k)`` resets the env with seed ``k``: the same seed
gives the same episode under the same actions (clone included). ``new_initial_state()`` uses the
game's ``seed`` option (default 0), so ``state_from_actions`` replays deterministically. A
training run seeds its i-th episode with ``game.new_initial_state(seed=game.episode_seed(i))``:
``episode_seed`` mixes the game's seed and i with ``numpy.random.SeedSequence``.

Single-player facts: ``current_player()`` is 0 until the episode ends, then ``TERMINAL``; every
action is legal while live. ``rewards()`` is the last step's reward and ``returns()`` the
*undiscounted* sum of rewards so far (not zeros before the end, as for board games).
``state.terminated`` (the env reached a terminal state: the value there is 0) and
``state.truncated`` (the episode was cut by the time limit: MuZero targets bootstrap there) are
never both True.

Atari frames: ``game.frame_stack`` frames (4) make one observation; ``state.frame()`` is the
newest uint8 ``[84, 84]`` frame, so a replay buffer can store each frame once and rebuild
observations with ``game.frames_to_observation`` (frames before the first are the first repeated).
For the other kinds ``frame_stack`` is 1 and ``frame()`` is None.
"""

from __future__ import annotations

import copy
import importlib.util
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..base import TERMINAL, Symmetry
from ..pool import ObjectStatePool, play_actions

__all__ = ["ATARI_PREFIX", "DEFAULT_DISCOUNT", "GYM_PREFIX", "MINATAR_GAMES", "MINATAR_PREFIX",
           "PREFIXES", "GymnasiumGame", "GymnasiumState", "examples"]

GYM_PREFIX = "gym:"
MINATAR_PREFIX = "minatar:"
ATARI_PREFIX = "atari:"
PREFIXES = (GYM_PREFIX, MINATAR_PREFIX, ATARI_PREFIX)

MINATAR_GAMES = ("asterix", "breakout", "freeway", "seaquest", "space_invaders")

DEFAULT_DISCOUNT = 0.997  # MuZero's Atari discount; also the default for the other kinds
# Episode cap of envs that have none of their own (MinAtar, Blackjack, CliffWalking): MinAtar
# breakout never ends for a player who keeps the ball.
DEFAULT_MAX_EPISODE_STEPS = 10_000
# ALE v5's cap is 108,000 frames (30 minutes of play): 27,000 agent steps at frame skip 4.
ATARI_MAX_FRAMES = 108_000

_ATARI_OPTIONS = {"frame_skip": 4, "frame_stack": 4, "screen_size": 84, "noop_max": 30,
                  "repeat_action_probability": 0.25, "full_action_space": False, "mode": None,
                  "difficulty": None}
_MINATAR_OPTIONS = {"sticky_action_prob": 0.1, "difficulty_ramping": True,
                    "minimal_action_set": True}

# Env instance fields that never change within an episode: shared between clones, not copied.
_SHARED_FIELDS = frozenset({"observation_space", "action_space", "metadata", "spec",
                            "render_mode", "screen", "clock", "window", "viewer"})
# Gymnasium's toy-text envs also keep constant tables (the transition table P is most of a
# FrozenLake's copy time).
_TOY_TEXT_MODULE = "gymnasium.envs.toy_text."
_TOY_TEXT_TABLES = frozenset({"P", "desc", "initial_state_distrib", "_cliff", "locs",
                              "locs_colors", "shape"})


def examples() -> list[str]:
    """A few names ``games.make`` takes, for listings: only those whose package is installed
    (found without importing it)."""
    names = [GYM_PREFIX + "CartPole-v1", GYM_PREFIX + "Acrobot-v1"]
    if importlib.util.find_spec("minatar") is not None:
        names += [MINATAR_PREFIX + game for game in MINATAR_GAMES]
    if importlib.util.find_spec("ale_py") is not None:
        names += [ATARI_PREFIX + "Pong", ATARI_PREFIX + "Breakout"]
    return names


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split())


def _cannot_copy(name: str, error: BaseException) -> ValueError:
    return ValueError(f"{name}: the environment's state cannot be copied exactly "
                      f"({type(error).__name__}: {_one_line(error)}); known-rules search needs "
                      f"exact clones: use --algo muzero")


# -------------------------------------------------------------------------------- copying state


def _copy_rng(rng):
    """A copy of a numpy Generator or RandomState through its bit generator's state."""
    if isinstance(rng, np.random.Generator):
        bit_generator = type(rng.bit_generator)(0)
        bit_generator.state = rng.bit_generator.state
        return np.random.Generator(bit_generator)
    state = rng.get_state(legacy=False)  # the bit generator's state and the cached Gaussian
    new = np.random.RandomState(getattr(np.random, state["bit_generator"])(0))
    new.set_state(state)
    return new


def _copy_memo(obj: Any, shared: frozenset[str]) -> dict[int, Any]:
    """A deepcopy memo for ``obj``'s fields: the ``shared`` ones and spaces map to themselves,
    random generators to fast copies (aliases between fields are kept, as deepcopy keeps them)."""
    import gymnasium

    memo: dict[int, Any] = {}
    for key, value in vars(obj).items():
        if key in shared or isinstance(value, gymnasium.Space):
            memo[id(value)] = value
        elif isinstance(value, (np.random.Generator, np.random.RandomState)):
            memo.setdefault(id(value), _copy_rng(value))
    return memo


def _copy_instance(obj: Any, memo: dict[int, Any]) -> Any:
    """``obj``'s class without its constructor, and its ``__dict__`` deep-copied."""
    new = object.__new__(type(obj))
    new.__dict__.update(copy.deepcopy(obj.__dict__, memo))
    return new


# ---------------------------------------------------------------------------------- backends


class _Backend(Protocol):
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


class _EnvSim:
    """A gym env and its last observation (float32, read-only, shared by clones)."""

    __slots__ = ("env", "obs")

    def __init__(self, env, obs: np.ndarray):
        self.env = env
        self.obs = obs


class _GymBackend:
    """Any registered Gymnasium env with a Discrete action space, stepped unwrapped."""

    frame_stack = 1

    def __init__(self, name: str, env_id: str, env_kwargs: dict):
        import gymnasium

        for namespace, prefix in (("ALE/", ATARI_PREFIX), ("MinAtar/", MINATAR_PREFIX)):
            if env_id.startswith(namespace):
                raise ValueError(f"game {name!r}: {namespace[:-1]} envs have their own prefix "
                                 f"and preprocessing; expected {prefix}<game>")
        self.name = name
        self.env_id = env_id
        try:
            env = gymnasium.make(env_id, **env_kwargs)
        except gymnasium.error.Error as error:
            raise ValueError(f"game {name!r}: expected a registered Gymnasium env id; "
                             f"{_one_line(error)}") from None
        except TypeError as error:
            raise ValueError(f"game {name!r}: bad env options {env_kwargs}: "
                             f"{_one_line(error)}") from None
        raw = env.unwrapped
        space = raw.action_space
        if not isinstance(space, gymnasium.spaces.Discrete):
            raise ValueError(f"game {name!r}: expected a discrete action space "
                             f"(gymnasium.spaces.Discrete), got {space}")
        self.num_actions = int(space.n)
        self._action_start = int(space.start)
        self._space = raw.observation_space
        self._box = isinstance(self._space, gymnasium.spaces.Box)
        self._flatten = gymnasium.spaces.flatten
        self.observation_shape = (tuple(self._space.shape) if self._box
                                  else (int(gymnasium.spaces.flatdim(self._space)),))
        spec_cap = env.spec.max_episode_steps if env.spec is not None else None
        self.max_episode_steps = int(spec_cap or DEFAULT_MAX_EPISODE_STEPS)
        toy_text = type(raw).__module__.startswith(_TOY_TEXT_MODULE)
        self._shared = _SHARED_FIELDS | _TOY_TEXT_TABLES if toy_text else _SHARED_FIELDS
        self._template = raw  # never stepped: each episode starts from a copy of it
        self._env_kwargs = dict(env_kwargs)
        try:
            self._copy_env(raw)
            self._copyable = True
        except ValueError:
            # Still playable (MuZero needs no clones): each episode makes a fresh env instead.
            self._copyable = False

    def _convert(self, obs) -> np.ndarray:
        # Always a copy: an env may hand out a buffer it overwrites on the next step.
        array = (np.array(obs, dtype=np.float32) if self._box
                 else np.asarray(self._flatten(self._space, obs), dtype=np.float32).copy())
        array.flags.writeable = False
        return array

    def _copy_env(self, env):
        try:
            return _copy_instance(env, _copy_memo(env, self._shared))
        except Exception as error:  # deepcopy raises whatever the env's fields raise
            raise _cannot_copy(self.name, error) from None

    def reset(self, seed: int) -> _EnvSim:
        if self._copyable:
            env = self._copy_env(self._template)
        else:
            import gymnasium

            env = gymnasium.make(self.env_id, **self._env_kwargs).unwrapped
        obs, _ = env.reset(seed=seed)
        return _EnvSim(env, self._convert(obs))

    def step(self, sim: _EnvSim, action: int) -> tuple[_EnvSim, float, bool, bool]:
        obs, reward, terminated, truncated, _ = sim.env.step(self._action_start + action)
        sim.obs = self._convert(obs)
        return sim, float(reward), bool(terminated), bool(truncated)

    def copy(self, sim: _EnvSim) -> _EnvSim:
        return _EnvSim(self._copy_env(sim.env), sim.obs)

    def observation(self, sim: _EnvSim) -> np.ndarray:
        return sim.obs.copy()

    def frame(self, sim: _EnvSim) -> None:
        return None

    def render(self, sim: _EnvSim) -> np.ndarray:
        if getattr(sim.env, "render_mode", None) != "rgb_array":
            raise ValueError(f"game {self.name!r}: make it with render_mode='rgb_array' to "
                             f"render its frames")
        return np.asarray(sim.env.render(), np.uint8)

    def text(self, sim: _EnvSim) -> str:
        return "observation " + np.array2string(sim.obs, precision=4, threshold=32,
                                                max_line_width=10_000)


class _MinAtarBackend:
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
            raise ValueError(f"game {name!r} needs the minatar package ({_one_line(error)}); "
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
        # to copy); the same RandomState API on PCG64 copies 10x faster.
        rng = np.random.RandomState(np.random.PCG64(seed))
        environment = copy.deepcopy(self._template, self._memo(self._template, rng))
        environment.reset()
        return environment

    def step(self, environment, action: int) -> tuple[Any, float, bool, bool]:
        reward, done = environment.act(self._actions[action])
        return environment, float(reward), bool(done), False

    def copy(self, environment):
        return copy.deepcopy(environment, self._memo(environment, _copy_rng(environment.random)))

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


@dataclass(frozen=True)
class _AtariSim:
    """An Atari state between agent steps. Immutable: clones share it."""

    snapshot: Any  # ale_py.ALEState, cloned with its RNG
    frames: tuple[np.ndarray, ...]  # frame_stack x [84, 84] uint8, read-only, oldest first
    last_action: Any  # ale_py.Action of the last emulated frame (what a sticky frame repeats)
    episode_frame: int  # frames emulated since the reset (keys the sticky-action draws)
    seed: int  # the episode's seed
    lives: int


_MASK64 = (1 << 64) - 1


def _sticky_uniform(seed: int, frame: int) -> float:
    """A uniform [0, 1) draw for frame ``frame`` of the episode seeded ``seed`` (splitmix64 of
    both): a pure function, so clones need no generator state to repeat the same future."""
    z = (seed * 0x9E3779B97F4A7C15 + (frame + 1) * 0xD1B54A32D192ED03) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return ((z ^ (z >> 31)) >> 11) / float(1 << 53)


def _area_taps(size_in: int, size_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Shrinking by area averaging (what cv2.INTER_AREA computes, without needing OpenCV) as
    taps: output pixel i is ``sum_k weight[i, k] * input[index[i, k]]``.

    Taps rather than a [size_out, size_in] matrix product: a BLAS call of that size is 100x
    slower when BLAS threads compete with other processes for the cores.

    Returns:
        index: [size_out, K] int64, weight: [size_out, K] float32 (rows sum to 1).
    """
    scale = size_in / size_out
    edges = np.arange(size_out + 1) * scale
    pixels = np.arange(size_in)
    overlap = (np.minimum(edges[1:, None], pixels[None, :] + 1)
               - np.maximum(edges[:-1, None], pixels[None, :]))
    dense = np.clip(overlap, 0.0, None) / scale  # [size_out, size_in]
    taps = int((dense > 0).sum(axis=1).max())
    index = np.zeros((size_out, taps), np.int64)
    weight = np.zeros((size_out, taps), np.float32)
    for i, row in enumerate(dense):
        nonzero = np.flatnonzero(row > 0)
        index[i, :len(nonzero)] = nonzero
        weight[i, :len(nonzero)] = row[nonzero]
    return index, weight


class _AtariBackend:
    """``ALE/<Game>-v5`` at frame skip 1 in one shared emulator; preprocessing as gymnasium's
    AtariPreprocessing (noop_max, frame_skip with a max over the last two frames, grayscale,
    area resize) plus a frame stack."""

    def __init__(self, name: str, game: str, *, frame_skip: int, frame_stack: int,
                 screen_size: int, noop_max: int, repeat_action_probability: float,
                 full_action_space: bool, mode: int | None, difficulty: int | None):
        try:
            import ale_py
        except ImportError as error:
            raise ValueError(f"game {name!r} needs the ale-py package ({_one_line(error)}); "
                             f"install it with: pip install 'zeroplay[atari]'") from None
        import gymnasium

        for option, value, low in (("frame_skip", frame_skip, 1), ("frame_stack", frame_stack, 1),
                                   ("screen_size", screen_size, 1), ("noop_max", noop_max, 0)):
            if not isinstance(value, int) or value < low:
                raise ValueError(f"game {name!r}: {option} must be an int >= {low}, "
                                 f"got {value!r}")
        if not 0.0 <= repeat_action_probability < 1.0:
            raise ValueError(f"game {name!r}: repeat_action_probability must be in [0, 1), "
                             f"got {repeat_action_probability!r}")
        gymnasium.register_envs(ale_py)
        self.name = name
        self.env_id = f"ALE/{game}-v5"
        try:
            # Stickiness is the adapter's (see the module docstring), and so is the time limit.
            env = gymnasium.make(self.env_id, frameskip=1, repeat_action_probability=0.0,
                                 max_num_frames_per_episode=None, obs_type="grayscale",
                                 full_action_space=full_action_space, mode=mode,
                                 difficulty=difficulty)
        except gymnasium.error.Error as error:
            raise ValueError(f"unknown Atari game {game!r} (expected an ALE game such as Pong "
                             f"or Breakout, as in ALE/<Game>-v5): {_one_line(error)}") from None
        self._env = env.unwrapped
        self._ale = self._env.ale
        self._action_set = list(self._ale.getLegalActionSet() if full_action_space
                                else self._ale.getMinimalActionSet())
        self._noop = ale_py.Action.NOOP
        self.num_actions = len(self._action_set)
        self.frame_skip = frame_skip
        self.frame_stack = frame_stack
        self.noop_max = noop_max
        self.repeat_action_probability = float(repeat_action_probability)
        self.observation_shape = (frame_stack, screen_size, screen_size)
        self.max_episode_steps = ATARI_MAX_FRAMES // frame_skip
        height, width = self._ale.getScreenDims()
        self._row_index, row_weight = _area_taps(height, screen_size)  # [84, K]
        self._row_weight = row_weight[:, :, None]  # [84, K, 1]
        self._col_index, self._col_weight = _area_taps(width, screen_size)  # [84, K]
        # Resetting with a seed reloads the ROM (~0.1 s): initial states are kept per seed.
        self._initial: OrderedDict[int, _AtariSim] = OrderedDict()

    def _resize(self, screen: np.ndarray) -> np.ndarray:
        rows = (screen[self._row_index] * self._row_weight).sum(axis=1)  # [84, 160]
        small = (rows[:, self._col_index] * self._col_weight).sum(axis=-1)  # [84, 84]
        frame = np.clip(np.rint(small), 0, 255).astype(np.uint8)
        frame.flags.writeable = False
        return frame

    def reset(self, seed: int) -> _AtariSim:
        if seed in self._initial:
            self._initial.move_to_end(seed)
            return self._initial[seed]
        env, ale = self._env, self._ale
        env.reset(seed=seed)  # seeds ALE and env.np_random, reloads the ROM, resets the game
        noops = int(env.np_random.integers(1, self.noop_max + 1)) if self.noop_max else 0
        for _ in range(noops):  # as AtariPreprocessing: no-op frames, reset if the game ends
            ale.act(self._noop)
            if ale.game_over(with_truncation=False):
                ale.reset_game()
        frame = self._resize(ale.getScreenGrayscale())
        sim = _AtariSim(snapshot=env.clone_state(include_rng=True),
                        frames=(frame,) * self.frame_stack, last_action=self._noop,
                        episode_frame=int(ale.getEpisodeFrameNumber()), seed=int(seed),
                        lives=int(ale.lives()))
        self._initial[seed] = sim
        if len(self._initial) > 64:
            self._initial.popitem(last=False)
        return sim

    def step(self, sim: _AtariSim, action: int) -> tuple[_AtariSim, float, bool, bool]:
        env, ale = self._env, self._ale
        env.restore_state(sim.snapshot)
        requested = self._action_set[action]
        last, frame_number = sim.last_action, sim.episode_frame
        reward = 0.0
        terminated = False
        screens = []
        for t in range(self.frame_skip):
            sticky = (self.repeat_action_probability > 0.0 and _sticky_uniform(
                sim.seed, frame_number) < self.repeat_action_probability)
            last = last if sticky else requested
            reward += ale.act(last)
            frame_number += 1
            if ale.game_over(with_truncation=False):
                terminated = True
                break
            if t >= self.frame_skip - 2:  # the last two frames, max-pooled against flicker
                screens.append(ale.getScreenGrayscale())
        if not screens:  # the game ended within the skip: its final screen
            screens.append(ale.getScreenGrayscale())
        frame = self._resize(np.maximum.reduce(screens))
        new = _AtariSim(snapshot=env.clone_state(include_rng=True),
                        frames=sim.frames[1:] + (frame,), last_action=last,
                        episode_frame=frame_number, seed=sim.seed, lives=int(ale.lives()))
        return new, reward, terminated, False

    def copy(self, sim: _AtariSim) -> _AtariSim:
        return sim

    def observation(self, sim: _AtariSim) -> np.ndarray:
        return np.stack(sim.frames).astype(np.float32) / np.float32(255.0)

    def frame(self, sim: _AtariSim) -> np.ndarray:
        return sim.frames[-1]

    def render(self, sim: _AtariSim) -> np.ndarray:
        """The newest preprocessed frame (grayscale, 84 x 84) as RGB."""
        return np.repeat(np.asarray(sim.frames[-1], np.uint8)[..., None], 3, axis=-1)

    def text(self, sim: _AtariSim) -> str:
        return f"frame {sim.episode_frame}, lives {sim.lives}"


# ------------------------------------------------------------------------------------ the state


class GymnasiumState:
    """One moment of an episode; implements games.base.State for a single player.

    Attributes (read-only): ``terminated`` and ``truncated`` (how the episode ended; never both),
    ``seed`` (the episode's seed), ``episode_step`` (actions taken).
    """

    __slots__ = ("_game", "_sim", "_seed", "_history", "_length", "_return", "_reward",
                 "_terminated", "_truncated")

    def __init__(self, game: "GymnasiumGame", sim: Any, seed: int):
        self._game = game
        self._sim = sim
        self._seed = seed
        # History as an immutable linked list (previous, action): a clone shares it, so cloning
        # stays O(1) however long the episode.
        self._history: tuple | None = None
        self._length = 0
        self._return = 0.0
        self._reward = 0.0
        self._terminated = False
        self._truncated = False

    # ---------------------------------------------------------------------------- queries
    @property
    def terminated(self) -> bool:
        """The env reached a terminal state (no bootstrapping past it)."""
        return self._terminated

    @property
    def truncated(self) -> bool:
        """The episode was cut by the time limit before a terminal state (bootstrap here)."""
        return self._truncated

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def episode_step(self) -> int:
        return self._length

    def is_terminal(self) -> bool:
        return self._terminated or self._truncated

    def current_player(self) -> int:
        return TERMINAL if self.is_terminal() else 0

    def legal_actions_mask(self) -> np.ndarray:
        return np.full(self._game.num_actions, not self.is_terminal())

    def legal_actions(self) -> list[int]:
        return [] if self.is_terminal() else list(range(self._game.num_actions))

    def rewards(self) -> np.ndarray:
        """[1] float64: the reward of the last step (0 before the first)."""
        return np.array([self._reward])

    def returns(self) -> np.ndarray:
        """[1] float64: the undiscounted sum of the rewards so far (not only at the end)."""
        return np.array([self._return])

    def observation(self, player: int = 0) -> np.ndarray:
        if player != 0:
            raise ValueError(f"player {player}: expected 0 (a single-player game)")
        return self._game._backend.observation(self._sim)

    def frame(self) -> np.ndarray | None:
        """The newest uint8 frame (read-only; [84, 84] for Atari), or None where observations
        are not stacked frames (``game.frame_stack == 1``)."""
        return self._game._backend.frame(self._sim)

    def render(self) -> np.ndarray:
        """[H, W, 3] uint8: this moment as Gymnasium's ``rgb_array`` (a ``gym:`` game made with
        ``render_mode="rgb_array"``), MinAtar's grid in colours, or Atari's preprocessed frame."""
        return self._game._backend.render(self._sim)

    def history(self) -> list[int]:
        actions = []
        node = self._history
        while node is not None:
            node, action = node
            actions.append(action)
        return actions[::-1]

    # ------------------------------------------------------------------------------ moves
    def apply_action(self, action: int) -> None:
        game = self._game
        if self.is_terminal():
            raise ValueError(f"action {action}: the episode is already over")
        if not 0 <= action < game.num_actions:
            raise ValueError(f"action {action}: expected an action id in 0..{game.num_actions - 1}")
        action = int(action)
        self._sim, reward, terminated, truncated = game._backend.step(self._sim, action)
        self._history = (self._history, action)
        self._length += 1
        self._reward = reward
        self._return += reward
        self._terminated = terminated
        self._truncated = not terminated and (truncated or self._length >= game.max_game_length)

    def clone(self) -> "GymnasiumState":
        new = GymnasiumState.__new__(GymnasiumState)
        new._game = self._game
        new._sim = self._game._backend.copy(self._sim)
        new._seed = self._seed
        new._history = self._history
        new._length = self._length
        new._return = self._return
        new._reward = self._reward
        new._terminated = self._terminated
        new._truncated = self._truncated
        return new

    def __str__(self) -> str:
        end = " (terminated)" if self._terminated else " (truncated)" if self._truncated else ""
        head = (f"{self._game.name} seed {self._seed}, step {self._length}, "
                f"return {self._return:g}{end}")
        return head + "\n" + self._game._backend.text(self._sim)

    def __repr__(self) -> str:
        return (f"GymnasiumState({self._game.name}, seed={self._seed}, step={self._length}, "
                f"return={self._return:g})")


# -------------------------------------------------------------------------------------- the game


class GymnasiumGame:
    """A Gymnasium env as a single-player games.base.Game.

    Args:
        name: ``gym:<id>``, ``minatar:<game>`` or ``atari:<Game>`` (see the module docstring).
        seed: the episode seed of ``new_initial_state()`` and the root of ``episode_seed``.
        discount: the per-step discount search and targets use (default 0.997).
        max_episode_steps: episodes are truncated after this many actions; default the env
            spec's ``max_episode_steps``, 27,000 for Atari (108,000 frames), else 10,000.
        **options: ``gym:``: passed to the env's constructor. ``minatar:``: sticky_action_prob
            (0.1), difficulty_ramping (True), minimal_action_set (True). ``atari:``:
            frame_skip (4), frame_stack (4), screen_size (84), noop_max (30),
            repeat_action_probability (0.25), full_action_space (False), mode, difficulty.

    Raises:
        ValueError: an unknown name or option, a non-discrete action space, a missing package.
    """

    num_players = 1
    zero_sum = False
    symmetries: tuple[Symmetry, ...] = ()
    seeded_episodes = True  # games.base.EpisodicGame

    def __init__(self, name: str, *, seed: int = 0, discount: float = DEFAULT_DISCOUNT,
                 max_episode_steps: int | None = None, **options):
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"game {name!r}: seed must be an int >= 0, got {seed!r}")
        if not 0.0 < discount <= 1.0:
            raise ValueError(f"game {name!r}: discount must be in (0, 1], got {discount!r}")
        if max_episode_steps is not None and (
                not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1):
            raise ValueError(f"game {name!r}: max_episode_steps must be an int >= 1, got "
                             f"{max_episode_steps!r}")
        self.name = name
        self.seed = int(seed)
        self.discount = float(discount)
        self._options = dict(options, seed=self.seed, discount=self.discount,
                             max_episode_steps=max_episode_steps)
        self._backend = self._make_backend(name, options)
        self.kind = name.split(":", 1)[0]  # "gym", "minatar" or "atari"
        self.env_id: str = self._backend.env_id
        self.num_actions: int = self._backend.num_actions
        self.observation_shape: tuple[int, ...] = self._backend.observation_shape
        self.max_game_length = int(max_episode_steps or self._backend.max_episode_steps)
        self.frame_stack: int = self._backend.frame_stack
        # How a replay buffer can keep observations exactly and small: MinAtar's planes are 0/1
        # and Atari's frames are bytes (stored once each, see frame()); others need float32.
        self.observation_storage = np.uint8 if self.kind in ("minatar", "atari") else np.float32

    @staticmethod
    def _make_backend(name: str, options: dict) -> _Backend:
        prefix, _, rest = name.partition(":")
        if not rest or prefix + ":" not in PREFIXES:
            raise ValueError(f"unknown game {name!r}; expected gym:<id>, minatar:<game> or "
                             f"atari:<Game>")
        if prefix + ":" == GYM_PREFIX:
            return _GymBackend(name, rest, options)
        defaults = _MINATAR_OPTIONS if prefix + ":" == MINATAR_PREFIX else _ATARI_OPTIONS
        unknown = sorted(set(options) - set(defaults))
        if unknown:
            takes = ", ".join(["seed", "discount", "max_episode_steps", *defaults])
            raise ValueError(f"game {name!r} takes the options {takes}; got {', '.join(unknown)}")
        chosen = {**defaults, **options}
        if prefix + ":" == MINATAR_PREFIX:
            return _MinAtarBackend(name, rest, **chosen)
        return _AtariBackend(name, rest, **chosen)

    # ----------------------------------------------------------------------------- states
    def new_initial_state(self, seed: int | None = None) -> GymnasiumState:
        """The start of an episode: the env reset with ``seed`` (default: the game's seed)."""
        seed = self.seed if seed is None else seed
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"episode seed must be an int >= 0, got {seed!r}")
        return GymnasiumState(self, self._backend.reset(int(seed)), int(seed))

    def episode_seed(self, index: int) -> int:
        """The seed of episode ``index`` of a run seeded with the game's ``seed``: distinct
        indices give independent seeds, the same (seed, index) always the same one."""
        return int(np.random.SeedSequence([self.seed, int(index)]).generate_state(1)[0])

    def new_pool(self, capacity: int) -> ObjectStatePool:
        return ObjectStatePool(self, capacity)

    def state_from_actions(self, actions: list[int]) -> GymnasiumState:
        """Plays ``actions`` from ``new_initial_state()``; ValueError naming the first bad one."""
        return play_actions(self, actions)

    def frames_to_observation(self, frames: np.ndarray) -> np.ndarray:
        """[frame_stack, H, W] uint8 frames (oldest first) -> the float32 observation."""
        return np.asarray(frames).astype(np.float32) / np.float32(255.0)

    def check_cloneable(self, steps: int = 24) -> None:
        """Raises ValueError (saying to use --algo muzero) unless a clone taken mid-episode
        plays the same future as its original, interleaved step by step.

        A check on one short episode, not a proof; envs whose state cannot be copied at all
        fail here with the error ``clone()`` raises.
        """
        rng = np.random.default_rng(self.seed)
        state = self.new_initial_state()
        for _ in range(steps // 3):
            if state.is_terminal():
                break
            state.apply_action(int(rng.integers(self.num_actions)))
        clone = state.clone()
        for step in range(steps):
            if state.is_terminal() or clone.is_terminal():
                same = state.is_terminal() and clone.is_terminal()
            else:
                action = int(rng.integers(self.num_actions))
                state.apply_action(action)
                clone.apply_action(action)
                same = (state._reward == clone._reward and state.is_terminal()
                        == clone.is_terminal() and np.array_equal(state.observation(),
                                                                  clone.observation()))
            if not same:
                raise ValueError(f"{self.name}: a clone of a state played a different future "
                                 f"than the original ({step + 1} steps after cloning); "
                                 f"known-rules search needs exact clones: use --algo muzero")
            if state.is_terminal():
                return

    # ---------------------------------------------------------------------------- identity
    def __eq__(self, other) -> bool:
        return (isinstance(other, GymnasiumGame) and other.name == self.name
                and other._options == self._options)

    def __hash__(self) -> int:
        return hash((self.name, repr(sorted(self._options.items()))))

    def __reduce__(self):
        # Rebuilt from its name and options (an emulator handle does not pickle).
        return (_make, (self.name, self._options))

    def __repr__(self) -> str:
        args = "".join(f", {k}={v!r}" for k, v in sorted(self._options.items()) if v is not None)
        return f"GymnasiumGame({self.name!r}{args})"


def _make(name: str, options: dict) -> GymnasiumGame:
    return GymnasiumGame(name, **options)
