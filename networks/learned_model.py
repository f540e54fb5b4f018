"""A MuZero-style network as the engine's step function: search inside a learned model.

:class:`LearnedModel` implements ``engine.types.SearchModel`` for B roots. The latent state of
every tree node lives in one preallocated tensor ``latents [B, N, *hidden_shape]`` on the
network's device, indexed like the tree (row b, node n); the engine hands over node indices, so a
simulation step gathers the K parents' latents, makes ONE batched ``recurrent_inference`` for all
K edges, and writes the K children back in place. Only numpy results (priors, values, rewards)
travel back to the engine.

Sign convention (the engine's, ``engine.types.StepOutput``): a node's value is from the point of
view of the player to move there; an edge's reward is for the player who acted (the one to move at
the parent); ``Q(s, a) = reward + discount * V(child)``. Single-agent games use the environment's
discount. Two-player alternating games (board games, as in MuZero) use ``-discount`` (-1 for
board games): the child's value is the opponent's, so it changes sign in the parent's view. A
learned model knows no turn order, so games where a player may move twice in a row cannot be
searched this way. The learner's targets must follow the same convention (value targets for the
player to move at each unrolled step, reward targets for the player who acted).

A net with EfficientZero's value prefix (``net.value_prefix > 0``, single-agent games) predicts
the sum of the rewards since its LSTM state was reset, which happens below every node whose depth
is a multiple of ``net.value_prefix_horizon`` (the root included), as in EfficientZero's search; an
edge's reward is its child's prefix less its parent's (the child's own prefix below a reset).
Each node keeps its prefix, its LSTM state and its depth beside its latent.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch
from torch import nn

from engine.types import RootOutput, StepOutput
from networks.evaluator import Precision

__all__ = ["LearnedModel"]


class LearnedModel:
    """``engine.types.SearchModel`` over a learned model (MuZero) for ``batch_size`` roots.

    The network needs ``num_actions``, ``observation_shape`` and ``hidden_shape`` attributes,
    ``initial_inference(obs [K, *observation_shape]) -> (.hidden [K, *hidden_shape],
    .policy_logits [K, A], .value_scalar [K])`` and ``recurrent_inference(hidden [K,
    *hidden_shape], actions [K] int64) -> (.hidden, .reward_scalar [K], .policy_logits,
    .value_scalar)``; ``networks.MuZeroNet`` has them.

    Use: ``set_roots(observations, legal_mask)`` with the B current observations (one call for
    all rows, or a subset with ``rows=``), then ``engine.puct_search(model, ...)`` or
    ``engine.gumbel_search(model, ...)``. The roots' legal masks restrict the root only; inside
    the tree every action is allowed and no node is terminal (the model learns what happens
    after the end, MuZero's absorbing states; a net with an end head also says how likely the
    episode has ended, and the edge's discount carries the chance it goes on).

    Every call runs under ``torch.inference_mode()`` with the net in eval mode (batch norm uses
    its running statistics, so row i's result never depends on row j); a net left in training
    mode by a learner is put back afterwards. Global torch state is left alone: thread counts are
    the caller's business (one intra-op thread per actor process: ``torch.set_num_threads(1)``).

    Subtree reuse (``engine.keep_subtree``) moves the latents with the tree (``reindex``); a kept
    root then carries the dynamics' prediction of the new position rather than the representation
    of the real observation, which is why MuZero searches every move from a fresh root.

    Args:
        net: the network (see above). Moved to ``device`` in place, as ``nn.Module.to`` does.
        batch_size: B, the roots searched at once.
        node_capacity: N, nodes per tree: simulations + 1, more to keep subtrees between moves.
            the search makes its trees this size.
        num_players: 1 (single agent: discount ``discount``) or 2 (alternating two-player
            zero-sum: discount ``-discount``).
        discount: the environment's discount gamma in [0, 1] (board games: 1).
        values_bounded: whether values and rewards lie in [-1, 1]; None = ``num_players == 2``.
            Unbounded (single agent): the engine normalises Q by the min and max seen in each
            tree (MuZero's MinMaxStats). Bounded (board games): the engine uses Q as it is, the
            same PUCT scale as AlphaZero's, and MuZero's known bounds [-1, 1]; the model's values
            and rewards are clipped to [-1, 1] so that this holds even for a barely trained net,
            whose categorical support reaches far beyond. A Q can still reach +-2 if the model
            predicts a winning reward and a non-zero value after it; training removes that.
        device: where the latents and the forward passes live; None = the net's device (cpu for
            a freshly built net). Any torch device (cuda too): only numpy results come back.
        autocast_bf16: True, False or ``"auto"`` (the default): ``networks.evaluator.Precision``,
            the same policy as ``NetworkEvaluator`` (bf16 for conv latents from 16 rows on a CPU
            with native bf16, fp32 otherwise; docs/benchmarks.md#self-play). The latents are
            stored in float32 whatever the autocast state, so rounding does not compound along
            a path.
        channels_last: conv weights channels-last (conv latents only).

    Attributes:
        latents: ``[B, N, *hidden_shape]`` float32 on ``device``: node (b, n)'s latent state,
            valid for the nodes of the current trees only. Allocated once here, never per search
            or per simulation.
    """

    def __init__(self, net: nn.Module, batch_size: int, node_capacity: int, *,
                 num_players: int = 1, discount: float = 1.0,
                 values_bounded: bool | None = None,
                 device: str | torch.device | None = None, autocast_bf16: bool | str = "auto",
                 channels_last: bool = True):
        for name, value in (("batch_size", batch_size), ("node_capacity", node_capacity)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if num_players not in (1, 2):
            raise ValueError(f"num_players must be 1 (single agent) or 2 (alternating "
                             f"two-player), got {num_players!r}")
        if not 0.0 <= float(discount) <= 1.0:
            raise ValueError(f"discount must lie in [0, 1], got {discount!r}")
        if device is None:
            first = next(iter(net.parameters()), None)
            device = first.device if first is not None else "cpu"
        self.device = torch.device(device)
        self.net = net.to(self.device)
        self.batch_size = int(batch_size)
        self.node_capacity = int(node_capacity)
        self.num_actions = int(net.num_actions)
        self.observation_shape = tuple(int(d) for d in net.observation_shape)
        self.hidden_shape = tuple(int(d) for d in net.hidden_shape)
        self.num_players = int(num_players)
        self.discount = float(discount)
        # The discount of every edge in the parent's point of view (see the module docstring).
        self.edge_discount = self.discount if self.num_players == 1 else -self.discount
        self.values_bounded = (self.num_players == 2 if values_bounded is None
                               else bool(values_bounded))
        self.autocast_bf16 = autocast_bf16
        self.precision = Precision(len(self.hidden_shape) == 3, self.device, autocast_bf16,
                                   channels_last)
        self.precision.prepare(self.net)
        with torch.no_grad():
            self.latents = torch.zeros((self.batch_size, self.node_capacity, *self.hidden_shape),
                                       dtype=torch.float32, device=self.device)
            self._observations = torch.zeros((self.batch_size, *self.observation_shape),
                                             dtype=torch.float32, device=self.device)
        self._legal = np.zeros((self.batch_size, self.num_actions), bool)
        self._has_root = np.zeros(self.batch_size, bool)
        self.value_prefix = int(getattr(net, "value_prefix", 0) or 0)
        if self.value_prefix:
            if self.num_players != 1:
                raise ValueError("a value prefix sums the rewards of one agent; a two-player "
                                 "game's rewards change point of view at every move")
            self.value_prefix_horizon = int(net.value_prefix_horizon)
            shape = (self.batch_size, self.node_capacity)
            with torch.no_grad():
                # The LSTM's (h, c) after the step into each node, on the device as the latents.
                self._lstm = tuple(torch.zeros((*shape, self.value_prefix), dtype=torch.float32,
                                               device=self.device) for _ in range(2))
            self._prefix = np.zeros(shape)  # each node's predicted value prefix
            self._depth = np.zeros(shape, np.int64)  # each node's depth below its root

    # --- the actor's side ----------------------------------------------------------------------

    def set_roots(self, observations: np.ndarray | torch.Tensor,
                  legal_mask: np.ndarray | None = None, *, rows: np.ndarray | None = None
                  ) -> None:
        """Sets the observations (and root legal masks) the next ``root`` call represents.

        Args:
            observations: ``[K, *observation_shape]`` (numpy or torch, cast to float32 but not
                rescaled: uint8 frames go in as 0..255 unless the caller divides them), from the
                point of view of the player to move; K = B when ``rows`` is None.
            legal_mask: ``[K, A]`` bool, True = legal at the root; None = every action legal
                (Gymnasium games). A row without a legal action is a finished game: search leaves
                it alone and its root is not run through the network.
            rows: ``[K]`` int, the rows to set; None = all B rows in order.

        Raises:
            ValueError: shapes that do not match the model.
        """
        rows = (np.arange(self.batch_size, dtype=np.int64) if rows is None
                else np.asarray(rows, np.int64).reshape(-1))
        if len(rows) and (rows.min() < 0 or rows.max() >= self.batch_size):
            raise ValueError(f"rows must lie in [0, {self.batch_size}), got {rows.tolist()}")
        k = len(rows)
        shape = tuple(observations.shape)
        if shape != (k, *self.observation_shape):
            raise ValueError(f"expected observations of shape {[k, *self.observation_shape]}, "
                             f"got {list(shape)}")
        if legal_mask is None:
            legal = np.ones((k, self.num_actions), bool)
        else:
            legal = np.asarray(legal_mask, bool)
            if legal.shape != (k, self.num_actions):
                raise ValueError(f"expected legal_mask of shape {[k, self.num_actions]}, got "
                                 f"{list(legal.shape)}")
        if isinstance(observations, np.ndarray):
            observations = torch.from_numpy(np.ascontiguousarray(observations, np.float32))
        with torch.inference_mode():
            self._observations[self._index(rows)] = observations.to(self.device, torch.float32)
        self._legal[rows] = legal
        self._has_root[rows] = True

    # --- engine.types.SearchModel --------------------------------------------------------------

    def root(self, rows: np.ndarray) -> RootOutput:
        """Represents the observations of ``rows`` [K] (``h``, then ``f``) into node 0 of each.

        Returns:
            RootOutput with ``prior_logits [K, A]`` float32 (unmasked: search masks them),
            ``value [K]`` float64 and the ``legal_mask [K, A]`` given to ``set_roots``.
        """
        rows = np.asarray(rows, np.int64)
        if not self._has_root[rows].all():
            missing = rows[~self._has_root[rows]].tolist()
            raise ValueError(f"rows {missing} have no root observation; call set_roots first")
        legal = self._legal[rows].copy()
        logits = np.zeros((len(rows), self.num_actions), np.float32)
        value = np.zeros(len(rows))
        live = np.flatnonzero(legal.any(axis=1))
        if len(live):
            index = self._index(rows[live])
            with self._inference(len(live)):
                out = self.net.initial_inference(self._observations[index])
                self.latents[index, 0] = out.hidden.to(self.latents.dtype)
                logits[live] = _numpy(out.policy_logits, np.float32)
                value[live] = self._bound(_numpy(out.value_scalar, np.float64))
        if self.value_prefix:
            self._prefix[rows, 0] = 0.0
            self._depth[rows, 0] = 0
        return RootOutput(prior_logits=logits, value=value, legal_mask=legal)

    def step(self, rows: np.ndarray, nodes: np.ndarray, actions: np.ndarray,
             children: np.ndarray) -> StepOutput:
        """One batched ``recurrent_inference`` for the K edges ``(rows[k], nodes[k],
        actions[k])``; the children's latents go to ``(rows[k], children[k])``.

        Returns:
            StepOutput: the predicted ``reward [K]`` (for the player who acted), ``discount [K]``
            (``edge_discount``; times the chance the episode goes on, 1 - sigmoid(end_logit),
            for a net with an end head), ``prior_logits [K, A]`` float32 and ``value [K]`` at
            the children; ``legal_mask`` and ``terminal`` None (all actions allowed, no
            terminals).
        """
        k = len(rows)
        if k and int(np.max(children)) >= self.node_capacity:
            # Caught here: an out-of-range index would be a device-side assert on a GPU.
            raise ValueError(f"child node {int(np.max(children))} is beyond node_capacity "
                             f"{self.node_capacity}; search with trees of at most that many "
                             "nodes (leave search's node_capacity unset)")
        row_index = self._index(rows)
        node_index, child_index = self._index(nodes), self._index(children)
        with self._inference(k):
            parents = self.latents[row_index, node_index]
            if self.value_prefix:
                rows_, nodes_ = np.asarray(rows, np.int64), np.asarray(nodes, np.int64)
                depth = self._depth[rows_, nodes_]
                reset = depth % self.value_prefix_horizon == 0
                keep = self._index(~reset)[:, None].to(torch.float32)
                state = tuple(part[row_index, node_index] * keep for part in self._lstm)
                out = self.net.recurrent_inference(parents, self._index(actions), state)
                prefix = _numpy(out.reward_scalar, np.float64)
                reward = self._bound(prefix - np.where(reset, 0.0, self._prefix[rows_, nodes_]))
                children_ = np.asarray(children, np.int64)
                self._prefix[rows_, children_] = prefix
                self._depth[rows_, children_] = depth + 1
                for part, new in zip(self._lstm, out.lstm_state):
                    part[row_index, child_index] = new.to(part.dtype)
            else:
                out = self.net.recurrent_inference(parents, self._index(actions))
                reward = self._bound(_numpy(out.reward_scalar, np.float64))
            self.latents[row_index, child_index] = out.hidden.to(self.latents.dtype)
            logits = _numpy(out.policy_logits, np.float32)
            value = self._bound(_numpy(out.value_scalar, np.float64))
            discount = np.full(k, self.edge_discount)
            end_logit = getattr(out, "end_logit", None)
            if end_logit is not None:  # the edge goes on with the chance the episode has not ended
                discount = discount * (1.0 - _numpy(torch.sigmoid(end_logit.float()), np.float64))
        return StepOutput(reward=reward, discount=discount, prior_logits=logits, value=value)

    def reindex(self, rows: np.ndarray, old_nodes: np.ndarray, new_nodes: np.ndarray) -> None:
        """Node ``new_nodes[k]`` of row ``rows[k]`` takes the latent of node ``old_nodes[k]``."""
        rows, old_nodes, new_nodes = (np.asarray(x, np.int64) for x in (rows, old_nodes, new_nodes))
        moved = old_nodes != new_nodes
        if not moved.any():
            return
        row_index = self._index(rows[moved])
        with torch.inference_mode():
            # The right-hand side is gathered into a new tensor before the scatter, so the order
            # of the pairs does not matter.
            self.latents[row_index, self._index(new_nodes[moved])] = \
                self.latents[row_index, self._index(old_nodes[moved])]
            if self.value_prefix:
                for part in self._lstm:
                    part[row_index, self._index(new_nodes[moved])] = \
                        part[row_index, self._index(old_nodes[moved])]
                # Depths stay those below the first root: they say where the states were reset.
                for array in (self._prefix, self._depth):
                    array[rows[moved], new_nodes[moved]] = array[rows[moved], old_nodes[moved]]

    # --- helpers -------------------------------------------------------------------------------

    def _index(self, values: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(values, np.int64)).to(self.device)

    def _bound(self, values: np.ndarray) -> np.ndarray:
        return np.clip(values, -1.0, 1.0) if self.values_bounded else values

    @contextlib.contextmanager
    def _inference(self, batch: int):
        was_training = self.net.training
        if was_training:
            self.net.eval()
        try:
            with torch.inference_mode(), self.precision.autocast(batch):
                yield
        finally:
            if was_training:
                self.net.train()


def _numpy(tensor: torch.Tensor, dtype) -> np.ndarray:
    """A result tensor as a numpy array on the host (float32 first: numpy has no bfloat16)."""
    return tensor.detach().float().cpu().numpy().astype(dtype, copy=False)
