"""Weights as they travel to actors in other processes (a queue, Ray's object store)."""

from __future__ import annotations


def cpu_weights(weights: dict) -> dict:
    """A detached CPU copy of the state dict ``weights``: what the learner changes in place (or
    keeps on its GPU) never reaches an actor half-updated."""
    return {k: v.detach().cpu().clone() for k, v in weights.items()}
