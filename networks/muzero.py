"""The MuZero model: representation h, dynamics g and prediction f on a shared trunk family.

- ``h(obs) -> hidden``: the trunk of the observation, min-max scaled to [0, 1] per sample.
- ``g(hidden, action) -> (reward, next hidden)``: the hidden state with the action appended as
  planes (board planes) or a one-hot vector (flat observations), through a trunk.
- ``f(hidden) -> (policy logits, value)``: optional residual blocks, then policy and value heads.

Values and rewards are categorical over ``2 S + 1`` support points (see ``networks.support``);
the inference methods return both the logits (for the losses) and the scalars (for search).
Board observations ``[C, H, W]`` give hidden states ``[channels, H, W]``; flat ``[F]`` give
``[channels]``; image frames with ``stem="downsample"`` give ``[channels, ceil(H / 16),
ceil(W / 16)]`` (84x84 -> 6x6, MuZero's Atari representation); small grids with
``stem="halve"`` give ``[channels, ceil(H / 2), ceil(W / 2)]`` (MinAtar's 10x10 -> 5x5).

Optionally (``value_prefix > 0``) EfficientZero's value prefix: the dynamics' reward head is an
LSTM over the unrolled steps that predicts the sum of the rewards since its state was last reset
(the value prefix) instead of each step's reward; a step's reward is then the difference of two
prefixes (``networks.LearnedModel`` and the learner take it apart), so the model need not say
at which step of a few a reward arrives, only how much has arrived by then.

Optionally (``projection > 0``) a SimSiam-style projector and predictor for EfficientZero's
temporal consistency loss: ``project(g(s, a))`` is pulled towards ``project(h(o'),
predictor=False)`` of the real next observation, see :func:`consistency_loss`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from .support import support_to_scalar
from .trunks import (ConvTower, DownsampleStem, PolicyHead, ResidualBlock, ResidualMLPBlock,
                     ScalarHead, SpecMixin, check_nonnegative, check_positive, check_shape,
                     downsampled_size, make_tower)

ACTION_ENCODINGS = ("auto", "spatial", "columns", "onehot")
"""How a board model's dynamics sees the action (flat models always take a one-hot vector):

- ``spatial``: one plane, 1 at the action's cell, for A == H * W, or A == H * W + 1 with a second
  plane of ones for the last action (pass), as MuZero does for Go;
- ``columns``: one plane, 1 on the action's column, for A == W (a move names a column, as in
  connect4): the dynamics sees where the move lands instead of having to work out which
  column a constant plane stands for from the board's edges
  (docs/muzero.md#how-the-dynamics-sees-a-move);
- ``onehot``: A constant planes, plane ``a`` all ones, as MuZero does for Atari;
- ``auto``: ``spatial`` when A fits the board's cells, else ``columns`` when it fits its columns,
  else ``onehot``. A net's spec keeps the encoding ``auto`` chose; a spec written before
  ``columns`` existed says ``auto`` and is read with the rule of then (``spatial``, else
  ``onehot``), so old checkpoints load as they were trained.

Behind a halving or downsampling stem the hidden grid no longer matches the board's cells, so only
``onehot`` planes (beside the hidden state, as in MuZero's Atari dynamics) apply there.
"""

VALUE_TRANSFORMS = ("h", "none")
"""How the value and reward supports see a scalar: through MuZero's h, or as it is."""

STEMS = ("plain", "halve", "downsample")
"""The representation's stem for ``[C, H, W]`` observations:

- ``plain``: a full-resolution conv-bn-relu stem (board games), hidden ``[channels, H, W]``;
- ``halve``: one stride-2 conv-bn-relu stem, hidden ``[channels, ceil(H / 2), ceil(W / 2)]``: a
  quarter of the cells for every convolution of h's blocks, of g at each step and of f's heads
  (MinAtar's 10x10 frames: 5x5), where the full grid's 3x3 convolutions set the learned
  model's cost (docs/muzero.md#speed);
- ``downsample``: :class:`networks.trunks.DownsampleStem` (image frames, e.g. 84x84 Atari),
  hidden ``[channels, ceil(H / 16), ceil(W / 16)]``.
"""


def reduced_grid(stem: str, size: int) -> int:
    """The hidden grid's side behind ``stem`` for an observation side ``size``."""
    if stem == "downsample":
        return downsampled_size(size)
    if stem == "halve":
        return (size + 1) // 2
    return size


class InitialInference(NamedTuple):
    """``MuZeroNet.initial_inference`` of B observations (a tuple in this order)."""

    hidden: torch.Tensor  # [B, *hidden_shape], min-max scaled to [0, 1] per row
    policy_logits: torch.Tensor  # [B, A]
    value_scalar: torch.Tensor  # [B], support_to_scalar(value_logits)
    value_logits: torch.Tensor  # [B, 2 * support_size + 1]


class RecurrentInference(NamedTuple):
    """``MuZeroNet.recurrent_inference`` of B (hidden, action) pairs (a tuple in this order).

    With a value prefix (``MuZeroNet.value_prefix > 0``) ``reward_*`` are the value prefix's: the
    sum of the rewards of the steps since the LSTM state passed in was reset, this one's
    included; ``lstm_state`` is the state after this step. Without, ``lstm_state`` is None.
    """

    hidden: torch.Tensor  # [B, *hidden_shape], the next hidden state, scaled to [0, 1] per row
    reward_scalar: torch.Tensor  # [B], support_to_scalar(reward_logits)
    reward_logits: torch.Tensor  # [B, 2 * reward_support_size + 1]
    policy_logits: torch.Tensor  # [B, A], at the next hidden state
    value_scalar: torch.Tensor  # [B], at the next hidden state
    value_logits: torch.Tensor  # [B, 2 * support_size + 1]
    lstm_state: tuple[torch.Tensor, torch.Tensor] | None = None  # (h, c), each [B, value_prefix]
    end_logit: torch.Tensor | None = None  # [B], logit of "the episode has ended here" (MuZeroNet(end_head=True)); None without the head


def min_max_scale(hidden: torch.Tensor) -> torch.Tensor:
    """[B, ...] -> [B, ...] with each row mapped affinely onto [0, 1] (MuZero appendix G).

    A constant row maps to 0 (its range is floored at 1e-5 to avoid dividing by zero).
    """
    # Two reductions over the row's dimensions in place, not torch.aminmax of a flattened
    # copy: on the CPU aminmax reduces row by row without vectorising (in inference 2.9-12x
    # slower than this at 32-256 rows, bench/min_max_scale.py; torch 2.13, Zen 4), and
    # flattening copies a channels-last state, which the result then leaves (the next conv
    # copied it back). The learner's step runs 1.17-1.22x faster for it (docs/muzero.md#speed).
    # The values and the gradients (ties included) are the same.
    rows = tuple(range(1, hidden.dim()))
    low, high = hidden.amin(rows, keepdim=True), hidden.amax(rows, keepdim=True)
    return (hidden - low) / (high - low).clamp_min(1e-5)


def resolve_action_encoding(encoding: str, observation_shape: tuple[int, ...],
                            num_actions: int, *, downsampled: bool = False,
                            columns: bool = True) -> str:
    """The concrete encoding (``spatial``, ``columns``, ``onehot``; ``onehot`` for flat
    observations and behind a downsampling stem). ``columns=False``: ``auto`` as it was before
    the ``columns`` encoding (old specs)."""
    if encoding not in ACTION_ENCODINGS:
        raise ValueError(f"action_encoding must be one of {ACTION_ENCODINGS}, got {encoding!r}")
    if len(observation_shape) == 1:
        return "onehot"
    if downsampled:
        if encoding in ("spatial", "columns"):
            raise ValueError(f"action_encoding {encoding!r} needs a full-resolution hidden "
                             "state; behind stem 'halve' or 'downsample' use 'onehot' or 'auto'")
        return "onehot"
    cells = observation_shape[1] * observation_shape[2]
    width = observation_shape[2]
    fits = num_actions in (cells, cells + 1)
    if encoding == "spatial" and not fits:
        raise ValueError(f"action_encoding 'spatial' needs num_actions == H * W ({cells}) or "
                         f"H * W + 1, got {num_actions}")
    if encoding == "columns" and num_actions != width:
        raise ValueError(f"action_encoding 'columns' needs num_actions == W ({width}), got "
                         f"{num_actions}")
    if encoding == "auto":
        if fits:
            return "spatial"
        return "columns" if columns and num_actions == width else "onehot"
    return encoding


def action_planes(encoding: str, num_actions: int, board: tuple[int, int]) -> int:
    """How many planes ``encode_actions`` gives a board model."""
    if encoding == "onehot":
        return num_actions
    if encoding == "columns":
        return 1
    return 1 if num_actions == board[0] * board[1] else 2


def encode_actions(actions: torch.Tensor, encoding: str, num_actions: int,
                   board: tuple[int, int] | None, dtype: torch.dtype) -> torch.Tensor:
    """actions [B] int -> [B, A] one-hot (``board`` None) or [B, planes, H, W] planes."""
    onehot = F.one_hot(actions.long(), num_actions).to(dtype)  # [B, A]
    if board is None:
        return onehot
    h, w = board
    if encoding == "onehot":
        return onehot[:, :, None, None].expand(-1, -1, h, w)
    if encoding == "columns":
        return onehot[:, None, None, :].expand(-1, 1, h, w)
    cells = onehot[:, : h * w].view(-1, 1, h, w)
    if num_actions == h * w:
        return cells
    passed = onehot[:, h * w, None, None, None].expand(-1, 1, h, w)
    return torch.cat([cells, passed], dim=1)


class Representation(nn.Module):
    """h: obs [B, *observation_shape] -> hidden [B, *hidden_shape], scaled to [0, 1].

    ``stem="downsample"`` (image observations only): :class:`DownsampleStem` with
    ``stem_blocks`` per stage, then ``blocks`` residual blocks at the reduced resolution;
    ``stem="halve"``: a stride-2 conv-bn-relu, then ``blocks`` residual blocks at half the
    resolution.
    """

    def __init__(self, observation_shape: tuple[int, ...], channels: int, blocks: int,
                 stem: str = "plain", stem_blocks: int = 1):
        super().__init__()
        if stem == "downsample":
            self.tower = nn.Sequential(
                DownsampleStem(observation_shape[0], channels, stem_blocks),
                *(ResidualBlock(channels) for _ in range(blocks)))
        elif stem == "halve":
            self.tower = ConvTower(observation_shape[0], channels, blocks, stride=2)
        else:
            self.tower = make_tower(observation_shape, channels, blocks)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return min_max_scale(self.tower(obs))


class ValuePrefixHead(nn.Module):
    """EfficientZero's value prefix: trunk features [B, *trunk_shape] and an LSTM state ->
    (prefix logits [B, outputs], the next state).

    Conv: 1x1 conv to ``value_channels``, bn, relu, flatten; flat: the features as they are.
    Then an LSTM cell of ``lstm_size`` units, bn, relu, linear to ``hidden``, relu, linear
    (EfficientZero's head behind its LSTM). The cell runs in float32 whatever the autocast (its
    state is carried from step to step, so rounding would compound along a path).
    """

    def __init__(self, trunk_shape: tuple[int, ...], lstm_size: int, hidden: int, outputs: int,
                 value_channels: int = 1):
        super().__init__()
        if len(trunk_shape) == 3:
            c, h, w = trunk_shape
            self.reduce = nn.Sequential(nn.Conv2d(c, value_channels, 1, bias=False),
                                        nn.BatchNorm2d(value_channels), nn.ReLU(), nn.Flatten())
            features = value_channels * h * w
        else:
            self.reduce = nn.Identity()
            features = trunk_shape[0]
        self.lstm = nn.LSTMCell(features, lstm_size)
        self.out = nn.Sequential(nn.BatchNorm1d(lstm_size), nn.ReLU(), nn.Linear(lstm_size, hidden),
                                 nn.ReLU(), nn.Linear(hidden, outputs))

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        reduced = self.reduce(x).float()
        with torch.autocast(device_type=reduced.device.type, enabled=False):
            if state is not None:
                state = (state[0].float(), state[1].float())
            h, c = self.lstm(reduced, state)
        return self.out(h), (h, c)


class Dynamics(nn.Module):
    """g: (hidden [B, *hidden_shape], action [B, *action_shape]) -> (reward logits, next hidden,
    the value prefix's next LSTM state or None).

    The reward (or the value prefix, ``value_prefix`` > 0: the LSTM's units) comes from the
    trunk's output before scaling; the next hidden state is scaled.
    """

    def __init__(self, hidden_shape: tuple[int, ...], action_channels: int, blocks: int,
                 hidden: int, reward_outputs: int, value_channels: int, value_prefix: int = 0):
        super().__init__()
        channels = hidden_shape[0]
        self.tower = make_tower((channels + action_channels, *hidden_shape[1:]), channels, blocks)
        self.value_prefix = value_prefix
        self.reward = (ValuePrefixHead(hidden_shape, value_prefix, hidden, reward_outputs,
                                       value_channels) if value_prefix
                       else ScalarHead(hidden_shape, hidden, reward_outputs, value_channels))

    def forward(self, hidden_state: torch.Tensor, encoded_actions: torch.Tensor,
                lstm_state: tuple[torch.Tensor, torch.Tensor] | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
        if encoded_actions.dim() == 4 and hidden_state.is_contiguous(
                memory_format=torch.channels_last):
            # The planes in the state's layout first: a cat of a channels-last state with
            # expanded planes takes a slow strided path (1.3x this one at 68 MinAtar rows).
            encoded_actions = encoded_actions.contiguous(memory_format=torch.channels_last)
        features = self.tower(torch.cat([hidden_state, encoded_actions], dim=1))
        if self.value_prefix:
            logits, lstm_state = self.reward(features, lstm_state)
            return logits, min_max_scale(features), lstm_state
        return self.reward(features), min_max_scale(features), None


class Prediction(nn.Module):
    """f: hidden [B, *hidden_shape] -> (policy logits [B, A], value logits [B, 2 S + 1])."""

    def __init__(self, hidden_shape: tuple[int, ...], num_actions: int, blocks: int, hidden: int,
                 value_outputs: int, policy_channels: int, value_channels: int):
        super().__init__()
        block = ResidualBlock if len(hidden_shape) == 3 else ResidualMLPBlock
        self.blocks = nn.Sequential(*(block(hidden_shape[0]) for _ in range(blocks)))
        self.policy = PolicyHead(hidden_shape, num_actions, policy_channels)
        self.value = ScalarHead(hidden_shape, hidden, value_outputs, value_channels)

    def forward(self, hidden_state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.blocks(hidden_state)
        return self.policy(features), self.value(features)


class Projection(nn.Module):
    """EfficientZero's SimSiam-style heads on a flattened hidden state.

    projector: linear-bn-relu-linear-bn, ``[B, prod(hidden_shape)] -> [B, width]``;
    predictor: linear-bn-relu-linear, ``[B, width] -> [B, width]`` through a ``width // 4``
    bottleneck (SimSiam's ratio). Batch norm, as in EfficientZero, so train on batches > 1.
    """

    def __init__(self, hidden_shape: tuple[int, ...], width: int):
        super().__init__()
        features = 1
        for d in hidden_shape:
            features *= d
        bottleneck = max(1, width // 4)
        self.projector = nn.Sequential(
            nn.Flatten(), nn.Linear(features, width), nn.BatchNorm1d(width), nn.ReLU(),
            nn.Linear(width, width), nn.BatchNorm1d(width))
        self.predictor = nn.Sequential(
            nn.Linear(width, bottleneck), nn.BatchNorm1d(bottleneck), nn.ReLU(),
            nn.Linear(bottleneck, width))


def consistency_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """EfficientZero's temporal consistency loss per row: the negative cosine similarity
    ``-cos(predicted, stop_gradient(target))``, [B, W] x [B, W] -> [B] in [-1, 1].

    ``predicted = net.project(dynamics_hidden)``, ``target = net.project(net.representation(
    next_obs), predictor=False)``; the target's gradient is stopped here (SimSiam).
    """
    return -F.cosine_similarity(predicted, target.detach(), dim=-1)


class MuZeroNet(SpecMixin, nn.Module):
    """Representation, dynamics and prediction for one game's shapes.

    Args:
        observation_shape: ``[C, H, W]`` (conv trunks) or ``[F]`` (MLP trunks).
        num_actions: A.
        blocks: residual blocks of the representation (and of the dynamics trunk unless
            ``dynamics_blocks`` says otherwise).
        dynamics_blocks: residual blocks of the dynamics trunk; None = ``blocks``. Every
            simulation and every unrolled step runs g, so its depth sets most of the model's
            cost (EfficientZero, Atari: 1).
        channels: trunk width (conv channels or MLP units): the hidden state's leading size.
        hidden: units of the hidden layer of the value and reward heads.
        support_size: S of the value support (2 S + 1 logits); 300 in MuZero (Atari).
        reward_support_size: S of the reward support; 300 in MuZero (Atari).
        prediction_blocks: residual blocks of the prediction function before its heads.
        action_encoding: see ``ACTION_ENCODINGS`` (board observations only).
        policy_channels, value_channels: 1x1-conv widths of the conv heads (2 and 1).
        stem: the representation's stem for ``[C, H, W]`` observations, see ``STEMS``:
            ``"plain"`` (boards), ``"halve"`` (small frames: hidden ``[channels, ceil(H / 2),
            ceil(W / 2)]``) or ``"downsample"`` (image frames; hidden ``[channels,
            ceil(H / 16), ceil(W / 16)]``). Flat observations take ``"plain"`` (an MLP).
        stem_blocks: residual blocks per stage of the downsampling stem (MuZero: 2, 3, 3).
        projection: width of EfficientZero's projector and predictor heads (``project``);
            0 = none (no parameters added). EfficientZero: 256 for Atari.
        value_transform: ``"h"`` (MuZero's supports over h(x)) or ``"none"`` (over x itself,
            for values and rewards on a few integers: board games), for both supports; see
            ``networks.support``.
        value_prefix: units of EfficientZero's value-prefix LSTM in the dynamics (its reward
            head then predicts the sum of the rewards since the state's reset, see
            ``RecurrentInference``); 0 = a reward per step (MuZero). EfficientZero: 512.
        value_prefix_horizon: the unrolled steps between the LSTM's resets, in training and in
            search (where it resets below every node at a multiple of it, the root included);
            EfficientZero: 5, its unroll length.
        end_head: a head on the dynamics' next hidden state that predicts whether the episode
            has ended there (``RecurrentInference.end_logit``, trained on the unrolls that cross
            a terminated end); search then discounts each edge by the chance it goes on, as a
            world model's continue predictor (Dreamer's) does. MuZero has none: its value and
            reward learn the absorbing states past the end instead.
    """

    def __init__(self, observation_shape, num_actions: int, *, blocks: int = 5,
                 channels: int = 64, hidden: int = 64, support_size: int = 300,
                 reward_support_size: int = 300, prediction_blocks: int = 0,
                 action_encoding: str = "auto", policy_channels: int = 2,
                 value_channels: int = 1, stem: str = "plain", stem_blocks: int = 1,
                 projection: int = 0, value_transform: str = "h",
                 dynamics_blocks: int | None = None, value_prefix: int = 0,
                 value_prefix_horizon: int = 5, end_head: bool = False):
        super().__init__()
        if value_transform not in VALUE_TRANSFORMS:
            raise ValueError(f"value_transform must be one of {VALUE_TRANSFORMS}, got "
                             f"{value_transform!r}")
        shape = check_shape(observation_shape)
        check_positive(num_actions=num_actions, channels=channels, hidden=hidden,
                       support_size=support_size, reward_support_size=reward_support_size,
                       policy_channels=policy_channels, value_channels=value_channels)
        check_nonnegative(blocks=blocks, prediction_blocks=prediction_blocks,
                          stem_blocks=stem_blocks, projection=projection,
                          value_prefix=value_prefix)
        check_positive(value_prefix_horizon=value_prefix_horizon)
        if dynamics_blocks is not None:
            check_nonnegative(dynamics_blocks=dynamics_blocks)
        if stem not in STEMS:
            raise ValueError(f"stem must be one of {STEMS}, got {stem!r}")
        if stem != "plain" and len(shape) != 3:
            raise ValueError(f"stem {stem!r} needs image observations [C, H, W], got "
                             f"{list(shape)}")
        downsampled = stem != "plain"
        self.action_encoding = resolve_action_encoding(action_encoding, shape, num_actions,
                                                       downsampled=downsampled)
        # The spec keeps the encoding chosen, so that "auto" may choose differently later.
        self._spec = dict(observation_shape=list(shape), num_actions=num_actions, blocks=blocks,
                          channels=channels, hidden=hidden, support_size=support_size,
                          reward_support_size=reward_support_size,
                          prediction_blocks=prediction_blocks,
                          action_encoding=self.action_encoding,
                          policy_channels=policy_channels, value_channels=value_channels,
                          stem=stem, stem_blocks=stem_blocks, projection=projection)
        # Absent from the spec of the nets built before each option, and so left out at its default.
        if value_transform != "h":
            self._spec["value_transform"] = value_transform
        if dynamics_blocks is not None:
            self._spec["dynamics_blocks"] = dynamics_blocks
        if value_prefix:
            self._spec["value_prefix"] = value_prefix
            self._spec["value_prefix_horizon"] = value_prefix_horizon
        if end_head:
            self._spec["end_head"] = True
        self.value_prefix = value_prefix
        self.value_prefix_horizon = value_prefix_horizon
        self.observation_shape = shape
        self.num_actions = num_actions
        self.support_size = support_size
        self.reward_support_size = reward_support_size
        self.value_transform = value_transform
        self.stem = stem
        if len(shape) == 1:
            self.hidden_shape = (channels,)
        elif downsampled:
            self.hidden_shape = (channels, reduced_grid(stem, shape[1]),
                                 reduced_grid(stem, shape[2]))
        else:
            self.hidden_shape = (channels, *shape[1:])
        # The dynamics' action planes lie on the hidden grid (the board, or the reduced grid).
        self._board = tuple(self.hidden_shape[1:]) if len(shape) == 3 else None
        if self._board is None:
            action_channels = num_actions
        else:
            action_channels = action_planes(self.action_encoding, num_actions, self._board)
        self.representation = Representation(shape, channels, blocks, stem, stem_blocks)
        self.dynamics = Dynamics(self.hidden_shape, action_channels,
                                 blocks if dynamics_blocks is None else dynamics_blocks, hidden,
                                 2 * reward_support_size + 1, value_channels, value_prefix)
        self.prediction = Prediction(self.hidden_shape, num_actions, prediction_blocks, hidden,
                                     2 * support_size + 1, policy_channels, value_channels)
        # Only built when asked, so checkpoints of nets without it keep their state_dict keys.
        self.projection_heads = Projection(self.hidden_shape, projection) if projection else None
        self.end_head = (ScalarHead(self.hidden_shape, hidden, 1, value_channels) if end_head
                         else None)

    @property
    def transformed(self) -> bool:
        """Whether the supports are over h(x): the ``transform`` argument of
        ``networks.support``'s functions."""
        return self.value_transform == "h"

    @classmethod
    def from_spec(cls, spec: dict) -> "MuZeroNet":
        """As ``SpecMixin.from_spec``; a spec that says ``action_encoding="auto"`` was written
        before specs kept the concrete encoding, and gets the one ``auto`` chose then."""
        spec = dict(spec)
        if spec.get("action_encoding", "auto") == "auto":
            spec["action_encoding"] = resolve_action_encoding(
                "auto", tuple(spec["observation_shape"]), spec["num_actions"],
                downsampled=spec.get("stem", "plain") != "plain", columns=False)
        return super().from_spec(spec)

    def initial_inference(self, obs: torch.Tensor) -> InitialInference:
        """obs [B, *observation_shape] float32 -> h(obs) and f of it."""
        hidden_state = self.representation(obs)
        policy_logits, value_logits = self.prediction(hidden_state)
        value = support_to_scalar(value_logits, self.support_size, self.transformed)
        return InitialInference(hidden_state, policy_logits, value, value_logits)

    def recurrent_inference(self, hidden_state: torch.Tensor, actions: torch.Tensor,
                            lstm_state: tuple[torch.Tensor, torch.Tensor] | None = None
                            ) -> RecurrentInference:
        """hidden [B, *hidden_shape], actions [B] int in [0, A) -> g(hidden, action) and f of
        the next hidden state. ``lstm_state``: the value prefix's (h, c) before this step, None
        = reset (zeros); ignored by a net without a value prefix."""
        encoded = encode_actions(actions, self.action_encoding, self.num_actions, self._board,
                                 hidden_state.dtype)
        reward_logits, next_hidden, lstm_state = self.dynamics(hidden_state, encoded, lstm_state)
        policy_logits, value_logits = self.prediction(next_hidden)
        return RecurrentInference(
            next_hidden,
            support_to_scalar(reward_logits, self.reward_support_size, self.transformed),
            reward_logits, policy_logits,
            support_to_scalar(value_logits, self.support_size, self.transformed), value_logits,
            lstm_state, None if self.end_head is None else self.end_head(next_hidden)[:, 0])

    def project(self, hidden_state: torch.Tensor, *, predictor: bool = True) -> torch.Tensor:
        """hidden [B, *hidden_shape] -> [B, projection]: EfficientZero's projection of a hidden
        state, through the predictor head too when ``predictor`` (the online branch, applied to
        the dynamics' output); ``predictor=False`` is the target branch (the representation of
        the real next observation). See :func:`consistency_loss`.

        Raises:
            ValueError: the net was built with ``projection=0``.
        """
        if self.projection_heads is None:
            raise ValueError("this MuZeroNet has no projection head; build it with projection > 0")
        projected = self.projection_heads.projector(hidden_state)
        return self.projection_heads.predictor(projected) if predictor else projected
