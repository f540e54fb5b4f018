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
that knows what its simulator state is and how to copy it, one module each (gym_env, minatar,
atari: their docstrings say how); game holds GymnasiumGame and GymnasiumState over a backend.

An env whose state cannot be copied raises a one-line ValueError from ``clone()``;
``game.check_cloneable()`` plays a short game on a state and on its clone and raises the same
error when they differ (a check, not a proof), for callers that need known rules up front.

Episodes and seeds. ``new_initial_state(seed=k)`` resets the env with seed ``k``: the same seed
gives the same episode under the same actions (clone included). ``new_initial_state()`` uses the
game's ``seed`` option (default 0), so ``state_from_actions`` replays deterministically. A
training run seeds its i-th episode with ``game.new_initial_state(seed=game.episode_seed(i))``:
``episode_seed`` mixes the game's seed and i with ``numpy.random.SeedSequence``.
So the game declares ``seeded_episodes`` (games.base.EpisodicGame).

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

from .backend import ATARI_PREFIX, GYM_PREFIX, MINATAR_PREFIX, PREFIXES
from .game import DEFAULT_DISCOUNT, GymnasiumGame, GymnasiumState, examples
from .minatar import MINATAR_GAMES

__all__ = ["ATARI_PREFIX", "DEFAULT_DISCOUNT", "GYM_PREFIX", "MINATAR_GAMES", "MINATAR_PREFIX",
           "PREFIXES", "GymnasiumGame", "GymnasiumState", "examples"]
