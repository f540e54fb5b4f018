"""PettingZoo adapters, both ways: PettingZoo classic envs as games.base.Game, and any Game as
a PettingZoo AEC env. The only part of ``games`` that imports pettingzoo and gymnasium."""

from .pettingzoo_env import GameAECEnv, to_pettingzoo
from .pettingzoo_game import SUPPORTED, PettingZooGame, PettingZooState

__all__ = ["SUPPORTED", "GameAECEnv", "PettingZooGame", "PettingZooState", "to_pettingzoo"]
