"""PyTorch networks: the AlphaZero net, the MuZero model, categorical supports, and the network
as the engine's leaf evaluator. Shapes come in as arguments; nothing here imports selfplay."""

from .alphazero import AlphaZeroNet, build_alphazero_net
from .evaluator import NetworkEvaluator
from .muzero import InitialInference, MuZeroNet, RecurrentInference, min_max_scale
from .support import (inverse_value_transform, scalar_to_support, support_to_scalar,
                      value_transform)

__all__ = [
    "AlphaZeroNet",
    "build_alphazero_net",
    "MuZeroNet",
    "InitialInference",
    "RecurrentInference",
    "min_max_scale",
    "NetworkEvaluator",
    "scalar_to_support",
    "support_to_scalar",
    "value_transform",
    "inverse_value_transform",
]
