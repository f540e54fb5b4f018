"""One seam per algorithm: everything that differs between AlphaZero and MuZero.

Each algorithm module gives the same few things, and nothing outside this package names an
algorithm:

- ``check_game(game)``: a one-line ValueError for a game it cannot train on;
- ``build_network(game, config, *, seed)``, ``NETWORK_KIND`` and ``NETWORK_CLASS``: its network;
- ``search_roots(game, net, batch_size, node_capacity, search_config, rng)``: the search model
  for a batch of games (known rules, or the learned model) with ``set_roots(states)``;
- ``make_batch(buffer, sample, rng, *, game, config)``: how sampled positions become targets;
- ``loss(net, batch, learner)``: its loss, with metrics and the per-sample value errors that
  become replay priorities;
- ``player(game, net, num_simulations, name, **search_kwargs)``: an ``engine.Player`` that
  searches with the network (arena, play, eval); ``player_search_knobs`` picks its search.
"""

from __future__ import annotations

import importlib
from types import ModuleType

ALGORITHMS = ("alphazero", "muzero")


def get(name: str) -> ModuleType:
    """The module of algorithm ``name``; ValueError naming the known ones otherwise."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; expected one of {', '.join(ALGORITHMS)}")
    return importlib.import_module(f"selfplay.algorithms.{name}")


def for_network(spec: dict) -> ModuleType:
    """The algorithm whose network a checkpoint's network spec describes."""
    kind = spec.get("kind") if isinstance(spec, dict) else None
    for name in ALGORITHMS:
        if get(name).NETWORK_KIND == kind:
            return get(name)
    raise ValueError(f"unknown network kind {kind!r} in checkpoint; expected one of "
                     f"{', '.join(get(n).NETWORK_KIND for n in ALGORITHMS)}")


def run_search(model, *, gumbel: bool, num_simulations: int, rng, puct_knobs: dict,
               gumbel_knobs: dict, **shared_knobs):
    """The search a config's ``search.gumbel`` flag picks, for callers that carry both rules'
    knobs: ``engine.gumbel_search(model, **gumbel_knobs, **shared_knobs)`` where ``gumbel`` is
    true, else ``engine.puct_search(model, **puct_knobs, **shared_knobs)``."""
    import engine  # here, not at the top: the seam's registry stays import-light

    if gumbel:
        return engine.gumbel_search(model, num_simulations=num_simulations, rng=rng,
                                    **gumbel_knobs, **shared_knobs)
    return engine.puct_search(model, num_simulations=num_simulations, rng=rng, **puct_knobs,
                              **shared_knobs)


def gumbel_knobs(game, search_config, *, self_play: bool) -> dict:
    """``engine.gumbel_search``'s knobs from a config's search section. Self-play's root draws
    take ``search.gumbel_scale`` (how varied the games it plays are); a search for targets alone
    (``self_play`` False: reanalysis) keeps the engine's own scale, as the move it picks is not
    played."""
    knobs = dict(max_considered_actions=search_config.max_considered_actions,
                 q_bounds=gumbel_q_bounds(game, search_config),
                 c_scale=search_config.gumbel_c_scale,
                 batch_rounds=search_config.gumbel_batch_rounds)
    if search_config.gumbel_target_q_bounds != "same":
        knobs["target_q_bounds"] = gumbel_q_bounds(game, search_config, target=True)
    if self_play:
        knobs["gumbel_scale"] = search_config.gumbel_scale
    return knobs


PLAYER_SEARCHES = ("puct", "gumbel")


def player_search_knobs(game, search_config, search: str) -> dict:
    """How a checkpoint's player searches, as ``player``'s keyword knobs: ``"puct"`` the players'
    defaults (the most visited move, no root noise); ``"gumbel"`` Gumbel MuZero's search with
    the checkpoint config's considered actions, Q bounds, c_scale and rounds, and no root draws
    (the move is the considered action with the best logits + sigma(completed Q)): the search
    the net's policy targets came from. search_config: the checkpoint's config's search
    section."""
    if search not in PLAYER_SEARCHES:
        raise ValueError(f"unknown search {search!r} for a player; expected one of "
                         f"{', '.join(PLAYER_SEARCHES)}")
    if search == "puct":
        return {}
    return dict(gumbel=True, gumbel_scale=0.0,
                **gumbel_knobs(game, search_config, self_play=False))


def gumbel_q_bounds(game, search_config, *, target: bool = False
                    ) -> tuple[float, float] | str | None:
    """The fixed bounds for Gumbel's Q rescaling, None (per node) or "tree" (per node, widened
    to the tree's range), from ``search.gumbel_q_bounds`` (``target``: from
    ``search.gumbel_target_q_bounds``, the policy target's, which says "same" for the search's);
    fixed bounds need a two-player game's values in [-1, 1]."""
    key = "gumbel_target_q_bounds" if target else "gumbel_q_bounds"
    mode = getattr(search_config, key)
    if mode == "same":
        return gumbel_q_bounds(game, search_config)
    if mode == "per_node":
        return None
    if mode == "tree":
        return "tree"
    if game.num_players != 2:
        raise ValueError(f"search.{key} = fixed needs values bounded in [-1, 1] "
                         f"(two-player games); {game.name} has {game.num_players} player, "
                         f"with unbounded returns: use per_node")
    return (-1.0, 1.0)
