"""Batched MCTS: one search over B roots driven by a root evaluation and a step function.

Known rules (``KnownRulesModel``) and learned models are two step functions behind the same
``search``. The engine knows games only through their protocol and never imports networks.
"""

from .bots import Bot, MCTSBot, RandomBot, search_states
from .evaluators import MixedEvaluator, RolloutEvaluator
from .known_rules import KnownRulesModel
from .search import SearchOutput, considered_visit_schedule, masked_softmax, search
from .tree import Tree, keep_subtree
from .types import ILLEGAL_LOGIT, Evaluator, RootOutput, SearchModel, StepOutput

__all__ = [
    "Bot", "MCTSBot", "RandomBot", "search_states",
    "MixedEvaluator", "RolloutEvaluator",
    "KnownRulesModel",
    "SearchOutput", "considered_visit_schedule", "masked_softmax", "search",
    "Tree", "keep_subtree",
    "ILLEGAL_LOGIT", "Evaluator", "RootOutput", "SearchModel", "StepOutput",
]
