"""Compiled inner loops of the search: selection down B trees, expansion, and backup.

Each kernel walks all B rows in one call, so the Python driver pays one dispatch per simulation
step, whatever B is. The formulas follow MuZero (PUCT with c(s) = c1 + log((N + c2 + 1) / c2))
and Gumbel MuZero (sequential halving at the root, deterministic selection inside the tree,
completed Q with the mixed value).

The kernels called from Python take their inputs as a few groups, one plain tuple each, whose
fields (and their order) a ``typing.NamedTuple`` here names: the tree's arrays
(:class:`TreeArrays`, ``Tree.arrays()``), the root's inputs (:class:`RootInputs`), each rule's
knobs (:class:`PuctKnobs`, :class:`GumbelKnobs`), the solver's (:class:`SolverKnobs`), leaf
batching's virtual loss (:class:`VirtualLoss`) and what a model step said (:class:`StepArrays`);
the caller passes ``tuple(record)`` and the kernel unpacks it into locals. Plain tuples because
numba types a tuple of arrays in its C dispatcher but a NamedTuple in Python on every call,
which costs more than the kernel itself at small batches; locals, and inner helpers that take
arrays, because nopython code indexing arrays through a tuple in its inner loops runs slower.
Every field must keep its type from call to call (floats as float, flags as bool), or numba
compiles the kernel again for the new types.

MCTS-Solver (Winands, Bjornsson and Saito 2008), where the model's terminals are exact
(``solver``): a terminal node is proven with its value 0; a node with a child whose edge value
reaches ``win_value`` (the best value there is: 1 where values are bounded) is proven with it; a
node all of whose legal children are proven takes the best of their edge values. A proven node's
``node_value`` is its exact value from then on, so every Q read through it is exact; backups
above it carry that value instead of the leaf's estimate; a descent stops at a proven node below
the root (as at a terminal one) and never picks an edge proven lost while another is open; at a
proven root it never picks an edge proven below the root's value.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

MODE_PUCT = 0
MODE_GUMBEL = 1

COLLISION = -2
"""``select``'s out_action (with virtual loss) where the descent reached a leaf in flight."""


class TreeArrays(NamedTuple):
    """The arrays of an ``engine.tree.Tree``, in its field order (``Tree.arrays()`` is the plain
    tuple)."""

    node_visits: np.ndarray  # [B, N] int32
    node_value: np.ndarray  # [B, N] float64
    raw_value: np.ndarray  # [B, N] float64
    node_terminal: np.ndarray  # [B, N] bool
    node_proven: np.ndarray  # [B, N] bool
    parents: np.ndarray  # [B, N] int32
    action_from_parent: np.ndarray  # [B, N] int32
    children_index: np.ndarray  # [B, N, A] int32
    children_prior: np.ndarray  # [B, N, A] float64
    children_reward: np.ndarray  # [B, N, A] float64
    children_discount: np.ndarray  # [B, N, A] float64
    legal: np.ndarray  # [B, N, A] bool
    num_nodes: np.ndarray  # [B] int32
    q_min_max: np.ndarray  # [B, 2] float64


class RootInputs(NamedTuple):
    """What a search decides at its roots before the first simulation."""

    prior: np.ndarray  # [B, A] float64, the root priors selection uses (noised for PUCT)
    gumbel: np.ndarray  # [B, A] float64, Gumbel draws (scaled; zeros under PUCT)
    considered_visit: np.ndarray  # [B] int64, sequential halving's root visit target (Gumbel)
    active: np.ndarray  # [B] bool, rows that search (a legal move, root not terminal)


class PuctKnobs(NamedTuple):
    """PUCT's selection: c(s) = pb_c_init + log((N + pb_c_base + 1) / pb_c_base)."""

    pb_c_init: float
    pb_c_base: float  # 0 = AlphaZero's constant c_puct = pb_c_init
    min_max_q: bool  # normalise Q by the tree's min and max (MuZero)
    forced_playouts: float  # KataGo's k at the root, 0 = off


class GumbelKnobs(NamedTuple):
    """Gumbel MuZero's sigma(q) = (c_visit + max visits) * c_scale * q, and the rescaling of Q."""

    c_visit: float
    c_scale: float
    q_lo: float  # fixed bounds of the completed Q where q_hi > q_lo,
    q_hi: float  # else (0, 0): each node's own Q values,
    tree_bounds: bool  # widened to the tree's min and max Q (MuZero's MinMaxStats) where True


class SolverKnobs(NamedTuple):
    """MCTS-Solver (module docstring)."""

    enabled: bool
    win_value: float  # the best value there is: an edge worth it proves its parent at once


class VirtualLoss(NamedTuple):
    """Leaf batching's leaves in flight (PUCT's virtual loss, Gumbel's rounds); ``enabled``
    False = never indexed."""

    enabled: bool
    pending: np.ndarray  # [B, N] bool, a node reserved but not evaluated yet
    node_virtual: np.ndarray  # [B, N] int32, leaves in flight below the node
    edge_virtual: np.ndarray  # [B, N, A] int32, leaves in flight below the edge


class StepArrays(NamedTuple):
    """A model step's outputs for K new children, as the kernels take them."""

    reward: np.ndarray  # [K] float64
    discount: np.ndarray  # [K] float64
    prior: np.ndarray  # [K, A] float64, softmaxed over the legal actions
    value: np.ndarray  # [K] float64
    legal: np.ndarray  # [K, A] bool
    terminal: np.ndarray  # [K] bool


def no_virtual_loss() -> tuple:
    """``select``'s ``virtual`` outside leaf batching."""
    return tuple(VirtualLoss(False, np.zeros((1, 1), np.bool_), np.zeros((1, 1), np.int32),
                             np.zeros((1, 1, 1), np.int32)))


NO_PUCT = tuple(PuctKnobs(0.0, 0.0, False, 0.0))
"""``select``'s ``puct`` under Gumbel (never read)."""

NO_GUMBEL = tuple(GumbelKnobs(0.0, 0.0, 0.0, 0.0, False))
"""``select``'s ``gumbel`` under PUCT (never read)."""


@numba.njit(cache=True, inline="always")
def _normalize(q, lo, hi, use_min_max):
    if use_min_max and hi > lo:
        return (q - lo) / (hi - lo)
    return q


@numba.njit(cache=True)
def _edge_q(node_value, children_index, children_reward, children_discount, b, node, a, fallback):
    c = children_index[b, node, a]
    if c < 0:
        return fallback
    return children_reward[b, node, a] + children_discount[b, node, a] * node_value[b, c]


FORCED = 1e200
"""Score base of a root edge owed forced playouts: above every real PUCT score."""

NOT_CHOSEN = -1e300
"""Score of an edge the solver rules out: below every real score, above the starting -inf, so
that a node whose every edge is ruled out still picks one."""


@numba.njit(cache=True, inline="always")
def _solver_floor(node_value, node_proven, b, node, win_value):
    """What the solver rules out below ``node``: a child edge proven below the node's exact
    value where the node is proven (strict), an edge proven lost (-win_value) elsewhere."""
    if node_proven[b, node]:
        return node_value[b, node], True
    return -win_value, False


@numba.njit(cache=True, inline="always")
def _ruled_out(q, floor, strict):
    """Whether a proven child edge worth ``q`` is kept off by the solver (``_solver_floor``)."""
    return q < floor or (q == floor and not strict)


@numba.njit(cache=True)
def _puct_action(node_visits, node_value, node_proven, children_index, children_prior,
                 children_reward, children_discount, legal, q_min_max, use_min_max, b, node,
                 prior_row, pb_c_init, pb_c_base, use_virtual, node_virtual, edge_virtual,
                 solver, win_value, forced_k):
    """The PUCT edge of ``node``; with ``forced_k > 0`` (the root, KataGo's forced playouts) an
    open edge with fewer than sqrt(forced_k * P * N) visits, N the node's visits below it, comes
    first (the one with the highest prior among such edges)."""
    num_actions = children_index.shape[2]
    floor, strict = _solver_floor(node_value, node_proven, b, node, win_value)
    parent_visits = node_visits[b, node]
    if use_virtual:
        parent_visits += node_virtual[b, node]
    pb_c = pb_c_init
    if pb_c_base > 0.0:
        pb_c += math.log((parent_visits + pb_c_base + 1.0) / pb_c_base)
    explore = pb_c * math.sqrt(parent_visits)
    forced_scale = forced_k * max(parent_visits - 1, 0)
    # First-play urgency: an unvisited edge is worth the node's current mean value.
    fpu = node_value[b, node]
    lo = q_min_max[b, 0]
    hi = q_min_max[b, 1]
    best = -np.inf
    best_a = -1
    for a in range(num_actions):
        if not legal[b, node, a]:
            continue
        c = children_index[b, node, a]
        visits = node_visits[b, c] if c >= 0 else 0
        q = _edge_q(node_value, children_index, children_reward, children_discount, b, node, a, fpu)
        ruled = solver and c >= 0 and node_proven[b, c] and _ruled_out(q, floor, strict)
        if use_virtual and edge_virtual[b, node, a] > 0:
            # Leaves in flight below this edge count as visits that lost (the lowest Q seen, or
            # -1 where values are bounded), so that the next descent of this step looks elsewhere.
            vl = edge_virtual[b, node, a]
            worst = lo if use_min_max and lo <= hi else -1.0
            q = (q * visits + worst * vl) / (visits + vl)
            visits += vl
        score = _normalize(q, lo, hi, use_min_max) + explore * prior_row[a] / (1.0 + visits)
        if ruled:
            score = NOT_CHOSEN
        elif forced_scale > 0.0 and visits * visits < forced_scale * prior_row[a]:
            score = FORCED + prior_row[a]
        if score > best:
            best = score
            best_a = a
    return best_a


@numba.njit(cache=True)
def completed_q(node_visits, node_value, raw_value, children_index, children_prior,
                children_reward, children_discount, legal, b, node, prior_row, q_lo, q_hi,
                wide_lo, wide_hi, out):
    """Gumbel MuZero's completed Q of ``node``'s edges, rescaled to [0, 1].

    Unvisited edges take the mixed value v_mix (raw value blended with the prior-weighted Q of
    the visited edges). The rescaling is over the node's own Q values (mctx) widened to
    [wide_lo, wide_hi] (the tree's min and max Q; (inf, -inf) widens nothing), or over the fixed
    bounds [q_lo, q_hi] where q_hi > q_lo (clipped to them). Writes ``out`` [A] and returns the
    largest edge visit count.
    """
    num_actions = children_index.shape[2]
    sum_visits = 0.0
    weighted_q = 0.0
    visited_prior = 0.0
    max_visits = 0
    for a in range(num_actions):
        c = children_index[b, node, a]
        if c >= 0 and legal[b, node, a]:
            n = node_visits[b, c]
            if n > 0:
                q = children_reward[b, node, a] + children_discount[b, node, a] * node_value[b, c]
                sum_visits += n
                weighted_q += prior_row[a] * q
                visited_prior += prior_row[a]
                if n > max_visits:
                    max_visits = n
    v_mix = raw_value[b, node]
    if sum_visits > 0.0 and visited_prior > 0.0:
        v_mix = (raw_value[b, node] + sum_visits * weighted_q / visited_prior) / (1.0 + sum_visits)
    lo = np.inf
    hi = -np.inf
    for a in range(num_actions):
        q = v_mix
        c = children_index[b, node, a]
        if c >= 0 and node_visits[b, c] > 0:
            q = children_reward[b, node, a] + children_discount[b, node, a] * node_value[b, c]
        out[a] = q
        if legal[b, node, a]:
            lo = min(lo, q)
            hi = max(hi, q)
    if q_hi > q_lo:
        # Fixed bounds: a tiny gap between noisy Q values stays tiny.
        for a in range(num_actions):
            out[a] = (min(max(out[a], q_lo), q_hi) - q_lo) / (q_hi - q_lo) \
                if legal[b, node, a] else 0.0
        return max_visits
    # The tree's range keeps a node's small gap small where the tree has seen larger ones.
    lo = min(lo, wide_lo)
    hi = max(hi, wide_hi)
    scale = max(hi - lo, 1e-8)
    for a in range(num_actions):
        out[a] = (out[a] - lo) / scale if legal[b, node, a] else 0.0
    return max_visits


@numba.njit(cache=True, inline="always")
def _widening(q_min_max, b, tree_bounds):
    """The range per-node rescaling widens to: row ``b``'s tree's min and max Q under
    ``tree_bounds``, else (inf, -inf), which widens nothing."""
    if tree_bounds:
        return q_min_max[b, 0], q_min_max[b, 1]
    return np.inf, -np.inf


@numba.njit(cache=True)
def improved_logits(node_visits, node_value, raw_value, children_index, children_prior,
                    children_reward, children_discount, legal, b, node, prior_row, c_visit,
                    c_scale, q_lo, q_hi, wide_lo, wide_hi, out):
    """out[a] = logit(a) + sigma(completed Q(a)) on legal edges, -inf elsewhere (Gumbel MuZero's
    improved policy logits, sigma(q) = (c_visit + max visits) * c_scale * q)."""
    num_actions = children_index.shape[2]
    max_visits = completed_q(node_visits, node_value, raw_value, children_index, children_prior,
                             children_reward, children_discount, legal, b, node, prior_row, q_lo,
                             q_hi, wide_lo, wide_hi, out)
    sigma = (c_visit + max_visits) * c_scale
    for a in range(num_actions):
        if legal[b, node, a]:
            out[a] = math.log(max(prior_row[a], 1e-30)) + sigma * out[a]
        else:
            out[a] = -np.inf
    return max_visits


@numba.njit(cache=True)
def softmax_legal(logits, out):
    """Softmax of ``logits`` into ``out`` over the finite entries (-inf ones get 0)."""
    top = -np.inf
    for a in range(len(logits)):
        top = max(top, logits[a])
    total = 0.0
    for a in range(len(logits)):
        out[a] = math.exp(logits[a] - top) if logits[a] > -np.inf else 0.0
        total += out[a]
    for a in range(len(logits)):
        out[a] /= total


@numba.njit(cache=True)
def _gumbel_interior_action(node_visits, node_value, raw_value, node_proven, children_index,
                            children_prior, children_reward, children_discount, legal, b, node,
                            prior_row, c_visit, c_scale, q_lo, q_hi, wide_lo, wide_hi, scratch,
                            solver, win_value):
    """Deterministic selection inside the tree: argmax of pi'(a) - N(a) / (1 + sum N)."""
    num_actions = children_index.shape[2]
    improved_logits(node_visits, node_value, raw_value, children_index, children_prior,
                    children_reward, children_discount, legal, b, node, prior_row, c_visit,
                    c_scale, q_lo, q_hi, wide_lo, wide_hi, scratch)
    softmax_legal(scratch, scratch)
    sum_visits = node_visits[b, node] - 1
    best = -np.inf
    best_a = -1
    for a in range(num_actions):
        if not legal[b, node, a]:
            continue
        c = children_index[b, node, a]
        visits = node_visits[b, c] if c >= 0 else 0
        score = scratch[a] - visits / (1.0 + sum_visits)
        if solver and c >= 0 and node_proven[b, c] and _ruled_out(
                children_reward[b, node, a] + children_discount[b, node, a] * node_value[b, c],
                -win_value, False):
            score = NOT_CHOSEN
        if score > best:
            best = score
            best_a = a
    return best_a


@numba.njit(cache=True)
def gumbel_root_scores(node_visits, node_value, raw_value, children_index, children_prior,
                       children_reward, children_discount, legal, b, prior_row, gumbel_row,
                       c_visit, c_scale, q_lo, q_hi, wide_lo, wide_hi, out):
    """out[a] = g(a) + logit(a) + sigma(completed Q(a)) for the legal root edges, -inf elsewhere.
    Returns the largest root edge visit count."""
    max_visits = improved_logits(node_visits, node_value, raw_value, children_index,
                                 children_prior, children_reward, children_discount, legal, b, 0,
                                 prior_row, c_visit, c_scale, q_lo, q_hi, wide_lo, wide_hi,
                                 out)
    for a in range(len(out)):
        out[a] += gumbel_row[a]
    return max_visits


@numba.njit(cache=True)
def select(tree, root, mode, puct_knobs, gumbel_knobs, solver_knobs, virtual_loss, out_node,
           out_action):
    """One simulation's descent in each active row.

    The groups (module docstring): ``tree`` (TreeArrays), ``root`` (RootInputs),
    ``puct_knobs`` (PuctKnobs, read in MODE_PUCT), ``gumbel_knobs`` (GumbelKnobs, read in
    MODE_GUMBEL), ``solver_knobs`` (SolverKnobs), ``virtual_loss`` (VirtualLoss). Writes, per
    row, the node where the descent stopped and the action to expand from it
    (``out_action = -1`` when it stopped at a terminal node, or with the solver at a proven node
    below the root; either is backed up as is). ``considered_visit[b]`` is the
    sequential-halving visit target at the root (Gumbel). With virtual loss (leaf batching),
    a descent that reaches a child still ``pending`` evaluation stops there with
    ``out_action = COLLISION``; under PUCT the leaves in flight count as lost visits, at a Gumbel
    root (a round of sequential halving in one batch) as visits of their root edges.
    ``forced_playouts > 0``: KataGo's forced playouts at a PUCT root (``_puct_action``).
    """
    (node_visits, node_value, raw_value, node_terminal, node_proven, parents, action_from_parent,
     children_index, children_prior, children_reward, children_discount, legal, num_nodes,
     q_min_max) = tree
    root_prior, gumbel, considered_visit, active = root
    pb_c_init, pb_c_base, use_min_max, forced_k = puct_knobs
    c_visit, c_scale, q_lo, q_hi, tree_bounds = gumbel_knobs
    solver, win_value = solver_knobs
    use_virtual, pending, node_virtual, edge_virtual = virtual_loss
    batch, capacity, num_actions = children_index.shape
    scratch = np.empty(num_actions)
    scores = np.empty(num_actions)
    for b in range(batch):
        out_node[b] = -1
        out_action[b] = -1
        if not active[b]:
            continue
        # The row's tree range holds still during a descent (backup comes after select).
        wide_lo, wide_hi = _widening(q_min_max, b, tree_bounds)
        node = 0
        while True:
            if use_virtual and pending[b, node]:
                out_node[b] = node
                out_action[b] = COLLISION
                break
            if node_terminal[b, node] or (solver and node > 0 and node_proven[b, node]):
                out_node[b] = node
                out_action[b] = -1
                break
            prior_row = root_prior[b] if node == 0 else children_prior[b, node]
            if mode == MODE_GUMBEL and node == 0:
                gumbel_root_scores(node_visits, node_value, raw_value, children_index,
                                   children_prior, children_reward, children_discount, legal, b,
                                   prior_row, gumbel[b], c_visit, c_scale, q_lo, q_hi, wide_lo,
                                   wide_hi, scores)
                a = -1
                best = -np.inf
                for i in range(num_actions):
                    c = children_index[b, 0, i]
                    visits = node_visits[b, c] if c >= 0 else 0
                    if use_virtual and c >= 0:  # a round in flight: its leaves count as visits
                        visits += node_virtual[b, c]
                    if visits == considered_visit[b] and scores[i] > best:
                        best = scores[i]
                        a = i
                if a < 0 and use_virtual and node_virtual[b, 0] > 0:
                    # No action left at the round's target with leaves in flight: the best
                    # overall would be picked on scores that miss them; wait for the backups.
                    out_node[b] = 0
                    out_action[b] = COLLISION
                    break
                if a < 0:  # schedule exhausted (fewer legal actions than planned): best overall
                    for i in range(num_actions):
                        if scores[i] > best:
                            best = scores[i]
                            a = i
            elif mode == MODE_GUMBEL:
                a = _gumbel_interior_action(node_visits, node_value, raw_value, node_proven,
                                            children_index, children_prior, children_reward,
                                            children_discount, legal, b, node, prior_row,
                                            c_visit, c_scale, q_lo, q_hi, wide_lo, wide_hi,
                                            scratch, solver, win_value)
            else:
                a = _puct_action(node_visits, node_value, node_proven, children_index,
                                 children_prior, children_reward, children_discount, legal,
                                 q_min_max, use_min_max, b, node, prior_row, pb_c_init,
                                 pb_c_base, use_virtual, node_virtual, edge_virtual, solver,
                                 win_value, forced_k if node == 0 else 0.0)
            if a < 0:  # no legal action at a non-terminal node: treat it as terminal
                node_terminal[b, node] = True
                out_node[b] = node
                out_action[b] = -1
                break
            child = children_index[b, node, a]
            if child < 0:
                out_node[b] = node
                out_action[b] = a
                break
            node = child


@numba.njit(cache=True)
def expand(tree, rows, nodes, actions, step):
    """Creates the children of K edges (``rows``, ``nodes``, ``actions``: [K] int64) from what
    the model said of them (``step``: StepArrays); returns their node indices [K]."""
    (node_visits, node_value, raw_value, node_terminal, node_proven, parents, action_from_parent,
     children_index, children_prior, children_reward, children_discount, legal, num_nodes,
     q_min_max) = tree
    k_total = len(rows)
    children = np.empty(k_total, np.int64)
    for k in range(k_total):
        children[k] = _allocate_child(node_visits, node_value, parents, action_from_parent,
                                      children_index, num_nodes, rows[k], nodes[k], actions[k])
    fill_children(tree, rows, nodes, actions, children, step)
    return children


@numba.njit(cache=True, inline="always")
def _allocate_child(node_visits, node_value, parents, action_from_parent, children_index,
                    num_nodes, b, parent, a):
    """The next free node of row b as the child of (parent, a), with no visits yet."""
    child = num_nodes[b]
    num_nodes[b] += 1
    children_index[b, parent, a] = child
    parents[b, child] = parent
    action_from_parent[b, child] = a
    node_value[b, child] = 0.0
    node_visits[b, child] = 0
    return child


@numba.njit(cache=True)
def fill_children(tree, rows, nodes, actions, children, step):
    """Writes what the model said about K new children (``step``: StepArrays): the edge's
    reward and discount, the child's value, priors, legal actions and whether it is terminal."""
    (node_visits, node_value, raw_value, node_terminal, node_proven, parents, action_from_parent,
     children_index, children_prior, children_reward, children_discount, legal, num_nodes,
     q_min_max) = tree
    reward, discount, prior, value, child_legal, terminal = step
    num_actions = children_prior.shape[2]
    for k in range(len(rows)):
        b = rows[k]
        parent = nodes[k]
        a = actions[k]
        child = children[k]
        children_reward[b, parent, a] = reward[k]
        children_discount[b, parent, a] = discount[k]
        node_terminal[b, child] = terminal[k]
        raw_value[b, child] = 0.0 if terminal[k] else value[k]
        for i in range(num_actions):
            legal[b, child, i] = child_legal[k, i] and not terminal[k]
            children_prior[b, child, i] = prior[k, i]


@numba.njit(cache=True)
def backup(tree, leaves, solver_knobs):
    """Backs the leaf values up to the roots; ``leaves[b] = -1`` skips row b.

    A new leaf contributes its evaluator value (0 at a terminal node); the value turns into each
    parent's point of view through the edge's reward and discount. With ``solver``, a terminal
    leaf is proven, a proven node passes on its exact value instead of what came from below
    (its mean stays that value), and a parent is proven as soon as its children allow it (see
    the module docstring).
    """
    (node_visits, node_value, raw_value, node_terminal, node_proven, parents, action_from_parent,
     children_index, children_prior, children_reward, children_discount, legal, num_nodes,
     q_min_max) = tree
    solver, win_value = solver_knobs
    batch = len(leaves)
    for b in range(batch):
        node = leaves[b]
        if node < 0:
            continue
        # A new leaf holds its evaluator value; the only nodes revisited as leaves are terminal
        # ones, whose raw value is 0, and (solver) proven ones, which hold their exact value.
        v = raw_value[b, node]
        if solver and node_terminal[b, node] and not node_proven[b, node]:
            node_proven[b, node] = True
            node_value[b, node] = 0.0
        while True:
            n = node_visits[b, node]
            if solver and node_proven[b, node]:
                v = node_value[b, node]
            else:
                node_value[b, node] = (node_value[b, node] * n + v) / (n + 1)
            node_visits[b, node] = n + 1
            parent = parents[b, node]
            if parent < 0:
                break
            a = action_from_parent[b, node]
            if solver and node_proven[b, node] and not node_proven[b, parent]:
                _try_prove(node_value, node_proven, children_index, children_reward,
                           children_discount, legal, b, parent, a, win_value)
            v = children_reward[b, parent, a] + children_discount[b, parent, a] * v
            q = children_reward[b, parent, a] + children_discount[b, parent, a] * node_value[b, node]
            if q < q_min_max[b, 0]:
                q_min_max[b, 0] = q
            if q > q_min_max[b, 1]:
                q_min_max[b, 1] = q
            node = parent


@numba.njit(cache=True)
def _try_prove(node_value, node_proven, children_index, children_reward, children_discount,
               legal, b, node, proven_action, win_value):
    """Proves ``node`` after its child through ``proven_action`` was proven, where it can be:
    that edge reaches ``win_value`` (nothing beats it), or every legal edge is proven (the node
    is worth the best of them). A proven node's value is exact from then on."""
    c = children_index[b, node, proven_action]
    q = children_reward[b, node, proven_action] + children_discount[b, node, proven_action] \
        * node_value[b, c]
    if q >= win_value:
        node_proven[b, node] = True
        node_value[b, node] = q
        return
    best = -np.inf
    for a in range(children_index.shape[2]):
        if not legal[b, node, a]:
            continue
        c = children_index[b, node, a]
        if c < 0 or not node_proven[b, c]:
            return
        best = max(best, children_reward[b, node, a] + children_discount[b, node, a]
                   * node_value[b, c])
    if best > -np.inf:
        node_proven[b, node] = True
        node_value[b, node] = best


@numba.njit(cache=True)
def gumbel_root_result(tree, root, gumbel_knobs, out_policy, out_action):
    """Gumbel MuZero's outputs per row: the improved policy softmax(logits + sigma(completed Q))
    and the action, the best g + logits + sigma(Q) among the most visited root edges."""
    (node_visits, node_value, raw_value, node_terminal, node_proven, parents, action_from_parent,
     children_index, children_prior, children_reward, children_discount, legal, num_nodes,
     q_min_max) = tree
    root_prior, gumbel, _, active = root
    c_visit, c_scale, q_lo, q_hi, tree_bounds = gumbel_knobs
    batch, capacity, num_actions = children_index.shape
    scores = np.empty(num_actions)
    for b in range(batch):
        out_action[b] = -1
        out_policy[b, :] = 0.0
        if not active[b]:
            continue
        wide_lo, wide_hi = _widening(q_min_max, b, tree_bounds)
        max_visits = improved_logits(node_visits, node_value, raw_value, children_index,
                                     children_prior, children_reward, children_discount, legal,
                                     b, 0, root_prior[b], c_visit, c_scale, q_lo, q_hi, wide_lo,
                                     wide_hi, scores)
        softmax_legal(scores, out_policy[b])
        best = -np.inf
        for a in range(num_actions):
            c = children_index[b, 0, a]
            visits = node_visits[b, c] if c >= 0 else 0
            if legal[b, 0, a] and visits == max_visits:
                s = gumbel[b, a] + scores[a]
                if s > best:
                    best = s
                    out_action[b] = a


# --- leaf batching: several leaves per tree per step, with virtual loss ----------------------

@numba.njit(cache=True)
def reserve_leaves(tree, virtual_loss, out_node, out_action, out_leaf):
    """Turns one ``select`` descent per row (with virtual loss) into a leaf in flight.

    An unexpanded edge gets its child node now, marked pending (its evaluation comes with the
    step's batch); a terminal node is its own leaf. Either way the path up to the root takes one
    virtual visit. ``out_leaf[b]`` is the leaf, or -1 (inactive row or collision). Returns the
    number of edges reserved."""
    (node_visits, node_value, raw_value, node_terminal, node_proven, parents, action_from_parent,
     children_index, children_prior, children_reward, children_discount, legal, num_nodes,
     q_min_max) = tree
    use_virtual, pending, node_virtual, edge_virtual = virtual_loss
    batch = len(out_node)
    reserved = 0
    for b in range(batch):
        out_leaf[b] = -1
        node = out_node[b]
        a = out_action[b]
        if node < 0 or a == COLLISION:
            continue
        if a >= 0:
            leaf = _allocate_child(node_visits, node_value, parents, action_from_parent,
                                   children_index, num_nodes, b, node, a)
            children_reward[b, node, a] = 0.0
            children_discount[b, node, a] = 0.0
            pending[b, leaf] = True
            reserved += 1
        else:
            leaf = node
        out_leaf[b] = leaf
        child = leaf
        while True:
            node_virtual[b, child] += 1
            parent = parents[b, child]
            if parent < 0:
                break
            edge_virtual[b, parent, action_from_parent[b, child]] += 1
            child = parent
    return reserved
