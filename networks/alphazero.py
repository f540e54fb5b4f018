"""The AlphaZero network: observation -> (policy logits, value).

The constructor's keyword arguments are the whole configuration; ``spec()`` returns them as a
dict of plain types, so a checkpoint rebuilds the net with ``AlphaZeroNet.from_spec(spec)``
followed by ``load_state_dict``.
"""

from __future__ import annotations

import torch
from torch import nn

from .trunks import (PolicyHead, ScalarHead, SpecMixin, check_nonnegative, check_positive,
                     check_shape, make_tower)

VALUE_HEADS = ("tanh", "scalar")
"""``tanh``: value in [-1, 1] (two-player zero-sum games); ``scalar``: unbounded (single-agent)."""


class AlphaZeroNet(SpecMixin, nn.Module):
    """Residual conv tower for board planes ``[C, H, W]``, residual MLP for flat ``[F]`` inputs.

    Args:
        observation_shape: ``[C, H, W]`` or ``[F]``, the game's observation shape.
        num_actions: A, the number of distinct actions (policy logits per row).
        blocks: residual blocks in the trunk (after the stem).
        channels: trunk width: conv channels, or units of the MLP.
        hidden: units of the value head's hidden layer.
        value_head: ``"tanh"`` (value in [-1, 1]) or ``"scalar"`` (unbounded value).
        policy_channels: 1x1-conv channels of the conv policy head (2 in AlphaGo Zero).
        value_channels: 1x1-conv channels of the conv value head (1 in AlphaGo Zero).
        reply_head: an auxiliary head predicting the opponent's reply, the move played after
            this position (KataGo's, Wu 2019): trained beside the policy for the features it
            teaches the trunk, never read by the search (``forward`` does not compute it).
    """

    def __init__(self, observation_shape, num_actions: int, *, blocks: int = 5,
                 channels: int = 64, hidden: int = 64, value_head: str = "tanh",
                 policy_channels: int = 2, value_channels: int = 1, reply_head: bool = False):
        super().__init__()
        shape = check_shape(observation_shape)
        check_positive(num_actions=num_actions, channels=channels, hidden=hidden,
                       policy_channels=policy_channels, value_channels=value_channels)
        check_nonnegative(blocks=blocks)
        if value_head not in VALUE_HEADS:
            raise ValueError(f"value_head must be one of {VALUE_HEADS}, got {value_head!r}")
        self.observation_shape = shape
        self.num_actions = num_actions
        self.value_head = value_head
        self._spec = dict(observation_shape=list(shape), num_actions=num_actions, blocks=blocks,
                          channels=channels, hidden=hidden, value_head=value_head,
                          policy_channels=policy_channels, value_channels=value_channels)
        if reply_head:  # only then in the spec: older checkpoints' specs stay as they were
            self._spec["reply_head"] = True
        trunk_shape = (channels, *shape[1:])
        self.trunk = make_tower(shape, channels, blocks)
        self.policy = PolicyHead(trunk_shape, num_actions, policy_channels)
        self.value = ScalarHead(trunk_shape, hidden, 1, value_channels)
        self.reply = PolicyHead(trunk_shape, num_actions, policy_channels) if reply_head else None

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs [B, *observation_shape] float32 -> (policy_logits [B, A], value [B]).

        The value is from the point of view of the player to move (whose view ``obs`` is).
        """
        policy, value, _ = self.heads(obs, reply=False)
        return policy, value

    def heads(self, obs: torch.Tensor, *, reply: bool = True
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(policy_logits [B, A], value [B], reply_logits [B, A] or None without the head)."""
        features = self.trunk(obs)
        value = self.value(features).squeeze(-1)
        if self.value_head == "tanh":
            value = torch.tanh(value)
        reply_logits = self.reply(features) if reply and self.reply is not None else None
        return self.policy(features), value, reply_logits


def build_alphazero_net(observation_shape, num_actions: int, **kwargs) -> AlphaZeroNet:
    """``AlphaZeroNet(observation_shape, num_actions, **kwargs)``; see its docstring for kwargs."""
    return AlphaZeroNet(observation_shape, num_actions, **kwargs)
