"""GymnasiumGame and GymnasiumState: a Gymnasium env as a single-player games.base.Game, over
the backend of its kind (gym_env, minatar, atari); see the package docstring."""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np

from ...base import TERMINAL, Symmetry
from ...pool import ObjectStatePool, play_actions
from .atari import ATARI_OPTIONS, AtariBackend
from .backend import ATARI_PREFIX, GYM_PREFIX, MINATAR_PREFIX, PREFIXES, Backend
from .gym_env import GymBackend
from .minatar import MINATAR_GAMES, MINATAR_OPTIONS, MinAtarBackend

DEFAULT_DISCOUNT = 0.997  # MuZero's Atari discount; also the default for the other kinds


def examples() -> list[str]:
    """A few names ``games.make`` takes, for listings: only those whose package is installed
    (found without importing it)."""
    names = [GYM_PREFIX + "CartPole-v1", GYM_PREFIX + "Acrobot-v1"]
    if importlib.util.find_spec("minatar") is not None:
        names += [MINATAR_PREFIX + game for game in MINATAR_GAMES]
    if importlib.util.find_spec("ale_py") is not None:
        names += [ATARI_PREFIX + "Pong", ATARI_PREFIX + "Breakout"]
    return names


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
    def _make_backend(name: str, options: dict) -> Backend:
        prefix, _, rest = name.partition(":")
        if not rest or prefix + ":" not in PREFIXES:
            raise ValueError(f"unknown game {name!r}; expected gym:<id>, minatar:<game> or "
                             f"atari:<Game>")
        if prefix + ":" == GYM_PREFIX:
            return GymBackend(name, rest, options)
        defaults = MINATAR_OPTIONS if prefix + ":" == MINATAR_PREFIX else ATARI_OPTIONS
        unknown = sorted(set(options) - set(defaults))
        if unknown:
            takes = ", ".join(["seed", "discount", "max_episode_steps", *defaults])
            raise ValueError(f"game {name!r} takes the options {takes}; got {', '.join(unknown)}")
        chosen = {**defaults, **options}
        if prefix + ":" == MINATAR_PREFIX:
            return MinAtarBackend(name, rest, **chosen)
        return AtariBackend(name, rest, **chosen)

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
