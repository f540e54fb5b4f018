"""PettingZoo classic environments as games.base.Game, for known-rules search.

``PettingZooGame("connect_four_v3")`` wraps one of PettingZoo's perfect-information, turn-based
classic AEC environments so that the engine can search it like a native game. Each State holds
its own *raw* (unwrapped) environment instance; the adapter checks legality itself, so
PettingZoo's wrappers (TerminateIllegal, AssertOutOfBounds, OrderEnforcing) are not used.

Observations are the environment's ``observe(agent)["observation"]`` planes moved from PettingZoo's
channels-last ``[H, W, C]`` to channels-first ``[C, H, W]`` and cast to float32: plane ``c`` of
``observation(p)`` is ``observe(agent_p)["observation"][:, :, c]``. The planes mean what the
environment says they mean (connect four and tic-tac-toe: the player's own pieces, then the
opponent's; go: 16 planes of stone history then the colour plane; chess: the 111 AlphaZero planes,
mirrored for black).

Cloning. PettingZoo's classic envs built on ``gymnasium.utils.EzPickle`` (connect_four_v3, go_v6,
chess_v6 in PettingZoo 1.28) are rebuilt from their constructor arguments by ``copy.deepcopy``
and ``pickle``: the copy is a fresh, not even reset, environment and the board is silently lost
(tictactoe_v3 pickles its ``__dict__`` and copies correctly). ``State.clone`` therefore never
deep-copies the environment object: it makes a new instance of the same class without calling
its constructor and deep-copies the instance ``__dict__``, sharing only the fields that never
change during a game (spaces, metadata, agent names). That copies the board, the move stacks,
the agent selector and the reward dicts in one pass, with aliasing between them kept.
``PettingZooGame(..., clone="replay")`` instead rebuilds a fresh environment and replays the
action history: slower (cost grows with the game's length) but independent of the environment's
internals; the tests check that both agree.

Go's environment keeps its board size in module globals of ``pettingzoo.classic.go.go_base``
(set by each constructor), so two go games of different sizes in one process would corrupt each
other; the adapter restores the globals before every go step.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..base import TERMINAL, Symmetry
from ..pool import ObjectStatePool, play_actions

# PettingZoo classic environments of the installed version (1.28) that are perfect-information,
# turn-based and two-player zero-sum: the ones known-rules search can use.
SUPPORTED = ("tictactoe_v3", "connect_four_v3", "go_v6", "chess_v6")

# Classic environments that exist but cannot be searched with known rules, and why.
_UNSUPPORTED = {
    "hanabi_v5": "imperfect information (hidden cards) and cooperative",
    "leduc_holdem_v4": "imperfect information (hidden cards) with chance",
    "texas_holdem_v4": "imperfect information (hidden cards) with chance",
    "texas_holdem_no_limit_v6": "imperfect information (hidden cards) with chance",
    "rps_v2": "simultaneous moves",
    "gin_rummy_v4": "imperfect information; removed from PettingZoo",
    "go_v5": "not in this PettingZoo version (use go_v6)",
}

# Instance fields that stay the same for a whole game: shared between clones, not copied.
_SHARED_FIELDS = frozenset({
    "observation_spaces", "action_spaces", "metadata", "possible_agents", "render_mode",
    "screen", "clock", "screen_height", "screen_width", "screen_scaling", "BOARD_SIZE",
    "cell_size", "bg_image", "piece_images",
})


# --------------------------------------------------------------------------- per-environment facts


def _ttt_legal(raw) -> list[int]:
    return raw.board.legal_moves()


def _ttt_text(raw) -> str:
    marks = {0: ".", 1: "X", 2: "O"}
    squares = raw.board.squares  # column-major: square 3*c + r is row r, column c
    return "\n".join(" ".join(marks[squares[r + 3 * c]] for c in range(3)) for r in range(3))


def _c4_legal(raw) -> list[int]:
    return raw._legal_moves()


def _c4_text(raw) -> str:
    marks = {0: ".", 1: "X", 2: "O"}
    rows = [" ".join(marks[raw.board[7 * r + c]] for c in range(7)) for r in range(6)]
    return "\n".join(rows + ["0 1 2 3 4 5 6"])


def _go_legal(raw) -> list[int]:
    return [int(a) for a in raw.next_legal_moves]


def _go_text(raw) -> str:
    marks = {0: ".", 1: "X", -1: "O"}  # X = black (first player), O = white
    return "\n".join(" ".join(marks[int(v)] for v in row) for row in raw._go.board)


def _go_prepare(raw) -> None:
    from pettingzoo.classic.go import go_base

    if go_base.N != raw._N:
        raw._overwrite_go_global_variables(board_size=raw._N)


def _go_end_by_score(raw) -> None:
    """Ends the game at the adapter's move cap, scored by area as at a normal end."""
    raw.terminations = dict.fromkeys(raw.agents, True)
    raw.rewards = raw._convert_to_dict(raw._encode_rewards(raw._go.result()))
    raw.next_legal_moves = [raw._N * raw._N]
    raw._accumulate_rewards()


def _chess_legal(raw) -> list[int]:
    from pettingzoo.classic.chess import chess_utils

    return chess_utils.legal_moves(raw.board)


@dataclass(frozen=True)
class _EnvFacts:
    registry_id: str  # id in pettingzoo's registry, for pettingzoo.make("aec", ...)
    max_game_length: Callable[[Any], int]  # from the raw env
    legal_actions: Callable[[Any], list[int]]  # legal action ids of the agent to move
    text: Callable[[Any], str] | None  # board as plain text (None: the env's ansi render)
    prepare: Callable[[Any], None] | None = None  # run before each step
    end_at_cap: Callable[[Any], None] | None = None  # ends the game at max_game_length


_FACTS = {
    "tictactoe_v3": _EnvFacts("classic/tictactoe-v3", lambda raw: 9, _ttt_legal, _ttt_text),
    "connect_four_v3": _EnvFacts("classic/connect_four-v3", lambda raw: 42, _c4_legal, _c4_text),
    # Two passes end go; nothing else bounds it (no superko), so the adapter caps it at 4 N^2
    # moves and scores the position there.
    "go_v6": _EnvFacts("classic/go-v6", lambda raw: 4 * raw._N * raw._N, _go_legal, _go_text,
                       prepare=_go_prepare, end_at_cap=_go_end_by_score),
    # The env ends a game as soon as a draw can be claimed (50-move rule, threefold repetition),
    # so no game is longer than 5949 moves (11898 plies).
    "chess_v6": _EnvFacts("classic/chess-v6", lambda raw: 11898, _chess_legal, None),
}


def _check_env_name(env_name: str) -> _EnvFacts:
    if env_name in _FACTS:
        return _FACTS[env_name]
    supported = ", ".join(SUPPORTED)
    if env_name in _UNSUPPORTED:
        raise ValueError(f"PettingZoo env {env_name!r} is not supported ({_UNSUPPORTED[env_name]});"
                         f" expected one of: {supported}")
    raise ValueError(f"unknown PettingZoo env {env_name!r}; expected one of: {supported}")


def _spec(pettingzoo, registry_id: str):
    """The installed PettingZoo's registry entry for ``registry_id``. A PettingZoo release
    without this version of the env (1.27 has go_v5, not go_v6) is a one-line ValueError that
    names the versions it has, rather than the registry's traceback."""
    try:
        return pettingzoo.spec("aec", registry_id)
    except pettingzoo.env_registry.exceptions.PettingZooRegistryError as error:
        raise ValueError(f"PettingZoo {getattr(pettingzoo, '__version__', '?')} has no "
                         f"{registry_id} ({error}); zeroplay's adapter is written for "
                         f"pettingzoo>=1.28") from None


# --------------------------------------------------------------------------------------- copying


def _copy_env(raw):
    """An independent copy of a raw PettingZoo env: its __dict__ deep-copied, constructor not run
    (EzPickle's __reduce__, which rebuilds an empty env, is bypassed)."""
    fields = raw.__dict__
    memo = {id(value): value for key, value in fields.items() if key in _SHARED_FIELDS}
    new = object.__new__(type(raw))
    new.__dict__.update(copy.deepcopy(fields, memo))
    return new


# ------------------------------------------------------------------------------------- the state


class PettingZooState:
    """One position of a PettingZoo classic game: a raw env instance and the actions played.

    Implements games.base.State. Player ``i`` is the env's ``possible_agents[i]``.
    """

    truncated = False  # a classic game ends by its rules (go at the move cap: by the score)

    def __init__(self, game: "PettingZooGame", env, history: list[int]):
        self._game = game
        self._env = env
        self._history = history
        self._mask: np.ndarray | None = None  # cached legal mask of this position

    # ----------------------------------------------------------------------------- queries
    def current_player(self) -> int:
        if self.is_terminal():
            return TERMINAL
        return self._game._agent_index[self._env.agent_selection]

    def is_terminal(self) -> bool:
        env = self._env
        agent = env.agent_selection
        return bool(env.terminations[agent] or env.truncations[agent])

    def legal_actions_mask(self) -> np.ndarray:
        if self._mask is None:
            mask = np.zeros(self._game.num_actions, dtype=bool)
            if not self.is_terminal():
                mask[self._game._facts.legal_actions(self._env)] = True
            self._mask = mask
        return self._mask.copy()

    def legal_actions(self) -> list[int]:
        return np.flatnonzero(self.legal_actions_mask()).tolist()

    def returns(self) -> np.ndarray:
        if not self.is_terminal():
            return np.zeros(self._game.num_players)
        cumulative = self._env._cumulative_rewards
        return np.array([float(cumulative[a]) for a in self._game._agents])

    def rewards(self) -> np.ndarray:
        if not self._history:
            return np.zeros(self._game.num_players)
        rewards = self._env.rewards
        return np.array([float(rewards.get(a, 0.0)) for a in self._game._agents])

    def observation(self, player: int) -> np.ndarray:
        planes = self._env.observe(self._game._agents[player])["observation"]
        return self._game._to_channels_first(planes)

    def history(self) -> list[int]:
        return list(self._history)

    # ------------------------------------------------------------------------------ moves
    def apply_action(self, action: int) -> None:
        if self.is_terminal():
            raise ValueError(f"action {action}: the game is already over")
        if not 0 <= action < self._game.num_actions:
            raise ValueError(
                f"action {action}: expected an action id in 0..{self._game.num_actions - 1}")
        if not self._legal_mask_view()[action]:
            raise ValueError(f"action {action}: illegal here; legal actions are "
                             f"{self.legal_actions()}")
        facts = self._game._facts
        if facts.prepare is not None:
            facts.prepare(self._env)
        self._env.step(int(action))
        self._history.append(int(action))
        self._mask = None
        self._retire_dead_agents()
        if (facts.end_at_cap is not None and not self.is_terminal()
                and len(self._history) >= self._game.max_game_length):
            facts.end_at_cap(self._env)

    def _legal_mask_view(self) -> np.ndarray:
        self.legal_actions_mask()
        return self._mask

    def _retire_dead_agents(self) -> None:
        """Steps agents that are done while others play on with None, as the AEC API asks.

        The supported games end for all players at once, so this only matters for envs where
        one agent can drop out mid-game.
        """
        env = self._env
        while env.agents and (env.terminations[env.agent_selection]
                              or env.truncations[env.agent_selection]):
            if all(env.terminations[a] or env.truncations[a] for a in env.agents):
                return  # the game is over for everyone: keep the final rewards readable
            env.step(None)

    def clone(self) -> "PettingZooState":
        if self._game.clone_method == "replay":
            state = self._game._fresh_state()
            for action in self._history:
                state.apply_action(action)
            return state
        state = PettingZooState(self._game, _copy_env(self._env), list(self._history))
        state._mask = self._mask
        return state

    def __str__(self) -> str:
        if self._game._facts.text is None and self._env.render_mode == "ansi":
            return str(self._env.render())
        if self._game._facts.text is not None:
            return self._game._facts.text(self._env)
        return "moves: " + " ".join(map(str, self._history))

    def __repr__(self) -> str:
        return f"PettingZooState({self._game.name}, history={self._history})"


# -------------------------------------------------------------------------------------- the game


class PettingZooGame:
    """A PettingZoo classic AEC environment as a games.base.Game.

    Args:
        env_name: one of ``SUPPORTED`` (the PettingZoo module name, e.g. ``"connect_four_v3"``).
        clone: ``"copy"`` (default: deep-copy the env's state) or ``"replay"`` (rebuild a fresh
            env and replay the history).
        **env_kwargs: passed to the env's constructor, e.g. ``board_size=5`` for go_v6.
            ``render_mode`` may only be None or "ansi" (a graphical renderer cannot be cloned).

    Raises:
        ValueError: for an unknown or unsupported env name or a bad argument.
    """

    zero_sum = True
    symmetries: tuple[Symmetry, ...] = ()
    discount = 1.0
    frame_stack = 1
    observation_storage = np.float32
    seeded_episodes = False  # a classic game has one fixed start

    def __init__(self, env_name: str, *, clone: str = "copy", **env_kwargs):
        self._facts = _check_env_name(env_name)
        if clone not in ("copy", "replay"):
            raise ValueError(f"clone must be 'copy' or 'replay', got {clone!r}")
        render_mode = env_kwargs.pop("render_mode", None)
        if render_mode not in (None, "ansi"):
            raise ValueError(f"render_mode must be None or 'ansi' here, got {render_mode!r}")
        self.env_name = env_name
        self.clone_method = clone
        self._env_kwargs = dict(env_kwargs)
        # The name games.make takes; the constructor arguments are the game's options.
        self.name = f"pettingzoo:{env_name}"

        import pettingzoo

        spec = _spec(pettingzoo, self._facts.registry_id)
        creator_kwargs = dict(env_kwargs)
        # Build with the ansi renderer where the env has one, so that str(state) can use it.
        probe = self._make(pettingzoo, spec, creator_kwargs)
        if self._facts.text is None and "ansi" in probe.metadata.get("render_modes", ()):
            creator_kwargs["render_mode"] = "ansi"
            probe = self._make(pettingzoo, spec, creator_kwargs)
        self._creator_kwargs = creator_kwargs
        probe.reset()
        self._template = probe

        self._agents: tuple[str, ...] = tuple(probe.possible_agents)
        self._agent_index = {agent: i for i, agent in enumerate(self._agents)}
        self.num_players = len(self._agents)
        agent0 = self._agents[0]
        self.num_actions = int(probe.action_space(agent0).n)
        planes_shape = probe.observation_space(agent0)["observation"].shape
        self._channels_last = len(planes_shape) == 3
        self.observation_shape = (
            (planes_shape[2], planes_shape[0], planes_shape[1]) if self._channels_last
            else tuple(planes_shape))
        self.max_game_length = int(self._facts.max_game_length(probe))

    @staticmethod
    def _make(pettingzoo, spec, kwargs):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            try:
                return pettingzoo.make("aec", spec, **kwargs).unwrapped
            except TypeError as error:
                raise ValueError(f"bad arguments for {spec.id}: {kwargs}: {error}") from error
            except pettingzoo.env_registry.exceptions.FailedToImport as error:
                raise ImportError(
                    f"{spec.id} could not be imported: PettingZoo's classic envs need pygame-ce,"
                    " and chess_v6 needs chess as well (pip install pygame-ce chess)"
                ) from error

    def _to_channels_first(self, planes: np.ndarray) -> np.ndarray:
        planes = np.asarray(planes)
        if self._channels_last:
            planes = np.moveaxis(planes, -1, 0)
        return np.ascontiguousarray(planes, dtype=np.float32)

    def _fresh_state(self) -> PettingZooState:
        import pettingzoo

        spec = _spec(pettingzoo, self._facts.registry_id)
        env = self._make(pettingzoo, spec, self._creator_kwargs)
        env.reset()
        return PettingZooState(self, env, [])

    def new_initial_state(self) -> PettingZooState:
        if self.clone_method == "replay":
            return self._fresh_state()
        return PettingZooState(self, _copy_env(self._template), [])

    def check_cloneable(self) -> None:
        """Either clone method is exact: a deep copy of the env, or a replay of the history."""

    def new_pool(self, capacity: int) -> ObjectStatePool:
        return ObjectStatePool(self, capacity)

    def state_from_actions(self, actions: list[int]) -> PettingZooState:
        return play_actions(self, actions)

    def _options(self) -> dict:
        """The env's constructor arguments (two games are equal when env and options are)."""
        return dict(self._env_kwargs)

    def __eq__(self, other) -> bool:
        return (isinstance(other, PettingZooGame) and other.env_name == self.env_name
                and other._env_kwargs == self._env_kwargs)

    def __hash__(self) -> int:
        return hash((self.env_name, tuple(sorted(self._env_kwargs.items()))))

    def __repr__(self) -> str:
        args = "".join(f", {k}={v!r}" for k, v in sorted(self._env_kwargs.items()))
        return f"PettingZooGame({self.env_name!r}{args})"
