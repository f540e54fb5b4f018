"""Building networks from configs and checkpoints, through the algorithm that owns them (the one
place that knows both networks and checkpoints)."""

from __future__ import annotations

from selfplay import algorithms


def build_network(game, config, *, seed: int):
    """A fresh network for ``game`` of the run's algorithm (``config.run.algorithm``), sized by
    ``config``; the initial weights depend only on ``seed``."""
    return algorithms.get(config.run.algorithm).build_network(game, config, seed=seed)


def network_spec(net) -> dict:
    """What a checkpoint keeps to rebuild ``net``: its kind (the algorithm's) and sizes."""
    for name in algorithms.ALGORITHMS:
        algorithm = algorithms.get(name)
        if isinstance(net, algorithm.NETWORK_CLASS):
            return {"kind": algorithm.NETWORK_KIND, "kwargs": net.spec()}
    raise TypeError(f"no algorithm owns a {type(net).__name__}")


def network_from_spec(spec: dict):
    algorithm = algorithms.for_network(spec)
    return algorithm.NETWORK_CLASS.from_spec(spec["kwargs"])


def torch_device(name: str):
    """The torch device called ``name`` ("cpu", "cuda", "cuda:N"); a one-line error where
    torch sees no such device."""
    import torch

    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: torch sees no CUDA device here (use cpu)")
    try:
        return torch.device(name)
    except RuntimeError:
        raise ValueError(f"device {name!r}: expected cpu, cuda or cuda:N") from None


def algorithm_of(checkpoint):
    """The ``selfplay.algorithms`` module a loaded checkpoint's network belongs to."""
    return algorithms.for_network(checkpoint.network_spec)


def network_from_checkpoint(checkpoint, device: str = "cpu"):
    """The trained network of a loaded ``selfplay.checkpoint.Checkpoint``, in eval mode, on
    ``device``."""
    net = network_from_spec(checkpoint.network_spec)
    try:
        net.load_state_dict(checkpoint.model_state)
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise ValueError(f"checkpoint {str(checkpoint.path)!r} does not fit its network spec: "
                         f"{first}") from None
    return net.eval().to(torch_device(device))
