"""Turning command-line choices into engine evaluators (rollouts, checkpoints, mixes)."""

from __future__ import annotations

from engine import MixedEvaluator, RolloutEvaluator, SearchPlayer


def make_evaluator(game, *, checkpoint: str | None = None, mix: float | None = None,
                   device: str = "cpu"):
    """Random rollouts by default; an AlphaZero checkpoint's network on ``device`` (optionally
    mixed with rollouts)."""
    rollouts = RolloutEvaluator(game.num_actions)
    if checkpoint is None:
        if mix is not None:
            raise ValueError("--mix needs --checkpoint (rollouts alone are already lambda = 1)")
        return rollouts
    network = load_network_evaluator(checkpoint, game, device=device)
    if mix is None or mix == 0.0:
        return network
    return MixedEvaluator(network, rollouts, mix)


def make_searcher(game, num_simulations: int, *, checkpoint: str | None = None,
                  mix: float | None = None, device: str = "cpu", **search_kwargs):
    """What ``analyze`` searches with: pure MCTS, an AlphaZero checkpoint with the rules (and
    ``mix``), or a MuZero checkpoint inside its learned model; each has ``search(states, rng)``."""
    if checkpoint is not None and not mix:
        return load_player(checkpoint, game, num_simulations, name=checkpoint, device=device,
                           **search_kwargs)
    return SearchPlayer(game, make_evaluator(game, checkpoint=checkpoint, mix=mix, device=device),
                        num_simulations, name=checkpoint or "mcts", **search_kwargs)


def load_network_evaluator(path: str, game, *, device: str = "cpu"):
    """The network of an AlphaZero checkpoint as a known-rules leaf evaluator; refuses another
    game's checkpoint, and a learned model's (which searches its own model, not the rules)."""
    from selfplay.checkpoint import load_checkpoint
    from selfplay.model_io import algorithm_of, network_from_checkpoint

    checkpoint = load_checkpoint(path, expected_game=game.name)
    algorithm = algorithm_of(checkpoint)
    if not hasattr(algorithm, "evaluator"):
        raise ValueError(f"checkpoint {path!r} holds a {algorithm.NETWORK_KIND} network, which "
                         f"searches its learned model; rollout mixing (--mix) needs an "
                         f"alphazero checkpoint")
    return algorithm.evaluator(network_from_checkpoint(checkpoint, device))


def load_player(path: str, game, num_simulations: int, *, name: str | None = None,
                device: str = "cpu", backend: str = "auto", search: str = "puct",
                **search_kwargs):
    """An ``engine.Player`` searching with a checkpoint's network on ``device``, whichever
    algorithm made it (known rules for AlphaZero, the learned model for MuZero); refuses
    another game's. ``search``: "puct" (the most visited move) or "gumbel" (Gumbel MuZero's
    search with the checkpoint's own Gumbel knobs, no draws; see
    ``selfplay.algorithms.player_search_knobs``); a Gumbel player batches its leaves by rounds,
    so PUCT's ``leaves_per_step`` is dropped."""
    from selfplay.algorithms import player_search_knobs
    from selfplay.checkpoint import load_checkpoint
    from selfplay.config import config_from_dict
    from selfplay.model_io import algorithm_of, network_from_checkpoint

    checkpoint = load_checkpoint(path, expected_game=game.name)
    if search != "puct":
        knobs = player_search_knobs(game, config_from_dict(checkpoint.config).search, search)
        search_kwargs = {**knobs, **{k: v for k, v in search_kwargs.items()
                                     if k != "leaves_per_step"}}
    return algorithm_of(checkpoint).player(game, network_from_checkpoint(checkpoint, device),
                                           num_simulations, name=name or path, backend=backend,
                                           **search_kwargs)
