"""Games: the Game / State / StatePool protocols, the native games and the registry.

>>> import games
>>> game = games.make("connect4")
>>> state = game.new_initial_state()
"""

from .base import TERMINAL, EpisodicGame, Game, State, StatePool, Symmetry
from .pool import play_actions
from .registry import available, make

__all__ = ["EpisodicGame", "Game", "State", "StatePool", "Symmetry", "TERMINAL", "available", "make",
           "play_actions"]
