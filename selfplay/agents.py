"""Turning command-line choices into engine evaluators and bots (rollouts, checkpoints, mixes)."""

from __future__ import annotations

from engine import MixedEvaluator, RolloutEvaluator


def make_evaluator(game, *, checkpoint: str | None = None, mix: float | None = None):
    """Random rollouts by default; a checkpoint's network (optionally mixed with rollouts)."""
    rollouts = RolloutEvaluator(game.num_actions)
    if checkpoint is None:
        if mix is not None:
            raise ValueError("--mix needs --checkpoint (rollouts alone are already lambda = 1)")
        return rollouts
    network = load_network_evaluator(checkpoint, game)
    if mix is None or mix == 0.0:
        return network
    return MixedEvaluator(network, rollouts, mix)


def load_network_evaluator(path: str, game):
    """The network of a checkpoint as an engine evaluator; refuses another game's checkpoint."""
    from networks import NetworkEvaluator
    from selfplay.checkpoint import load_checkpoint
    from selfplay.model_io import network_from_checkpoint

    checkpoint = load_checkpoint(path, expected_game=game.name)
    return NetworkEvaluator(network_from_checkpoint(checkpoint))
