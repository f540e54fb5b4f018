"""The ``atari:<Game>`` backend: ``ALE/<Game>-v5`` preprocessed as gymnasium's
``AtariPreprocessing`` with frame stacking.

One emulator per game, shared by all its states; a state is an immutable record (the emulator
snapshot ``clone_state(include_rng=True)``, the stacked frames, the last action taken) and a
clone shares it. Every step restores the snapshot first. ALE's own sticky actions cannot be
restored exactly (``restore_state`` keeps the emulator's current last action, not the
snapshot's), so the backend runs ALE with ``repeat_action_probability=0`` and applies stickiness
itself, frame by frame as ALE v5 does: with probability p the previous frame's action is
repeated. The draw for frame t of an episode is a hash of (episode seed, t), so no random
generator needs copying. Not thread-safe: one game's states must be stepped from one thread
(every process makes its own game).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from .backend import one_line

# ALE v5's cap is 108,000 frames (30 minutes of play): 27,000 agent steps at frame skip 4.
ATARI_MAX_FRAMES = 108_000

ATARI_OPTIONS = {"frame_skip": 4, "frame_stack": 4, "screen_size": 84, "noop_max": 30,
                 "repeat_action_probability": 0.25, "full_action_space": False, "mode": None,
                 "difficulty": None}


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


class AtariBackend:
    """``ALE/<Game>-v5`` at frame skip 1 in one shared emulator; preprocessing as gymnasium's
    AtariPreprocessing (noop_max, frame_skip with a max over the last two frames, grayscale,
    area resize) plus a frame stack."""

    def __init__(self, name: str, game: str, *, frame_skip: int, frame_stack: int,
                 screen_size: int, noop_max: int, repeat_action_probability: float,
                 full_action_space: bool, mode: int | None, difficulty: int | None):
        try:
            import ale_py
        except ImportError as error:
            raise ValueError(f"game {name!r} needs the ale-py package ({one_line(error)}); "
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
                             f"or Breakout, as in ALE/<Game>-v5): {one_line(error)}") from None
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
