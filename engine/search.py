"""The simulation core under both entry points, ``engine.puct_search`` (AlphaZero / MuZero) and
``engine.gumbel_search`` (Gumbel MuZero): it readies B trees and their roots, runs the
simulations (select, one batched model step, expand, backup) and assembles the output. Each
entry point brings its own selection rule (kernel knobs) and its own root output."""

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


@dataclass(frozen=True)
class Roots:
    """B trees ready to simulate: roots evaluated, solver settled."""

    tree: Tree
    active: np.ndarray  # [B] bool, rows that search (a legal move, root not terminal)
    prior: np.ndarray  # [B, A] float64, the roots' priors (a copy the entry point may noise)
    solver: kernels.SolverKnobs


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


def start(model: SearchModel, *, num_simulations: int, tree: Tree | None,
          node_capacity: int | None, solver: bool | None) -> Roots:
    """Checks the shared knobs, makes (or takes) the trees and evaluates the empty rows' roots
    (the entry points' ``tree``, ``node_capacity`` and ``solver``)."""
    if num_simulations < 1:
        raise ValueError(f"num_simulations must be >= 1, got {num_simulations}")
    if tree is None:
        capacity = node_capacity or getattr(model, "node_capacity", num_simulations + 1)
        tree = Tree.empty(model.batch_size, capacity, model.num_actions)
    if int(tree.num_nodes.max()) + num_simulations > tree.capacity:
        raise ValueError(
            f"tree capacity {tree.capacity} is too small for {int(tree.num_nodes.max())} kept "
            f"nodes + {num_simulations} simulations")
    exact_terminals = bool(getattr(model, "exact_terminals", False))
    if solver is None:
        solver = exact_terminals
    elif solver and not exact_terminals:
        raise ValueError(f"solver=True needs a model whose terminals are exact "
                         f"(model.exact_terminals True); {type(model).__name__} has none")
    # The best value there is: a child edge worth it proves its parent at once.
    win_value = 1.0 if getattr(model, "values_bounded", False) else np.inf
    _evaluate_roots(model, tree)
    active = tree.legal[:, 0, :].any(axis=1) & ~tree.node_terminal[:, 0]
    return Roots(tree, active, tree.children_prior[:, 0, :].copy(),
                 kernels.SolverKnobs(bool(solver), float(win_value)))


def simulate(model: SearchModel, roots: Roots, num_simulations: int, root: kernels.RootInputs,
             mode: int, puct: tuple, gumbel: tuple,
             schedules: list[tuple[int, ...]] | None = None) -> None:
    """``num_simulations`` simulations in every active row, one model step each: descend by
    ``mode``'s rule, expand the leaf, back its value up. ``schedules[b][k]`` (Gumbel) is
    written to ``root.considered_visit[b]`` before simulation k."""
    tree = roots.tree
    # The kernels' groups as plain tuples (see engine.kernels), made once per search.
    t, root_args, solver = tree.arrays(), tuple(root), tuple(roots.solver)
    puct_args, gumbel_args = tuple(puct), tuple(gumbel)
    out_node = np.empty(tree.batch_size, np.int64)
    out_action = np.empty(tree.batch_size, np.int64)
    no_virtual = kernels.no_virtual_loss()
    for sim in range(num_simulations):
        if schedules is not None:
            root.considered_visit[:] = [s[sim] for s in schedules]
        kernels.select(t, root_args, mode, puct_args, gumbel_args, solver, no_virtual, out_node,
                       out_action)
        leaves = out_node.copy()
        rows = np.flatnonzero(out_action >= 0)
        if len(rows):
            nodes = out_node[rows]
            actions = out_action[rows]
            children = tree.num_nodes[rows].astype(np.int64)
            step = model.step(rows, nodes, actions, children)
            leaves[rows] = kernels.expand(t, rows, nodes, actions,
                                          step_arrays(step, tree.num_actions))
        kernels.backup(t, leaves, solver)


def simulate_in_batches(model: SearchModel, roots: Roots, num_simulations: int,
                        root: kernels.RootInputs, mode: int, puct: tuple, gumbel: tuple,
                        leaves_per_step: int,
                        schedules: list[tuple[int, ...]] | None = None) -> None:
    """``simulate`` with several leaves per tree per model call: descend with virtual loss,
    reserve the leaves, evaluate the new ones in one batch, then remove the virtual loss and
    back every leaf up in the order it was found. A row's step ends at a collision, after
    ``leaves_per_step`` leaves, and (Gumbel, ``schedules`` given) at the end of its round of
    sequential halving: the simulations that share one root visit target, one per considered
    action, each into its own subtree, so the round's leaves are those it would find one by
    one, but for which actions a new phase keeps, picked here on the scores at the round's
    start (Danihelka et al.'s rule) where ``simulate`` re-scores after each backup (mctx)."""
    tree = roots.tree
    # The kernels' groups as plain tuples (see engine.kernels).
    t, solver, puct_args, gumbel_args = tree.arrays(), tuple(roots.solver), tuple(puct), \
        tuple(gumbel)
    batch, capacity, num_actions = tree.children_index.shape
    loss = kernels.VirtualLoss(True, np.zeros((batch, capacity), bool),
                               np.zeros((batch, capacity), np.int32),
                               np.zeros((batch, capacity, num_actions), np.int32))
    virtual, pending = tuple(loss), loss.pending
    done = np.zeros(batch, np.int64)
    every_row = np.arange(batch)
    # [B, n + 1]: each row's root visit target by simulation; the sentinel ends the last round.
    plan = None if schedules is None else np.array(
        [list(s) + [-1] for s in schedules], np.int64).reshape(batch, num_simulations + 1)
    out_node = np.empty(batch, np.int64)
    out_action = np.empty(batch, np.int64)
    while True:
        open_rows = root.active & (done < num_simulations)
        if not open_rows.any():
            return
        if plan is not None:  # each row's round: the simulations that share its next target
            round_target = plan[every_row, done]
            root.considered_visit[:] = round_target
        leaves = []
        for _ in range(leaves_per_step):
            kernels.select(t, tuple(root._replace(active=open_rows)), mode, puct_args,
                           gumbel_args, solver, virtual, out_node, out_action)
            leaf = np.empty(batch, np.int64)
            kernels.reserve_leaves(t, virtual, out_node, out_action, leaf)
            found = leaf >= 0
            done += found
            leaves.append(leaf)
            # a collision ends the row's step; so do its last simulation and its round's end
            open_rows &= found & (done < num_simulations)
            if plan is not None:
                open_rows &= plan[every_row, done] == round_target
            if not open_rows.any():
                break
        rows, children = (x.astype(np.int64) for x in np.nonzero(pending))
        if len(rows):  # the step's new leaves, in one model call
            nodes = tree.parents[rows, children].astype(np.int64)
            actions = tree.action_from_parent[rows, children].astype(np.int64)
            step = model.step(rows, nodes, actions, children)
            kernels.fill_children(t, rows, nodes, actions, children,
                                  step_arrays(step, num_actions))
            pending[rows, children] = False
        loss.node_virtual[:] = 0
        loss.edge_virtual[:] = 0
        for leaf in leaves:
            kernels.backup(t, leaf, solver)


def step_arrays(step, num_actions: int) -> tuple:
    """A model step's outputs as the kernels take them, a plain tuple in ``kernels.StepArrays``'
    order (priors softmaxed over the legal actions; no mask: all legal, no terminal flags: none
    terminal)."""
    k = len(step.reward)
    child_legal = (np.ones((k, num_actions), bool) if step.legal_mask is None
                   else np.asarray(step.legal_mask, bool))
    terminal = (np.zeros(k, bool) if step.terminal is None
                else np.asarray(step.terminal, bool))
    prior = masked_softmax(np.asarray(step.prior_logits), child_legal)
    return tuple(kernels.StepArrays(np.asarray(step.reward, np.float64),
                                    np.asarray(step.discount, np.float64), prior,
                                    np.asarray(step.value, np.float64), child_legal, terminal))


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


def output(roots: Roots, action: np.ndarray, policy: np.ndarray,
           action_policy: np.ndarray) -> SearchOutput:
    """The SearchOutput of ``roots``' trees with an entry point's move and targets."""
    tree = roots.tree
    proven = np.where(tree.node_proven[:, 0] & roots.active, tree.node_value[:, 0], np.nan)
    return SearchOutput(
        action=action,
        visit_counts=tree.child_visits(0),
        policy=policy,
        action_policy=action_policy,
        root_value=tree.node_value[:, 0].copy(),
        raw_root_value=tree.raw_value[:, 0].copy(),
        q_values=tree.child_q(0),
        proven=proven,
        tree=tree,
    )


def solver_allowed(roots: Roots) -> tuple[np.ndarray | None, np.ndarray]:
    """The root edges the solver lets a move take, [B, A] bool (None with the solver off), and
    the active rows where that leaves out a legal edge, [B] bool: at a proven root the edges
    proven at its value, elsewhere every legal edge but those proven lost. Rows not narrowed
    keep their targets as without the solver."""
    tree, active = roots.tree, roots.active
    if not roots.solver.enabled:
        return None, np.zeros(tree.batch_size, bool)
    index = tree.children_index[:, 0, :]
    child_proven = (index >= 0) & np.take_along_axis(tree.node_proven, np.maximum(index, 0),
                                                     axis=1)
    q = tree.child_q(0)
    legal = tree.legal[:, 0, :]
    root_proven = tree.node_proven[:, 0][:, None]
    with np.errstate(invalid="ignore"):
        at_value = child_proven & (q >= tree.node_value[:, 0][:, None])
        lost = child_proven & (q <= -roots.solver.win_value)
    allowed = legal & np.where(root_proven, at_value, ~lost)
    narrowed = active & (allowed != legal).any(axis=1) & allowed.any(axis=1)
    return allowed, narrowed


def kept_on(weights, allowed, prior):
    """``weights`` [K, A] kept on the ``allowed`` edges; a row left with no weight takes the
    allowed edges' priors instead."""
    kept = weights * allowed
    return np.where(kept.sum(axis=1, keepdims=True) > 0, kept, prior * allowed)
