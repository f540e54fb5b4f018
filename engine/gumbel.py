"""Gumbel search (Gumbel MuZero, Danihelka et al. 2022): Gumbel-top-m sampling at the root,
sequential halving over the sampled actions, deterministic selection inside the tree, and the
completed-Q improved policy as the target."""

from __future__ import annotations

import math

import numpy as np

from . import kernels
from .search import Roots, SearchOutput, considered_visit_schedule, kept_on, output, simulate, \
    simulate_in_batches, solver_allowed, start
from .tree import Tree
from .types import SearchModel


def gumbel_search(
    model: SearchModel,
    *,
    num_simulations: int,
    rng: np.random.Generator,
    tree: Tree | None = None,
    node_capacity: int | None = None,
    max_considered_actions: int = 16,
    gumbel_scale: float = 1.0,
    c_visit: float = 50.0,
    c_scale: float = 1.0,
    q_bounds: tuple[float, float] | str | None = None,
    target_q_bounds: tuple[float, float] | str | None = "same",
    solver: bool | None = None,
    batch_rounds: bool = False,
) -> SearchOutput:
    """Searches the model's B roots with Gumbel MuZero's rules, ``num_simulations`` each.

    There is no root noise (the Gumbel draws explore) and no temperature: the move is the
    considered action with the best g + logits + sigma(completed Q) among the most visited.

    Args:
      model: the world (known rules or a learned model), see ``engine.types.SearchModel``; its
        batch size B and number of actions A shape everything below.
      num_simulations: simulations per root.
      rng: the only source of randomness (the Gumbel draws, [B, A] per search).
      tree: a tree with every row empty (sequential halving assumes unvisited root edges), for
        a caller that watches the tree while it fills; None makes one.
      node_capacity: nodes per row when a new tree is made (default: the model's
        ``node_capacity`` if it has one, else ``num_simulations + 1``).
      max_considered_actions: m, actions sampled without replacement at the root (Gumbel
        MuZero: 16; all legal ones where fewer).
      gumbel_scale: scale of the Gumbel draws (0 = deterministic top-m by prior).
      c_visit, c_scale: sigma(q) = (c_visit + max visits) * c_scale * q (Gumbel MuZero: 50, 1).
      q_bounds: fixed bounds (lo, hi) for the rescaling of the completed Q to [0, 1] at the
        root and inside the tree, e.g. (-1, 1) for board games; None rescales over each node's
        own Q values (mctx), which turns a tiny gap between noisy Q values into a full unit;
        "tree" over the node's Q values and the tree's min and max Q so far (MuZero's
        MinMaxStats, LightZero's Gumbel trees), for unbounded returns: a node's gap keeps its
        size against the gaps the search has seen elsewhere.
      target_q_bounds: the rescaling of the completed Q in the returned ``policy`` alone (the
        improved policy that trains a policy head), in the same forms as ``q_bounds``;
        ``"same"`` (the default) as ``q_bounds``, Gumbel MuZero's one rescaling for both. The
        search's descents, its sequential halving and its ``action`` keep ``q_bounds``: a
        search can pick its moves over the tree's range and teach over each node's own.
      solver: MCTS-Solver, as in ``engine.puct_search``: at a root proven won (drawn, lost) the
        action, ``policy`` and ``action_policy`` keep only the edges proven at that value (the
        improved policy renormalised over them); at an unproven root the proven-lost edges get
        no mass. None = on exactly where the model's terminals are exact.
      batch_rounds: one model call per round of sequential halving (the simulations that
        share a root visit target, one per considered action, each into its own subtree)
        instead of one per simulation: B x m leaves in a call where there were B, e.g. 7 calls
        for 16 simulations over 3 actions. The same leaves but for which actions a new phase
        keeps: the best at the round's start, as the paper's sequential halving has it, where
        one by one each pick sees the backups before it (mctx); with ``q_bounds="tree"`` a
        round's descents also see the tree's range from its start.

    Returns:
      A SearchOutput: ``action`` [B], ``visit_counts`` [B, A], ``policy`` [B, A] (the improved
      policy softmax(logits + sigma(completed Q))), ``action_policy`` [B, A] (one-hot on the
      action), ``root_value`` [B], ``raw_root_value`` [B], ``q_values`` [B, A], ``proven``
      [B] and the ``tree``; row i depends only on row i of the model and of the random draws.
    """
    if tree is not None and np.any(tree.num_nodes > 0):
        raise ValueError("Gumbel search starts from fresh roots; pass tree=None (sequential "
                         "halving assumes unvisited root edges)")
    q_lo, q_hi, tree_bounds = _check_q_bounds(q_bounds)
    target = None if _same(target_q_bounds) else _check_q_bounds(target_q_bounds)
    roots = start(model, num_simulations=num_simulations, tree=tree,
                  node_capacity=node_capacity, solver=solver)
    batch, num_actions = roots.prior.shape
    draws = gumbel_scale * rng.gumbel(size=(batch, num_actions))
    num_considered = np.minimum(max_considered_actions, roots.tree.legal[:, 0, :].sum(axis=1))
    schedules = [considered_visit_schedule(int(m), num_simulations) for m in num_considered]
    root = kernels.RootInputs(roots.prior, draws, np.zeros(batch, np.int64), roots.active)
    gumbel = kernels.GumbelKnobs(float(c_visit), float(c_scale), q_lo, q_hi, tree_bounds)
    if batch_rounds:
        simulate_in_batches(model, roots, num_simulations, root, kernels.MODE_GUMBEL,
                            kernels.NO_PUCT, gumbel, num_simulations, schedules)
    else:
        simulate(model, roots, num_simulations, root, kernels.MODE_GUMBEL, kernels.NO_PUCT,
                 gumbel, schedules)
    target_knobs = gumbel if target is None else kernels.GumbelKnobs(
        float(c_visit), float(c_scale), *target)
    return _output(roots, root, gumbel, target_knobs)


def _same(target_q_bounds) -> bool:
    return isinstance(target_q_bounds, str) and target_q_bounds == "same"


def _check_q_bounds(q_bounds) -> tuple[float, float, bool]:
    """``q_bounds`` as the kernels take them: (0, 0) for per-node rescaling, True to widen it
    to the tree's range."""
    if q_bounds is None:
        return 0.0, 0.0, False
    if isinstance(q_bounds, str):
        if q_bounds != "tree":
            raise ValueError(f"q_bounds must be None, \"tree\" or a pair (lo, hi), got "
                             f"{q_bounds!r}")
        return 0.0, 0.0, True
    try:
        lo, hi = (float(x) for x in q_bounds)
    except (TypeError, ValueError):
        raise ValueError(f"q_bounds must be None, \"tree\" or a pair (lo, hi), got "
                         f"{q_bounds!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"q_bounds must be finite with lo < hi, got {q_bounds!r}")
    return lo, hi, False


def _output(roots: Roots, root: kernels.RootInputs, gumbel: kernels.GumbelKnobs,
            target: kernels.GumbelKnobs) -> SearchOutput:
    """The improved policy (rescaled by ``target``'s knobs) and the move (by the search's
    ``gumbel`` knobs), kept on the solver's allowed edges."""
    tree, active = roots.tree, roots.active
    batch, num_actions = root.prior.shape
    policy = np.zeros((batch, num_actions))
    action = np.empty(batch, np.int64)
    kernels.gumbel_root_result(tree.arrays(), tuple(root), tuple(gumbel), policy, action)
    if target is not gumbel:
        kernels.gumbel_root_result(tree.arrays(), tuple(root), tuple(target), policy,
                                   np.empty(batch, np.int64))
    allowed, narrowed = solver_allowed(roots)
    if narrowed.any():
        rows = np.flatnonzero(narrowed)
        kept = kept_on(policy[rows], allowed[rows], tree.children_prior[rows, 0, :])
        policy[rows] = kept / np.maximum(kept.sum(axis=1, keepdims=True), 1e-300)
        off = rows[~allowed[rows, action[rows]]]
        action[off] = np.argmax(policy[off], axis=1)
    action_policy = np.zeros((batch, num_actions))
    action_policy[np.flatnonzero(active), action[active]] = 1.0
    return output(roots, action, policy, action_policy)
