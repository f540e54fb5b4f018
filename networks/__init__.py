"""PyTorch networks: the AlphaZero net. Shapes come in as arguments; nothing here imports
selfplay."""

from .alphazero import AlphaZeroNet, build_alphazero_net

__all__ = [
    "AlphaZeroNet",
    "build_alphazero_net",
]
