"""Batched MCTS: one search over B roots driven by a root evaluation and a step function.

Known rules (``KnownRulesModel``) and learned models are two step functions behind the same
``search``. The engine knows games only through their protocol and never imports networks.
"""

from .evaluators import MixedEvaluator, RolloutEvaluator
from .known_rules import KnownRulesModel
from .players import Player, RandomPlayer, SearchPlayer, search_states
from .search import SearchOutput, considered_visit_schedule, masked_softmax, search
from .tree import Tree, keep_subtree
from .types import ILLEGAL_LOGIT, Evaluator, RootOutput, SearchModel, StepOutput

__all__ = [
    "MixedEvaluator", "RolloutEvaluator",
    "KnownRulesModel",
    "Player", "RandomPlayer", "SearchPlayer", "search_states",
    "SearchOutput", "considered_visit_schedule", "masked_softmax", "search",
    "Tree", "keep_subtree",
    "ILLEGAL_LOGIT", "Evaluator", "RootOutput", "SearchModel", "StepOutput",
]
