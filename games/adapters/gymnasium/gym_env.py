"""The ``gym:<id>`` backend: any registered Gymnasium env with a Discrete action space.

Each state owns its *unwrapped* env; a clone makes a new instance without running the
constructor and deep-copies its ``__dict__`` (spaces, spec and renderer shared), with numpy
random generators copied through their bit-generator state (much faster than deepcopy). That
bypasses ``EzPickle``'s ``__reduce__``, which would rebuild a fresh, reset env and silently
lose the state. The time limit is the adapter's, not a ``TimeLimit`` wrapper's.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from .backend import (ATARI_PREFIX, DEFAULT_MAX_EPISODE_STEPS, MINATAR_PREFIX, copy_rng,
                      one_line)

# Env instance fields that never change within an episode: shared between clones, not copied.
_SHARED_FIELDS = frozenset({"observation_space", "action_space", "metadata", "spec",
                            "render_mode", "screen", "clock", "window", "viewer"})
# Gymnasium's toy-text envs also keep constant tables (the transition table P is most of a
# FrozenLake's copy time).
_TOY_TEXT_MODULE = "gymnasium.envs.toy_text."
_TOY_TEXT_TABLES = frozenset({"P", "desc", "initial_state_distrib", "_cliff", "locs",
                              "locs_colors", "shape"})


def _cannot_copy(name: str, error: BaseException) -> ValueError:
    return ValueError(f"{name}: the environment's state cannot be copied exactly "
                      f"({type(error).__name__}: {one_line(error)}); known-rules search needs "
                      f"exact clones: use --algo muzero")


def _copy_memo(obj: Any, shared: frozenset[str]) -> dict[int, Any]:
    """A deepcopy memo for ``obj``'s fields: the ``shared`` ones and spaces map to themselves,
    random generators to fast copies (aliases between fields are kept, as deepcopy keeps them)."""
    import gymnasium

    memo: dict[int, Any] = {}
    for key, value in vars(obj).items():
        if key in shared or isinstance(value, gymnasium.Space):
            memo[id(value)] = value
        elif isinstance(value, (np.random.Generator, np.random.RandomState)):
            memo.setdefault(id(value), copy_rng(value))
    return memo


def _copy_instance(obj: Any, memo: dict[int, Any]) -> Any:
    """``obj``'s class without its constructor, and its ``__dict__`` deep-copied."""
    new = object.__new__(type(obj))
    new.__dict__.update(copy.deepcopy(obj.__dict__, memo))
    return new


class _EnvSim:
    """A gym env and its last observation (float32, read-only, shared by clones)."""

    __slots__ = ("env", "obs")

    def __init__(self, env, obs: np.ndarray):
        self.env = env
        self.obs = obs


class GymBackend:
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
                             f"{one_line(error)}") from None
        except TypeError as error:
            raise ValueError(f"game {name!r}: bad env options {env_kwargs}: "
                             f"{one_line(error)}") from None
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
