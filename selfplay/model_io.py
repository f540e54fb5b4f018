"""Building networks from configs and checkpoints (the one place that knows both)."""

from __future__ import annotations

import torch

from networks import AlphaZeroNet

NETWORK_KINDS = {"alphazero": AlphaZeroNet}


def build_network(game, network_config, *, seed: int) -> AlphaZeroNet:
    """A fresh AlphaZero net for ``game`` sized by ``network_config``; the initial weights
    depend only on ``seed`` (torch's global generator is restored afterwards)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return AlphaZeroNet(
            game.observation_shape, game.num_actions, blocks=network_config.blocks,
            channels=network_config.channels, hidden=network_config.hidden,
            value_head="tanh" if game.num_players == 2 else "scalar")


def network_spec(net) -> dict:
    return {"kind": "alphazero", "kwargs": net.spec()}


def network_from_spec(spec: dict):
    kind = spec.get("kind")
    if kind not in NETWORK_KINDS:
        raise ValueError(f"unknown network kind {kind!r} in checkpoint; expected one of "
                         f"{sorted(NETWORK_KINDS)}")
    return NETWORK_KINDS[kind].from_spec(spec["kwargs"])


def network_from_checkpoint(checkpoint):
    """The trained network of a loaded ``selfplay.checkpoint.Checkpoint``, in eval mode."""
    net = network_from_spec(checkpoint.network_spec)
    try:
        net.load_state_dict(checkpoint.model_state)
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise ValueError(f"checkpoint {str(checkpoint.path)!r} does not fit its network spec: "
                         f"{first}") from None
    return net.eval()
