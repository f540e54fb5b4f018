"""Batched Monte-Carlo tree search over B roots: PUCT (AlphaZero / MuZero) or Gumbel root
selection with sequential halving (Gumbel MuZero), on known rules or a learned model alike."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from . import kernels
from .tree import Tree
from .types import ILLEGAL_LOGIT, SearchModel


@dataclass(frozen=True)
class SearchOutput:
    """The result of searching B roots."""

    action: np.ndarray  # [B] int64, the move to play (-1 where the root is terminal)
    visit_counts: np.ndarray  # [B, A] int64, visits of the root edges
    policy: np.ndarray  # [B, A] float64, policy target: visit shares (PUCT) or Gumbel's improved policy
    action_policy: np.ndarray  # [B, A] float64, the distribution ``action`` was drawn from
    root_value: np.ndarray  # [B] float64, mean backed-up value (exact if proven), root's mover
    raw_root_value: np.ndarray  # [B] float64, the evaluator's value of the root
    q_values: np.ndarray  # [B, A] float64, Q of the root edges (NaN where never visited)
    proven: np.ndarray  # [B] float64, the root's exact value (MCTS-Solver), NaN where unproven
    tree: Tree


def masked_softmax(logits: np.ndarray, legal: np.ndarray) -> np.ndarray:
    """Softmax over the legal entries of each row; illegal entries get probability 0.

    Illegal logits are replaced by a large finite negative number, so a row with no legal action
    yields a uniform row rather than NaN.
    """
    masked = np.where(legal, logits, ILLEGAL_LOGIT).astype(np.float64)
    masked -= masked.max(axis=-1, keepdims=True)
    exp = np.exp(masked) * legal
    total = exp.sum(axis=-1, keepdims=True)
    uniform = np.full_like(exp, 1.0 / exp.shape[-1])
    return np.where(total > 0, exp / np.where(total > 0, total, 1.0), uniform)


@functools.lru_cache(maxsize=256)
def considered_visit_schedule(num_considered: int, num_simulations: int) -> tuple[int, ...]:
    """Sequential halving's visit target at the root for each simulation (Gumbel MuZero).

    Simulation k visits the considered action with the best score among those visited exactly
    ``schedule[k]`` times; the considered set halves each phase, every phase gets about
    ``num_simulations / log2(m)`` simulations.
    """
    if num_considered <= 1:
        return tuple(range(num_simulations))
    phases = math.ceil(math.log2(num_considered))
    schedule: list[int] = []
    visits = [0] * num_considered
    considered = num_considered
    while len(schedule) < num_simulations:
        extra = max(1, int(num_simulations / (phases * considered)))
        for _ in range(extra):
            schedule.extend(visits[:considered])
            for i in range(considered):
                visits[i] += 1
        considered = max(2, considered // 2)
    return tuple(schedule[:num_simulations])


def search(
    model: SearchModel,
    *,
    num_simulations: int,
    rng: np.random.Generator,
    tree: Tree | None = None,
    node_capacity: int | None = None,
    gumbel: bool = False,
    max_considered_actions: int = 16,
    gumbel_scale: float = 1.0,
    c_visit: float = 50.0,
    c_scale: float = 1.0,
    pb_c_init: float = 1.25,
    pb_c_base: float | None = 19652.0,
    dirichlet_alpha: float = 0.3,
    dirichlet_fraction: float = 0.25,
    temperature: float = 1.0,
    min_max_q: bool | None = None,
    leaves_per_step: int = 1,
    solver: bool | None = None,
    q_bounds: tuple[float, float] | None = None,
    forced_playouts: float = 0.0,
) -> SearchOutput:
    """Searches the model's B roots with ``num_simulations`` simulations each.

    Args:
      model: the world (known rules or a learned model), see ``engine.types.SearchModel``.
      num_simulations: simulations per root.
      rng: the only source of randomness (noise, Gumbel draws, temperature sampling).
      tree: a tree kept from the previous move (``engine.tree.keep_subtree``); rows left empty
        have their roots evaluated. None starts afresh.
      node_capacity: nodes per row when a new tree is made (default: the model's
        ``node_capacity`` if it has one, else ``num_simulations + 1``).
      gumbel: Gumbel root selection with sequential halving instead of PUCT; the policy target is
        then the completed-Q improved policy and selection inside the tree is Gumbel MuZero's
        deterministic rule. Dirichlet noise is not used (the Gumbel draws explore).
      max_considered_actions: Gumbel's m, actions sampled without replacement at the root.
      gumbel_scale: scale of the Gumbel draws (0 = deterministic top-m by prior).
      c_visit, c_scale: sigma(q) = (c_visit + max visits) * c_scale * q (Gumbel MuZero: 50, 1).
      pb_c_init, pb_c_base: PUCT's c(s) = c1 + log((N + c2 + 1) / c2) (MuZero: 1.25, 19652);
        ``pb_c_base=None`` gives AlphaZero's constant c_puct = pb_c_init.
      dirichlet_alpha, dirichlet_fraction: root noise over the legal actions (PUCT only);
        fraction 0 turns it off (as for evaluation and analysis).
      temperature: the move is drawn from visits^(1/temperature); 0 plays the most visited edge
        (ties go to the higher prior, then the lower action id).
      min_max_q: normalise Q by the min and max seen in each tree (MuZero); None = only when the
        model's values are unbounded (``model.values_bounded`` False).
      leaves_per_step: L, leaves collected per tree before one batched model call (PUCT only).
        1 is one simulation per step, exactly. With L > 1 each step descends up to L times per
        tree, counting the leaves in flight as lost visits (virtual loss) so that the descents
        spread; a descent that reaches a leaf already in flight (a collision) ends that tree's
        step early, so no leaf is evaluated twice and every tree still gets exactly
        ``num_simulations`` simulations. Few trees (analysis, play, an arena of few games)
        then make batched calls of up to L rows instead of one.
      solver: MCTS-Solver (Winands et al. 2008): terminal nodes are proven with their exact
        value, a node with a child proven lost for the child's mover (its edge worth 1, where
        values are bounded) is proven won, and a node whose legal children are all proven takes
        the best of their values. Proven nodes back up their exact value, descents stop at them
        (below the root) and never pick a proven-lost edge while another is open, nor at a
        proven root an edge proven below its value. At a root proven won (drawn, lost) the
        action, ``policy`` and ``action_policy`` keep only the edges proven at that value
        (visit shares, or the improved policy, renormalised over them); at an unproven root
        the proven-lost edges get no mass. ``proven`` in the output says which roots are
        proven. None = on exactly where the model's terminals are exact
        (``model.exact_terminals``: known rules of two-player games); a learned model has no
        terminals inside its tree.
      q_bounds: Gumbel only: fixed bounds (lo, hi) for the rescaling of the completed Q to
        [0, 1] at the root and inside the tree, e.g. (-1, 1) for board games; None rescales
        over each node's own Q values (mctx), which turns a tiny gap between noisy Q values
        into a full unit.
      forced_playouts: PUCT only: k of KataGo's forced playouts with policy target pruning
        (Wu 2019; KataGo: 2), 0 = off. A root edge with prior P (the noised prior) and fewer
        than sqrt(k * P * N) visits, N the root's visits so far, is visited next, so that noise
        gets its exploration; the policy target (and the move drawn from it) then prunes those
        forced visits again: every edge but the most visited loses up to sqrt(k * P * N) of
        its visits, as many as it can while its PUCT score stays below the best edge's, and an
        edge left with one visit or less gets none. ``visit_counts`` stays the raw counts.

    Returns:
      A SearchOutput; row i depends only on row i of the model and of the random draws.
    """
    if num_simulations < 1:
        raise ValueError(f"num_simulations must be >= 1, got {num_simulations}")
    if isinstance(leaves_per_step, bool) or not isinstance(leaves_per_step, (int, np.integer)) \
            or leaves_per_step < 1:
        raise ValueError(f"leaves_per_step must be a positive int, got {leaves_per_step!r}")
    forced_playouts = float(forced_playouts)
    if not (math.isfinite(forced_playouts) and forced_playouts >= 0):
        raise ValueError(f"forced_playouts must be a finite number >= 0, got {forced_playouts!r}")
    if forced_playouts > 0 and gumbel:
        raise ValueError("forced_playouts needs PUCT: Gumbel's sequential halving already "
                         "sets the root's visits (and its target is the improved policy)")
    if leaves_per_step > 1 and gumbel:
        raise ValueError("leaves_per_step > 1 needs PUCT: Gumbel's sequential halving visits "
                         "the root's actions in a set order")
    batch, num_actions = model.batch_size, model.num_actions
    if tree is None:
        capacity = node_capacity or getattr(model, "node_capacity", num_simulations + 1)
        tree = Tree.empty(batch, capacity, num_actions)
    elif gumbel and np.any(tree.num_nodes > 0):
        raise ValueError("Gumbel search starts from fresh roots; pass tree=None (sequential "
                         "halving assumes unvisited root edges)")
    if int(tree.num_nodes.max()) + num_simulations > tree.capacity:
        raise ValueError(
            f"tree capacity {tree.capacity} is too small for {int(tree.num_nodes.max())} kept "
            f"nodes + {num_simulations} simulations")
    if min_max_q is None:
        min_max_q = not getattr(model, "values_bounded", False)
    exact_terminals = bool(getattr(model, "exact_terminals", False))
    if solver is None:
        solver = exact_terminals
    elif solver and not exact_terminals:
        raise ValueError(f"solver=True needs a model whose terminals are exact "
                         f"(model.exact_terminals True); {type(model).__name__} has none")
    solver = bool(solver)
    # The best value there is: a child edge worth it proves its parent at once.
    win_value = 1.0 if getattr(model, "values_bounded", False) else np.inf
    q_lo, q_hi = _check_q_bounds(q_bounds)

    _evaluate_roots(model, tree)
    legal_root = tree.legal[:, 0, :]
    active = legal_root.any(axis=1) & ~tree.node_terminal[:, 0]
    root_prior = tree.children_prior[:, 0, :].copy()

    gumbel_draws = np.zeros((batch, num_actions))
    considered_visit = np.zeros(batch, np.int64)
    schedules = None
    if gumbel:
        gumbel_draws = gumbel_scale * rng.gumbel(size=(batch, num_actions))
        num_considered = np.minimum(max_considered_actions, legal_root.sum(axis=1))
        schedules = [considered_visit_schedule(int(m), num_simulations) for m in num_considered]
    elif dirichlet_fraction > 0:
        # Dirichlet draws as normalised Gamma draws over a full [B, A] block, so that row i's
        # noise does not depend on how many legal actions the other rows have.
        gamma = rng.standard_gamma(dirichlet_alpha, size=(batch, num_actions)) * legal_root
        total = gamma.sum(axis=1, keepdims=True)
        noise = np.where(total > 0, gamma / np.where(total > 0, total, 1.0), 0.0)
        root_prior = np.where(active[:, None],
                              (1 - dirichlet_fraction) * root_prior + dirichlet_fraction * noise,
                              root_prior)

    c_base = 0.0 if pb_c_base is None else float(pb_c_base)
    forced = (forced_playouts, pb_c_init, c_base, min_max_q) if forced_playouts > 0 else None
    if leaves_per_step > 1:
        _simulate_in_batches(model, tree, num_simulations, int(leaves_per_step), root_prior,
                             active, min_max_q, pb_c_init, c_base, solver, win_value,
                             forced_playouts)
        return _root_output(tree, root_prior, gumbel_draws, active, gumbel, c_visit, c_scale,
                            q_lo, q_hi, temperature, rng, solver, win_value, forced)
    mode = kernels.MODE_GUMBEL if gumbel else kernels.MODE_PUCT
    out_node = np.empty(batch, np.int64)
    out_action = np.empty(batch, np.int64)
    no_virtual = kernels.no_virtual_loss()
    t = tree
    for sim in range(num_simulations):
        if schedules is not None:
            considered_visit[:] = [s[sim] for s in schedules]
        kernels.select(t.node_visits, t.node_value, t.raw_value, t.node_terminal, t.node_proven,
                       t.children_index, t.children_prior, t.children_reward,
                       t.children_discount, t.legal, t.q_min_max, root_prior, gumbel_draws,
                       considered_visit, active, mode, min_max_q, pb_c_init, c_base, c_visit,
                       c_scale, q_lo, q_hi, solver, win_value, out_node, out_action, False,
                       *no_virtual, forced_playouts)
        leaves = out_node.copy()
        rows = np.flatnonzero(out_action >= 0)
        if len(rows):
            nodes = out_node[rows]
            actions = out_action[rows]
            children = t.num_nodes[rows].astype(np.int64)
            step = model.step(rows, nodes, actions, children)
            reward, discount, prior, value, child_legal, terminal = _step_arrays(step, num_actions)
            leaves[rows] = kernels.expand(
                t.node_visits, t.node_value, t.raw_value, t.node_terminal, t.parents,
                t.action_from_parent, t.children_index, t.children_prior, t.children_reward,
                t.children_discount, t.legal, t.num_nodes, rows, nodes, actions, reward,
                discount, prior, value, child_legal, terminal)
        _backup(t, leaves, solver, win_value)

    return _root_output(tree, root_prior, gumbel_draws, active, gumbel, c_visit, c_scale,
                        q_lo, q_hi, temperature, rng, solver, win_value, forced)


def _check_q_bounds(q_bounds) -> tuple[float, float]:
    """``q_bounds`` as the kernels take them: (0, 0) for per-node rescaling."""
    if q_bounds is None:
        return 0.0, 0.0
    try:
        lo, hi = (float(x) for x in q_bounds)
    except (TypeError, ValueError):
        raise ValueError(f"q_bounds must be None or a pair (lo, hi), got {q_bounds!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"q_bounds must be finite with lo < hi, got {q_bounds!r}")
    return lo, hi


def _backup(t: Tree, leaves: np.ndarray, solver: bool, win_value: float) -> None:
    kernels.backup(t.node_visits, t.node_value, t.raw_value, t.node_terminal, t.node_proven,
                   t.parents, t.action_from_parent, t.children_index, t.children_reward,
                   t.children_discount, t.legal, t.q_min_max, leaves, solver, win_value)


def _step_arrays(step, num_actions: int):
    """A model step's outputs as the kernels take them (priors softmaxed over the legal
    actions; no mask: all legal, no terminal flags: none terminal)."""
    k = len(step.reward)
    child_legal = (np.ones((k, num_actions), bool) if step.legal_mask is None
                   else np.asarray(step.legal_mask, bool))
    terminal = (np.zeros(k, bool) if step.terminal is None
                else np.asarray(step.terminal, bool))
    prior = masked_softmax(np.asarray(step.prior_logits), child_legal)
    return (np.asarray(step.reward, np.float64), np.asarray(step.discount, np.float64), prior,
            np.asarray(step.value, np.float64), child_legal, terminal)


def _simulate_in_batches(model, tree: Tree, num_simulations: int, leaves_per_step: int,
                         root_prior, active, min_max_q: bool, pb_c_init: float,
                         pb_c_base: float, solver: bool, win_value: float,
                         forced_playouts: float) -> None:
    """PUCT simulations, up to ``leaves_per_step`` leaves per tree per model call (see
    ``search``): descend with virtual loss, reserve the leaves, evaluate the new ones in one
    batch, then remove the virtual loss and back every leaf up in the order it was found."""
    t = tree
    batch, capacity, num_actions = t.children_index.shape
    pending = np.zeros((batch, capacity), bool)
    node_virtual = np.zeros((batch, capacity), np.int32)
    edge_virtual = np.zeros((batch, capacity, num_actions), np.int32)
    done = np.zeros(batch, np.int64)
    no_gumbel = np.zeros((batch, num_actions))
    no_schedule = np.zeros(batch, np.int64)
    out_node = np.empty(batch, np.int64)
    out_action = np.empty(batch, np.int64)
    while True:
        open_rows = active & (done < num_simulations)
        if not open_rows.any():
            return
        leaves = []
        for _ in range(leaves_per_step):
            kernels.select(t.node_visits, t.node_value, t.raw_value, t.node_terminal,
                           t.node_proven, t.children_index, t.children_prior, t.children_reward,
                           t.children_discount, t.legal, t.q_min_max, root_prior, no_gumbel,
                           no_schedule, open_rows, kernels.MODE_PUCT, min_max_q, pb_c_init,
                           pb_c_base, 0.0, 0.0, 0.0, 0.0, solver, win_value, out_node,
                           out_action, True, pending, node_virtual, edge_virtual,
                           forced_playouts)
            leaf = np.empty(batch, np.int64)
            kernels.reserve_leaves(t.node_visits, t.node_value, t.parents, t.action_from_parent,
                                   t.children_index, t.children_reward, t.children_discount,
                                   t.num_nodes, pending, node_virtual, edge_virtual, out_node,
                                   out_action, leaf)
            found = leaf >= 0
            done += found
            leaves.append(leaf)
            # a collision ends the row's step; so does its last simulation
            open_rows &= found & (done < num_simulations)
            if not open_rows.any():
                break
        rows, children = (x.astype(np.int64) for x in np.nonzero(pending))
        if len(rows):  # the step's new leaves, in one model call
            nodes = t.parents[rows, children].astype(np.int64)
            actions = t.action_from_parent[rows, children].astype(np.int64)
            step = model.step(rows, nodes, actions, children)
            reward, discount, prior, value, child_legal, terminal = _step_arrays(step, num_actions)
            kernels.fill_children(t.raw_value, t.node_terminal, t.children_prior,
                                  t.children_reward, t.children_discount, t.legal, rows, nodes,
                                  actions, children, reward, discount, prior, value,
                                  child_legal, terminal)
            pending[rows, children] = False
        node_virtual[:] = 0
        edge_virtual[:] = 0
        for leaf in leaves:
            _backup(t, leaf, solver, win_value)


def _evaluate_roots(model: SearchModel, tree: Tree) -> None:
    rows = np.flatnonzero(tree.num_nodes == 0)
    if len(rows) == 0:
        return
    out = model.root(rows)
    legal = np.asarray(out.legal_mask, bool)
    value = np.asarray(out.value, np.float64)
    tree.num_nodes[rows] = 1
    tree.node_visits[rows, 0] = 1
    tree.node_value[rows, 0] = value
    tree.raw_value[rows, 0] = value
    tree.legal[rows, 0] = legal
    tree.node_terminal[rows, 0] = ~legal.any(axis=1)
    tree.children_prior[rows, 0] = masked_softmax(np.asarray(out.prior_logits), legal)


def _root_output(tree, root_prior, gumbel_draws, active, gumbel, c_visit, c_scale, q_lo, q_hi,
                 temperature, rng, solver, win_value, forced=None) -> SearchOutput:
    batch, num_actions = tree.batch_size, tree.num_actions
    visits = tree.child_visits(0)
    prior = tree.children_prior[:, 0, :]
    # With the solver, the root edges a move may take (see ``search``); rows where some legal
    # edge is ruled out keep their targets over the others, every other row is as without it.
    allowed, narrowed = (_solver_allowed(tree, active, win_value) if solver
                         else (None, np.zeros(batch, bool)))
    if gumbel:
        policy = np.zeros((batch, num_actions))
        action = np.empty(batch, np.int64)
        t = tree
        kernels.gumbel_root_result(t.node_visits, t.node_value, t.raw_value, t.children_index,
                                   t.children_prior, t.children_reward, t.children_discount,
                                   t.legal, root_prior, gumbel_draws, active, c_visit, c_scale,
                                   q_lo, q_hi, policy, action)
        if narrowed.any():
            rows = np.flatnonzero(narrowed)
            kept = _kept_on(policy[rows], allowed[rows], prior[rows])
            policy[rows] = kept / np.maximum(kept.sum(axis=1, keepdims=True), 1e-300)
            off = rows[~allowed[rows, action[rows]]]
            action[off] = np.argmax(policy[off], axis=1)
        action_policy = np.zeros((batch, num_actions))
        action_policy[np.flatnonzero(active), action[active]] = 1.0
    else:
        weights = visits  # integers: half a prior only breaks ties at temperature 0
        if forced is not None:
            weights = pruned_visits(tree, root_prior, active, *forced)
        if narrowed.any():
            rows = np.flatnonzero(narrowed)
            weights = weights.astype(np.float64)  # the pruned visits where forced playouts ran
            weights[rows] = _kept_on(weights[rows], allowed[rows], prior[rows])
            prior = np.where(narrowed[:, None], prior * allowed, prior)
        total = weights.sum(axis=1, keepdims=True)
        policy = weights / np.where(total > 0, total, 1)
        action, action_policy = _visit_action(weights, prior, active, temperature, rng)
    proven = np.where(tree.node_proven[:, 0] & active, tree.node_value[:, 0], np.nan)
    return SearchOutput(
        action=action,
        visit_counts=visits,
        policy=policy,
        action_policy=action_policy,
        root_value=tree.node_value[:, 0].copy(),
        raw_root_value=tree.raw_value[:, 0].copy(),
        q_values=tree.child_q(0),
        proven=proven,
        tree=tree,
    )


def pruned_visits(tree: Tree, root_prior, active, forced_k: float, pb_c_init: float,
                  pb_c_base: float, min_max_q: bool) -> np.ndarray:
    """KataGo's policy target pruning of the root visits, [B, A] float64 (see ``search``'s
    ``forced_playouts``): each edge but the most visited keeps the fewest visits n', no fewer
    than its count less sqrt(k * P * N), at which its PUCT score Q + explore * P / (1 + n')
    stays below the most visited edge's; one visit or less becomes none."""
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


def _solver_allowed(tree: Tree, active, win_value: float):
    """The root edges the solver lets a move take, [B, A] bool, and the active rows where that
    leaves out a legal edge, [B] bool: at a proven root the edges proven at its value, elsewhere
    every legal edge but those proven lost."""
    index = tree.children_index[:, 0, :]
    child_proven = (index >= 0) & np.take_along_axis(tree.node_proven, np.maximum(index, 0),
                                                     axis=1)
    q = tree.child_q(0)
    legal = tree.legal[:, 0, :]
    root_proven = tree.node_proven[:, 0][:, None]
    with np.errstate(invalid="ignore"):
        at_value = child_proven & (q >= tree.node_value[:, 0][:, None])
        lost = child_proven & (q <= -win_value)
    allowed = legal & np.where(root_proven, at_value, ~lost)
    narrowed = active & (allowed != legal).any(axis=1) & allowed.any(axis=1)
    return allowed, narrowed


def _kept_on(weights, allowed, prior):
    """``weights`` [K, A] kept on the ``allowed`` edges; a row left with no weight takes the
    allowed edges' priors instead."""
    kept = weights * allowed
    return np.where(kept.sum(axis=1, keepdims=True) > 0, kept, prior * allowed)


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
