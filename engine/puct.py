"""PUCT search (AlphaZero / MuZero): Dirichlet noise at the root, PUCT selection everywhere,
the move drawn from the visit counts; KataGo's forced playouts and leaf batching optional."""

from __future__ import annotations

import math

import numpy as np

from . import kernels
from .search import Roots, SearchOutput, kept_on, output, simulate, simulate_in_batches, \
    solver_allowed, start
from .tree import Tree
from .types import SearchModel


def puct_search(
    model: SearchModel,
    *,
    num_simulations: int,
    rng: np.random.Generator,
    tree: Tree | None = None,
    node_capacity: int | None = None,
    pb_c_init: float = 1.25,
    pb_c_base: float | None = 19652.0,
    dirichlet_alpha: float = 0.3,
    dirichlet_fraction: float = 0.25,
    temperature: float = 1.0,
    forced_playouts: float = 0.0,
    min_max_q: bool | None = None,
    leaves_per_step: int = 1,
    solver: bool | None = None,
) -> SearchOutput:
    """Searches the model's B roots with PUCT, ``num_simulations`` simulations each.

    Args:
      model: the world (known rules or a learned model), see ``engine.types.SearchModel``; its
        batch size B and number of actions A shape everything below.
      num_simulations: simulations per root.
      rng: the only source of randomness (Dirichlet noise, temperature sampling).
      tree: a tree kept from the previous move (``engine.tree.keep_subtree``), B rows; rows left
        empty have their roots evaluated. None starts afresh.
      node_capacity: nodes per row when a new tree is made (default: the model's
        ``node_capacity`` if it has one, else ``num_simulations + 1``).
      pb_c_init, pb_c_base: PUCT's c(s) = c1 + log((N + c2 + 1) / c2) (MuZero: 1.25, 19652);
        ``pb_c_base=None`` gives AlphaZero's constant c_puct = pb_c_init.
      dirichlet_alpha, dirichlet_fraction: root noise over the legal actions (AlphaZero: 0.3,
        0.25); fraction 0 turns it off (as for evaluation and analysis).
      temperature: the move is drawn from visits^(1/temperature); 0 plays the most visited edge
        (ties go to the higher prior, then the lower action id).
      forced_playouts: k of KataGo's forced playouts with policy target pruning (Wu 2019;
        KataGo: 2), 0 = off. A root edge with prior P (the noised prior) and fewer than
        sqrt(k * P * N) visits, N the root's visits so far, is visited next, so that noise gets
        its exploration; the policy target (and the move drawn from it) then prunes those
        forced visits again: every edge but the most visited loses up to sqrt(k * P * N) of its
        visits, as many as it can while its PUCT score stays below the best edge's, and an edge
        left with one visit or less gets none. ``visit_counts`` stays the raw counts.
      min_max_q: normalise Q by the min and max seen in each tree (MuZero); None = only when the
        model's values are unbounded (``model.values_bounded`` False).
      leaves_per_step: L, leaves collected per tree before one batched model call. 1 is one
        simulation per step, exactly. With L > 1 each step descends up to L times per tree,
        counting the leaves in flight as lost visits (virtual loss) so that the descents
        spread; a descent that reaches a leaf already in flight (a collision) ends that tree's
        step early, so no leaf is evaluated twice and every tree still gets exactly
        ``num_simulations`` simulations. Few trees (analysis, play, an arena of few games) then
        make batched calls of up to L rows instead of one.
      solver: MCTS-Solver (Winands et al. 2008): terminal nodes are proven with their exact
        value, a node with a child proven lost for the child's mover (its edge worth 1, where
        values are bounded) is proven won, and a node whose legal children are all proven takes
        the best of their values. Proven nodes back up their exact value, descents stop at them
        (below the root) and never pick a proven-lost edge while another is open, nor at a
        proven root an edge proven below its value. At a root proven won (drawn, lost) the
        action, ``policy`` and ``action_policy`` keep only the edges proven at that value
        (visit shares renormalised over them); at an unproven root the proven-lost edges get no
        mass. None = on exactly where the model's terminals are exact
        (``model.exact_terminals``: known rules of two-player games); a learned model has no
        terminals inside its tree.

    Returns:
      A SearchOutput: ``action`` [B], ``visit_counts`` [B, A], ``policy`` [B, A] (the visit
      shares, pruned with forced playouts), ``action_policy`` [B, A], ``root_value`` [B],
      ``raw_root_value`` [B], ``q_values`` [B, A], ``proven`` [B] and the ``tree``; row i
      depends only on row i of the model and of the random draws.
    """
    if isinstance(leaves_per_step, bool) or not isinstance(leaves_per_step, (int, np.integer)) \
            or leaves_per_step < 1:
        raise ValueError(f"leaves_per_step must be a positive int, got {leaves_per_step!r}")
    forced_playouts = float(forced_playouts)
    if not (math.isfinite(forced_playouts) and forced_playouts >= 0):
        raise ValueError(f"forced_playouts must be a finite number >= 0, got {forced_playouts!r}")
    if min_max_q is None:
        min_max_q = not getattr(model, "values_bounded", False)
    roots = start(model, num_simulations=num_simulations, tree=tree,
                  node_capacity=node_capacity, solver=solver)
    root_prior = roots.prior
    if dirichlet_fraction > 0:
        root_prior = _noised(root_prior, roots, dirichlet_alpha, dirichlet_fraction, rng)
    puct = kernels.PuctKnobs(float(pb_c_init), 0.0 if pb_c_base is None else float(pb_c_base),
                             bool(min_max_q), forced_playouts)
    batch, num_actions = root_prior.shape
    root = kernels.RootInputs(root_prior, np.zeros((batch, num_actions)),
                              np.zeros(batch, np.int64), roots.active)
    if leaves_per_step > 1:
        simulate_in_batches(model, roots, num_simulations, root, kernels.MODE_PUCT, puct,
                            kernels.NO_GUMBEL, int(leaves_per_step))
    else:
        simulate(model, roots, num_simulations, root, kernels.MODE_PUCT, puct,
                 kernels.NO_GUMBEL)
    return _output(roots, root_prior, puct, temperature, rng)


def _noised(root_prior, roots: Roots, alpha: float, fraction: float, rng) -> np.ndarray:
    """The root priors mixed with Dirichlet noise over the legal actions, in active rows."""
    legal_root = roots.tree.legal[:, 0, :]
    # Dirichlet draws as normalised Gamma draws over a full [B, A] block, so that row i's noise
    # does not depend on how many legal actions the other rows have.
    gamma = rng.standard_gamma(alpha, size=legal_root.shape) * legal_root
    total = gamma.sum(axis=1, keepdims=True)
    noise = np.where(total > 0, gamma / np.where(total > 0, total, 1.0), 0.0)
    return np.where(roots.active[:, None], (1 - fraction) * root_prior + fraction * noise,
                    root_prior)


def _output(roots: Roots, root_prior, puct: kernels.PuctKnobs, temperature: float,
            rng) -> SearchOutput:
    """The move and targets from the root visits (pruned with forced playouts, kept on the
    solver's allowed edges)."""
    tree, active = roots.tree, roots.active
    prior = tree.children_prior[:, 0, :]
    allowed, narrowed = solver_allowed(roots)
    weights = tree.child_visits(0)  # integers: half a prior only breaks ties at temperature 0
    if puct.forced_playouts > 0:
        weights = pruned_visits(tree, root_prior, active, puct.forced_playouts, puct.pb_c_init,
                                puct.pb_c_base, puct.min_max_q)
    if narrowed.any():
        rows = np.flatnonzero(narrowed)
        weights = weights.astype(np.float64)  # the pruned visits where forced playouts ran
        weights[rows] = kept_on(weights[rows], allowed[rows], prior[rows])
        prior = np.where(narrowed[:, None], prior * allowed, prior)
    total = weights.sum(axis=1, keepdims=True)
    policy = weights / np.where(total > 0, total, 1)
    action, action_policy = _visit_action(weights, prior, active, temperature, rng)
    return output(roots, action, policy, action_policy)


def pruned_visits(tree: Tree, root_prior, active, forced_k: float, pb_c_init: float,
                  pb_c_base: float, min_max_q: bool) -> np.ndarray:
    """KataGo's policy target pruning of the root visits, [B, A] float64 (see
    ``puct_search``'s ``forced_playouts``): each edge but the most visited keeps the fewest
    visits n', no fewer than its count less sqrt(k * P * N), at which its PUCT score
    Q + explore * P / (1 + n') stays below the most visited edge's; one visit or less becomes
    none."""
    visits = tree.child_visits(0).astype(np.float64)
    parent = tree.node_visits[:, 0].astype(np.float64)[:, None]
    pb_c = pb_c_init + (np.log((parent + pb_c_base + 1.0) / pb_c_base) if pb_c_base > 0 else 0.0)
    explore = pb_c * np.sqrt(parent)
    q = np.nan_to_num(tree.child_q(0))
    if min_max_q:  # as selection saw them
        lo, hi = tree.q_min_max[:, 0][:, None], tree.q_min_max[:, 1][:, None]
        span = hi - lo
        q = np.where(span > 0, (q - lo) / np.where(span > 0, span, 1.0), q)
    rows = np.arange(tree.batch_size)
    best = np.argmax(visits + 0.5 * root_prior, axis=1)
    best_score = (q[rows, best] + explore[:, 0] * root_prior[rows, best]
                  / (1.0 + visits[rows, best]))[:, None]
    gap = best_score - q
    with np.errstate(divide="ignore", invalid="ignore"):
        # the fewest visits n' with Q + explore * P / (1 + n') < the best edge's score
        needed = np.where(gap > 0, np.floor(explore * root_prior / np.where(gap > 0, gap, 1.0)),
                          np.inf)
    floor = visits - np.sqrt(forced_k * root_prior * np.maximum(parent - 1.0, 0.0))
    pruned = np.minimum(visits, np.maximum(needed, floor))
    pruned = np.where(pruned <= 1.0, 0.0, pruned)
    pruned[rows, best] = visits[rows, best]
    return np.where(active[:, None], pruned, visits)


def _visit_action(visits, prior, active, temperature, rng):
    batch, num_actions = visits.shape
    action = np.full(batch, -1, np.int64)
    action_policy = np.zeros((batch, num_actions))
    if temperature == 0:
        # Visits are integers, so adding half a prior only breaks ties.
        best = np.argmax(visits + 0.5 * prior, axis=1)
        action[active] = best[active]
        action_policy[np.flatnonzero(active), best[active]] = 1.0
        return action, action_policy
    # Scale by the max first so that visits ** (1 / temperature) cannot overflow.
    scaled = (visits / np.maximum(visits.max(axis=1, keepdims=True), 1)) ** (1.0 / temperature)
    total = scaled.sum(axis=1, keepdims=True)
    action_policy = np.where(total > 0, scaled / np.maximum(total, 1e-300), 0.0)
    draws = rng.random(batch)
    for b in np.flatnonzero(active):
        cumulative = np.cumsum(action_policy[b])
        action[b] = min(int(np.searchsorted(cumulative, draws[b] * cumulative[-1], side="right")),
                        num_actions - 1)
    return action, action_policy
