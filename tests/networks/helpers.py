"""Shared builders for the network tests."""

import torch


def make_net(cls, kwargs, seed=0, **overrides):
    """``cls(**kwargs, **overrides)`` with weights drawn under ``seed``, in eval mode."""
    torch.manual_seed(seed)
    return cls(**{**kwargs, **overrides}).eval()


def observations(kwargs, batch, seed=1):
    """A reproducible random batch of observations of ``kwargs["observation_shape"]``."""
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(batch, *kwargs["observation_shape"], generator=gen)
