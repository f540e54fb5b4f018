"""Building blocks shared by the AlphaZero and MuZero networks.

Two trunk families, picked by the rank of the input:

- rank 3 ``[C, H, W]`` (board planes): a conv-bn-relu stem and residual blocks of two 3x3 convs
  (AlphaGo Zero's tower); heads start with a 1x1 conv.
- rank 1 ``[F]`` (flat features): a linear-layernorm-relu stem and residual MLP blocks, the same
  block shape with layer norm in place of batch norm; heads are linear.

For image frames (Atari's 84x84 or 96x96) a :class:`DownsampleStem` first divides the resolution
by 16 (MuZero's Atari representation), so the towers and heads after it work on a 6x6 grid.

Also the plain-dict ``spec`` plumbing that lets a checkpoint rebuild a network from plain types.
"""

from __future__ import annotations

import copy
import inspect
from typing import Any, TypeVar

import torch
from torch import nn


def check_positive(**values: int) -> None:
    """Raises ValueError naming the first argument that is not a positive int."""
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")


def check_nonnegative(**values: int) -> None:
    """Raises ValueError naming the first argument that is not an int >= 0."""
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name} must be an int >= 0, got {value!r}")


def check_shape(observation_shape) -> tuple[int, ...]:
    """``observation_shape`` as a tuple of positive ints of rank 1 or 3, else ValueError."""
    try:
        shape = tuple(int(d) for d in observation_shape)
    except TypeError:
        raise ValueError(f"observation_shape must be a sequence of ints, got {observation_shape!r}")
    if len(shape) not in (1, 3) or min(shape) < 1:
        raise ValueError("observation_shape must be [C, H, W] (board planes) or [F] (flat "
                         f"features) with positive sizes, got {list(observation_shape)!r}")
    return shape


def spec_kwargs(cls: type, spec: dict[str, Any]) -> dict[str, Any]:
    """Checks a spec dict against ``cls.__init__``'s parameters; unknown or missing keys raise
    ValueError."""
    if not isinstance(spec, dict):
        raise ValueError(f"a {cls.__name__} spec must be a dict, got {type(spec).__name__}")
    params = inspect.signature(cls.__init__).parameters
    names = [n for n in params if n != "self"]
    unknown = sorted(set(spec) - set(names))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} spec keys {unknown}; expected some of {names}")
    missing = [n for n in names
               if params[n].default is inspect.Parameter.empty and n not in spec]
    if missing:
        raise ValueError(f"{cls.__name__} spec lacks required keys {missing}")
    return dict(spec)


SpecT = TypeVar("SpecT", bound="SpecMixin")


class SpecMixin:
    """``spec()`` / ``from_spec()`` for a module that keeps its constructor's arguments, as plain
    types (lists, ints, strs), in ``self._spec``."""

    _spec: dict[str, Any]

    def spec(self) -> dict[str, Any]:
        """The constructor's arguments as plain types: ``type(self)(**net.spec())`` rebuilds it."""
        return copy.deepcopy(self._spec)

    @classmethod
    def from_spec(cls: type[SpecT], spec: dict[str, Any]) -> SpecT:
        """A fresh (untrained) net built from ``spec()``'s dict; then ``load_state_dict``."""
        return cls(**spec_kwargs(cls, spec))


class ResidualBlock(nn.Module):
    """conv3x3-bn-relu-conv3x3-bn, plus the input, then relu."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        return torch.relu(x + self.bn2(self.conv2(y)))


class ResidualMLPBlock(nn.Module):
    """linear-ln-relu-linear-ln, plus the input, then relu (the conv block's flat twin)."""

    def __init__(self, width: int):
        super().__init__()
        self.fc1 = nn.Linear(width, width)
        self.ln1 = nn.LayerNorm(width)
        self.fc2 = nn.Linear(width, width)
        self.ln2 = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.ln1(self.fc1(x)))
        return torch.relu(x + self.ln2(self.fc2(y)))


class ConvTower(nn.Sequential):
    """[B, in_channels, H, W] -> [B, channels, H, W]: conv-bn-relu stem, ``blocks`` residual
    blocks. ``stride=2``: the stem halves the grid, [B, channels, ceil(H / 2), ceil(W / 2)]."""

    def __init__(self, in_channels: int, channels: int, blocks: int, stride: int = 1):
        super().__init__(
            nn.Conv2d(in_channels, channels, 3, stride=stride, padding=1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(),
            *(ResidualBlock(channels) for _ in range(blocks)),
        )


class MLPTower(nn.Sequential):
    """[B, in_features] -> [B, width]: linear-ln-relu stem, ``blocks`` residual MLP blocks."""

    def __init__(self, in_features: int, width: int, blocks: int):
        super().__init__(
            nn.Linear(in_features, width),
            nn.LayerNorm(width),
            nn.ReLU(),
            *(ResidualMLPBlock(width) for _ in range(blocks)),
        )


def downsampled_size(size: int) -> int:
    """The side of :class:`DownsampleStem`'s output for an input side ``size``: ``ceil(size / 16)``
    (four halvings, each ``ceil(n / 2)``: 84 -> 42 -> 21 -> 11 -> 6, 96 -> 6, 10 -> 1)."""
    for _ in range(4):
        size = (size + 1) // 2
    return size


class DownsampleStem(nn.Sequential):
    """[B, in_channels, H, W] -> [B, channels, ceil(H / 16), ceil(W / 16)]: MuZero's Atari stem.

    MuZero (appendix F): a stride-2 conv to half the width, residual blocks, a stride-2 conv to
    the full width, residual blocks, a stride-2 average pool, residual blocks, a stride-2 average
    pool (96x96 -> 6x6 with 2, 3, 3 blocks of 128 and 256 channels). Here one ``blocks`` count is
    used at each of the three stages, so ``blocks=1`` with 32-64 channels is a stem light enough
    for CPU actors (most of the cost sits in the first two stages, at 42x42 and 21x21 for 84x84
    frames).

    Args:
        in_channels: C of the frames (stacked frames, and action planes if the caller adds them).
        channels: output width; the first stage has ``max(1, channels // 2)``.
        blocks: residual blocks after each of the three downsampling steps (>= 0).
    """

    def __init__(self, in_channels: int, channels: int, blocks: int = 1):
        half = max(1, channels // 2)
        super().__init__(
            nn.Conv2d(in_channels, half, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(half),
            nn.ReLU(),
            *(ResidualBlock(half) for _ in range(blocks)),
            nn.Conv2d(half, channels, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(),
            *(ResidualBlock(channels) for _ in range(blocks)),
            # count_include_pad=False so that the border cells are means of real cells, not
            # pulled towards 0 by the padding.
            nn.AvgPool2d(3, stride=2, padding=1, count_include_pad=False),
            *(ResidualBlock(channels) for _ in range(blocks)),
            nn.AvgPool2d(3, stride=2, padding=1, count_include_pad=False),
        )


def make_tower(in_shape: tuple[int, ...], channels: int, blocks: int) -> nn.Module:
    """The trunk for inputs of ``in_shape`` ([C, H, W] conv, [F] MLP); its output is
    ``[channels, H, W]`` or ``[channels]``."""
    if len(in_shape) == 3:
        return ConvTower(in_shape[0], channels, blocks)
    return MLPTower(in_shape[0], channels, blocks)


class PolicyHead(nn.Module):
    """Trunk features -> [B, num_actions] logits.

    Conv: 1x1 conv to ``policy_channels``, bn, relu, linear (AlphaGo Zero). Flat: one linear.
    """

    def __init__(self, trunk_shape: tuple[int, ...], num_actions: int, policy_channels: int = 2):
        super().__init__()
        if len(trunk_shape) == 3:
            c, h, w = trunk_shape
            self.body = nn.Sequential(
                nn.Conv2d(c, policy_channels, 1, bias=False),
                nn.BatchNorm2d(policy_channels),
                nn.ReLU(),
                nn.Flatten(),
                nn.Linear(policy_channels * h * w, num_actions),
            )
        else:
            self.body = nn.Linear(trunk_shape[0], num_actions)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


class ScalarHead(nn.Module):
    """Trunk features -> [B, outputs]: a value, reward or categorical-support head.

    Conv: 1x1 conv to ``value_channels``, bn, relu, linear to ``hidden``, relu, linear (AlphaGo
    Zero's value head without its tanh). Flat: linear to ``hidden``, relu, linear.
    """

    def __init__(self, trunk_shape: tuple[int, ...], hidden: int, outputs: int,
                 value_channels: int = 1):
        super().__init__()
        if len(trunk_shape) == 3:
            c, h, w = trunk_shape
            reduce = [nn.Conv2d(c, value_channels, 1, bias=False), nn.BatchNorm2d(value_channels),
                      nn.ReLU(), nn.Flatten()]
            features = value_channels * h * w
        else:
            reduce = []
            features = trunk_shape[0]
        self.body = nn.Sequential(*reduce, nn.Linear(features, hidden), nn.ReLU(),
                                  nn.Linear(hidden, outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)
