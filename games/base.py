"""The Game / State protocol every game implements, and the batched state pool used by search.

Modelled on OpenSpiel's State. A *state* is one position with its rules; a *game* holds the
static facts (number of actions, players, observation shape, maximum length, symmetries) and makes
initial states. A *pool* is a fixed number of state slots kept in arrays, stepped many at once:
known-rules search keeps one slot per tree node, so that B games are searched without stepping
Python objects one at a time.

Conventions (docs/architecture.md#contracts):
- ``current_player()`` is ``TERMINAL`` (-4, as in OpenSpiel) once the game is over.
- ``legal_actions_mask()`` is a numpy bool array of length ``num_actions``, True = legal.
- ``returns()`` has one value per player; for zero-sum games it sums to zero. For single-player
  games (Gymnasium) it is the undiscounted return so far, and ``rewards()`` the last step's.
- ``observation(player)`` is a float32 array of ``observation_shape`` from ``player``'s point of view.

Every game declares how its episodes start and end and how its observations are kept, so that
callers read these facts rather than probe for them: ``frame_stack``, ``observation_storage``,
``seeded_episodes`` and ``check_cloneable()`` on the game, ``truncated`` on a state. A board game
has one frame per observation kept as float32, a fixed initial position, states that clone
exactly and games that end only by the rules; environments (games.adapters.gymnasium) differ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np

TERMINAL = -4
"""current_player() of a finished game (OpenSpiel's kTerminalPlayerId)."""


@dataclass(frozen=True)
class Symmetry:
    """One symmetry of the board, for data augmentation.

    ``transform_observation`` maps observations ``[..., *observation_shape]`` to their image;
    a policy ``p`` maps to ``p[..., action_permutation]``: the transformed policy's entry ``i``
    is the original's entry ``action_permutation[i]``.
    """

    name: str
    action_permutation: np.ndarray  # [A] int64: new action i <- old action action_permutation[i]
    transform_observation: Callable[[np.ndarray], np.ndarray]

    def transform_policy(self, policy: np.ndarray) -> np.ndarray:
        """Applies the symmetry to policies or masks ``[..., A]``."""
        return policy[..., self.action_permutation]

    def transform_actions(self, actions: np.ndarray) -> np.ndarray:
        """Action ids (any shape) to their images: old action ``a`` is new action ``i`` where
        ``action_permutation[i] == a`` (the inverse of the permutation that moves policies)."""
        return np.argsort(self.action_permutation)[actions]


@runtime_checkable
class State(Protocol):
    """One position of a game. Mutable: ``apply_action`` changes it in place."""

    def current_player(self) -> int:
        """The player to move (0-based), or ``TERMINAL`` when the game is over."""

    def legal_actions_mask(self) -> np.ndarray:
        """[A] bool, True = legal. All False at a terminal state."""

    def legal_actions(self) -> list[int]:
        """The legal action ids, ascending."""

    def apply_action(self, action: int) -> None:
        """Plays ``action``; raises ValueError if it is not legal here."""

    def clone(self) -> "State":
        """An independent deep copy: playing on the copy leaves this state unchanged."""

    def is_terminal(self) -> bool: ...

    def returns(self) -> np.ndarray:
        """[P] float64: the final outcome per player (zeros before the end of the game)."""

    def rewards(self) -> np.ndarray:
        """[P] float64: reward per player received on the last transition (single-agent games)."""

    def observation(self, player: int) -> np.ndarray:
        """float32 array of ``game.observation_shape`` from ``player``'s point of view."""

    def history(self) -> list[int]:
        """The actions played from the initial state."""

    @property
    def truncated(self) -> bool:
        """The episode was cut (by a time limit) rather than ended by the rules: the value of a
        truncated state is not 0, so targets bootstrap there. False for board games."""

    def __str__(self) -> str:
        """The board drawn as text."""


@runtime_checkable
class StatePool(Protocol):
    """``capacity`` state slots in arrays, stepped in batches (the batched form of a game).

    Every method takes ``slots``: an int64 array of K slot indices (distinct where the method
    writes). Values are from the point of view of the player to move in each slot.
    """

    capacity: int

    def set_state(self, slot: int, state: State) -> None: ...

    def get_state(self, slot: int) -> State: ...

    def copy(self, src: np.ndarray, dst: np.ndarray) -> None:
        """Slot ``dst[k]`` becomes a copy of slot ``src[k]``."""

    def apply(self, slots: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Plays ``actions[k]`` in ``slots[k]`` (in place; actions must be legal).

        Returns ``(reward, terminal)``: reward [K] float64 for the player who moved (for
        two-player games the final return of that player when the move ended the game, else 0),
        terminal [K] bool.
        """

    def current_player(self, slots: np.ndarray) -> np.ndarray:
        """[K] int64, ``TERMINAL`` where over."""

    def legal_mask(self, slots: np.ndarray) -> np.ndarray:
        """[K, A] bool."""

    def observations(self, slots: np.ndarray) -> np.ndarray:
        """[K, *observation_shape] float32, each from the point of view of its player to move."""

    def rollout(self, slots: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """[K] float64: outcome of one uniformly random playout from each slot (slots unchanged),
        for the player to move there; 0 for a finished game. Slots may repeat: each entry is an
        independent playout. The same ``rng`` state gives the same outcomes."""


@runtime_checkable
class Game(Protocol):
    """Static facts about a game and a factory for states."""

    name: str
    num_actions: int  # number of distinct actions A
    num_players: int
    observation_shape: tuple[int, ...]
    max_game_length: int
    zero_sum: bool
    symmetries: tuple[Symmetry, ...]  # not including the identity
    discount: float  # 1.0 for board games
    frame_stack: int  # frames per observation ([frame_stack, H, W]); 1: not stacked frames
    # The numpy dtype (np.float32, np.uint8) observations keep exactly in a replay buffer.
    observation_storage: type
    # True: ``new_initial_state(seed=k)`` starts the episode seeded k and ``episode_seed(i)`` is
    # the seed of a run's i-th episode (environments, see EpisodicGame). False: one fixed start.
    seeded_episodes: bool

    def new_initial_state(self) -> State: ...

    def check_cloneable(self) -> None:
        """Raises ValueError (saying to use a learned model) unless states clone exactly, as
        known-rules search needs; returns at once for games whose states do by construction."""

    def new_pool(self, capacity: int) -> StatePool:
        """``capacity`` slots of this game's states, for batched known-rules search."""

    def state_from_actions(self, actions: list[int]) -> State:
        """Plays ``actions`` from the initial state; ValueError naming the first bad action."""


@runtime_checkable
class EpisodicGame(Game, Protocol):
    """A game with ``seeded_episodes``: each episode is drawn from a seed (an environment)."""

    seed: int  # the episode seed of new_initial_state() and the root of episode_seed

    def new_initial_state(self, seed: int | None = None) -> State:
        """The start of the episode seeded ``seed`` (default: the game's ``seed``)."""

    def episode_seed(self, index: int) -> int:
        """The seed of episode ``index`` of a run seeded with the game's ``seed``."""
