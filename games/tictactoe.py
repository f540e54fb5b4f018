"""Tic-tac-toe: gomoku on a 3 x 3 board with 3 in a row.

Cells (actions) 0..8 row-major, player 0 (X) first::

    0 1 2
    3 4 5
    6 7 8
"""

from __future__ import annotations

from .gomoku import Gomoku, GomokuState

__all__ = ["TicTacToe", "TicTacToeState"]

TicTacToeState = GomokuState


class TicTacToe(Gomoku):
    """Tic-tac-toe; a State is a GomokuState of size 3."""

    name = "tictactoe"

    def __init__(self):
        super().__init__(size=3, k=3)

    def _options(self) -> dict:
        return {}
