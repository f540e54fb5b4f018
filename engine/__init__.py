"""Batched MCTS: one search over B roots driven by a root evaluation and a step function.

Two entry points over one simulation core: ``puct_search`` (AlphaZero / MuZero) and
``gumbel_search`` (Gumbel MuZero), each with its own keyword knobs. Known rules
(``KnownRulesModel``) and learned models are two step functions behind the same search. The
engine knows games only through their protocol and never imports networks.
"""

from .evaluators import MixedEvaluator, RolloutEvaluator
from .gumbel import gumbel_search
from .known_rules import KnownRulesModel
from .players import Player, RandomPlayer, SearchPlayer, search_states
from .puct import puct_search
from .search import SearchOutput, considered_visit_schedule, masked_softmax
from .tree import Tree, keep_subtree
from .types import ILLEGAL_LOGIT, Evaluator, RootOutput, SearchModel, StepOutput

__all__ = [
    "MixedEvaluator", "RolloutEvaluator",
    "KnownRulesModel",
    "Player", "RandomPlayer", "SearchPlayer", "search_states",
    "puct_search", "gumbel_search",
    "SearchOutput", "considered_visit_schedule", "masked_softmax",
    "Tree", "keep_subtree",
    "ILLEGAL_LOGIT", "Evaluator", "RootOutput", "SearchModel", "StepOutput",
]
