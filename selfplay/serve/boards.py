"""Positions as the page draws them: the board's cells, who moves, what is legal, and where each
action's visit share goes on the board; Gymnasium frames as PNG images."""

from __future__ import annotations

import base64
import struct
import zlib

import numpy as np

from games import play_actions

OTHELLO_PASS = 64


def board_shape(game) -> tuple[int, int]:
    """Rows and columns of a board game's grid (its observation planes)."""
    _, rows, cols = game.observation_shape
    return int(rows), int(cols)


def action_cells(game, state) -> list[int | None]:
    """[A]: the cell (row * cols + col) that shows each action, None for one drawn off the
    board (othello's pass). Connect4's moves show on the cell where the disc would land."""
    rows, cols = board_shape(game)
    if game.name == "connect4":
        cells = board_cells(state, rows, cols)
        shown = []
        for column in range(cols):
            empty = [r for r in range(rows) if cells[r * cols + column] == 0]
            shown.append((max(empty) if empty else 0) * cols + column)
        return shown
    return [a if a < rows * cols else None for a in range(game.num_actions)]


def board_cells(state, rows: int, cols: int) -> list[int]:
    """[rows * cols]: 0 empty, 1 a stone of the first player, 2 of the second."""
    planes = np.asarray(state.observation(0))
    return (planes[0].astype(int) + 2 * planes[1].astype(int)).reshape(rows * cols).tolist()


def describe(game, moves: list[int]) -> dict:
    """The position after ``moves`` (validated as ``zeroplay analyze`` validates them)."""
    state = play_actions(game, moves)
    rows, cols = board_shape(game)
    terminal = bool(state.is_terminal())
    return {
        "game": game.name,
        "actions": list(moves),
        "rows": rows,
        "cols": cols,
        "cells": board_cells(state, rows, cols),
        "to_play": None if terminal else int(state.current_player()),
        "legal": [] if terminal else np.flatnonzero(state.legal_actions_mask()).tolist(),
        "terminal": terminal,
        "returns": [float(r) for r in state.returns()] if terminal else None,
        "action_cells": action_cells(game, state),
        "column_moves": game.name == "connect4",
        "pass_action": OTHELLO_PASS if game.name == "othello" else None,
        "text": str(state),
    }


def png_data_url(rgb: np.ndarray) -> str:
    """An [H, W, 3] uint8 image as a ``data:image/png`` URL (no imaging library needed)."""
    image = np.ascontiguousarray(rgb, dtype=np.uint8)
    height, width = image.shape[:2]
    raw = b"".join(b"\x00" + image[y].tobytes() for y in range(height))  # filter 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    png = (b"\x89PNG\r\n\x1a\n"
           + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
