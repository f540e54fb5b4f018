"""PyTorch networks: the AlphaZero net, the MuZero model, categorical supports, the network as the
engine's leaf evaluator, and a MuZero network as the engine's step function (search inside a
learned model). Shapes come in as arguments; nothing here imports selfplay."""

from .alphazero import AlphaZeroNet, build_alphazero_net
from .evaluator import CachedEvaluator, NetworkEvaluator
from .learned_model import LearnedModel
from .muzero import (InitialInference, MuZeroNet, RecurrentInference, consistency_loss,
                     min_max_scale)
from .support import (inverse_value_transform, scalar_to_support, support_to_scalar,
                      value_transform)

__all__ = [
    "AlphaZeroNet",
    "build_alphazero_net",
    "MuZeroNet",
    "InitialInference",
    "RecurrentInference",
    "min_max_scale",
    "consistency_loss",
    "NetworkEvaluator",
    "CachedEvaluator",
    "LearnedModel",
    "scalar_to_support",
    "support_to_scalar",
    "value_transform",
    "inverse_value_transform",
]
