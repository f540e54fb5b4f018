"""A StatePool over State objects: the generic batched form for any game.

Native games have array pools stepped by compiled kernels; this one keeps one State object per
slot and steps them one by one. It serves adapted games (PettingZoo) and any user game, so that
known-rules search works with every game, fast or not.
"""

from __future__ import annotations

import numpy as np

from .base import TERMINAL, Game, State


class ObjectStatePool:
    """``capacity`` slots holding State objects; implements games.base.StatePool."""

    def __init__(self, game: Game, capacity: int):
        self.game = game
        self.capacity = capacity
        self._states: list[State | None] = [None] * capacity

    def set_state(self, slot: int, state: State) -> None:
        self._states[slot] = state.clone()

    def get_state(self, slot: int) -> State:
        return self._states[slot].clone()

    def copy(self, src: np.ndarray, dst: np.ndarray) -> None:
        for s, d in zip(src.tolist(), dst.tolist()):
            self._states[d] = self._states[s].clone()

    def apply(self, slots: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        reward = np.zeros(len(slots))
        terminal = np.zeros(len(slots), dtype=bool)
        for k, (slot, action) in enumerate(zip(slots.tolist(), actions.tolist())):
            state = self._states[slot]
            mover = state.current_player()
            state.apply_action(action)
            # Multi-player games end with their outcome; a single-player game's returns() is
            # the whole episode's, so its last step gets that step's reward like any other.
            terminal[k] = state.is_terminal()
            if terminal[k] and self.game.num_players > 1:
                reward[k] = state.returns()[mover]
            else:
                reward[k] = state.rewards()[mover]
        return reward, terminal

    def current_player(self, slots: np.ndarray) -> np.ndarray:
        return np.array([self._states[s].current_player() for s in slots.tolist()], dtype=np.int64)

    def legal_mask(self, slots: np.ndarray) -> np.ndarray:
        if len(slots) == 0:
            return np.zeros((0, self.game.num_actions), dtype=bool)
        return np.stack([self._states[s].legal_actions_mask() for s in slots.tolist()])

    def observations(self, slots: np.ndarray) -> np.ndarray:
        out = np.zeros((len(slots), *self.game.observation_shape), dtype=np.float32)
        for k, s in enumerate(slots.tolist()):
            state = self._states[s]
            player = state.current_player()
            out[k] = state.observation(player if player != TERMINAL else 0)
        return out

    def rollout(self, slots: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        values = np.zeros(len(slots))
        for k, s in enumerate(slots.tolist()):
            state = self._states[s].clone()
            player = state.current_player()
            if player == TERMINAL:
                continue
            total = 0.0
            discount = 1.0
            while not state.is_terminal():
                legal = np.flatnonzero(state.legal_actions_mask())
                state.apply_action(int(legal[rng.integers(len(legal))]))
                if self.game.num_players == 1:
                    total += discount * state.rewards()[0]
                    discount *= self.game.discount
            values[k] = state.returns()[player] if self.game.num_players > 1 else total
        return values


def play_actions(game: Game, actions: list[int]) -> State:
    """The state after ``actions`` from the initial state.

    Raises ValueError naming the position (1-based) and the action when one is out of range,
    illegal, or played after the end of the game.
    """
    state = game.new_initial_state()
    for i, action in enumerate(actions, start=1):
        if state.is_terminal():
            raise ValueError(f"move {i} ({action}): the game is already over")
        if not 0 <= action < game.num_actions:
            raise ValueError(
                f"move {i} ({action}): expected an action id in 0..{game.num_actions - 1}")
        if not state.legal_actions_mask()[action]:
            legal = state.legal_actions()
            raise ValueError(f"move {i} ({action}): illegal here; legal actions are {legal}")
        state.apply_action(action)
    return state
