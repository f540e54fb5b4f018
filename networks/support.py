"""Categorical value and reward supports (MuZero, appendix F "Network Architecture").

A scalar ``x`` is squashed by the invertible transform ``h(x) = sign(x)(sqrt(|x| + 1) - 1) + eps x``
and spread over the ``2 S + 1`` integers ``-S .. S`` as a two-hot distribution (the two integers
around ``h(x)``, weighted so that their mean is ``h(x)``). Back: the mean of a softmax over the
support, then ``h^-1``. Both directions are written without the ``sqrt(1 + z) - 1`` cancellation,
so float32 round trips are exact to float32 resolution.

``transform=False`` spreads ``x`` itself over the integers (no h): for values and rewards that
already lie on a few integers, as a board game's -1 / 0 / 1, the support is then the outcome's
classes (with S = 1: loss, draw, win) and the softmax's mean is the expected outcome, where the
mean through h^-1 of E[h(z)] is not E[z] (docs/muzero.md#value-support).
"""

from __future__ import annotations

import torch

TRANSFORM_EPS = 0.001
"""``eps`` of the transform in MuZero (and in Pohlen et al. 2018, where it comes from)."""


def value_transform(x: torch.Tensor, eps: float = TRANSFORM_EPS) -> torch.Tensor:
    """``h(x) = sign(x)(sqrt(|x| + 1) - 1) + eps x``, elementwise."""
    a = x.abs()
    # sqrt(a + 1) - 1 == a / (sqrt(a + 1) + 1), without cancellation near 0
    return torch.sign(x) * (a / (torch.sqrt(a + 1) + 1)) + eps * x


def inverse_value_transform(y: torch.Tensor, eps: float = TRANSFORM_EPS) -> torch.Tensor:
    """The exact inverse of :func:`value_transform`:
    ``sign(y)(((sqrt(1 + 4 eps (|y| + 1 + eps)) - 1) / (2 eps))^2 - 1)``, elementwise."""
    a = y.abs()
    z = 4 * eps * (a + 1 + eps)
    # (sqrt(1 + z) - 1) / (2 eps) == 2 (a + 1 + eps) / (sqrt(1 + z) + 1)
    r = 2 * (a + 1 + eps) / (torch.sqrt(1 + z) + 1)
    # r^2 - 1 == (r - 1)(r + 1); r - 1 is exact to the resolution of r
    return torch.sign(y) * ((r - 1) * (r + 1))


def scalar_to_support(x: torch.Tensor, support_size: int, transform: bool = True
                      ) -> torch.Tensor:
    """Two-hot targets: x [...] -> probabilities [..., 2 * support_size + 1] over ``-S .. S``.

    ``h(x)`` (``x`` itself when not ``transform``) is clipped to ``[-S, S]``; within that range
    ``support_to_scalar`` of the log of the result gives back ``x``. Rows sum to 1.
    """
    size = _check_support_size(support_size)
    if not x.is_floating_point():
        x = x.float()
    y = (value_transform(x) if transform else x).clamp(-support_size, support_size)
    low = y.floor()
    upper_weight = y - low
    index = (low + support_size).long()
    probs = torch.zeros(*x.shape, size, dtype=y.dtype, device=y.device)
    probs.scatter_add_(-1, index.unsqueeze(-1), (1 - upper_weight).unsqueeze(-1))
    # at y == S the upper neighbour is off the support; its weight is 0 there
    probs.scatter_add_(-1, (index + 1).clamp(max=size - 1).unsqueeze(-1),
                       upper_weight.unsqueeze(-1))
    return probs


def support_to_scalar(logits: torch.Tensor, support_size: int, transform: bool = True
                      ) -> torch.Tensor:
    """logits [..., 2 * support_size + 1] over ``-S .. S`` -> scalars [...]: the support's mean
    under softmax(logits), mapped back by ``h^-1`` (kept as it is when not ``transform``).
    Half-precision logits are computed in float32.
    """
    size = _check_support_size(support_size)
    if logits.shape[-1] != size:
        raise ValueError(f"support_size {support_size} wants {size} logits in the last dimension, "
                         f"got shape {list(logits.shape)}")
    if logits.dtype not in (torch.float32, torch.float64):
        logits = logits.float()
    support = torch.arange(-support_size, support_size + 1, dtype=logits.dtype,
                           device=logits.device)
    mean = (torch.softmax(logits, dim=-1) * support).sum(-1)
    return inverse_value_transform(mean) if transform else mean


def _check_support_size(support_size: int) -> int:
    if isinstance(support_size, bool) or not isinstance(support_size, int) or support_size < 1:
        raise ValueError(f"support_size must be a positive int, got {support_size!r}")
    return 2 * support_size + 1
