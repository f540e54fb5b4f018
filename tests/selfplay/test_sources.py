"""Self-play sources: in-process and in a second process, behind the same face."""

import importlib
import inspect
import time

import numpy as np
import pytest

import games
from selfplay.config import load_config
from selfplay.model_io import build_network, network_spec
from selfplay.sources import LocalSelfPlay, ProcessSelfPlay, SelfPlaySource

TINY = ["selfplay.num_parallel_games=4", "search.num_simulations=4"]


def test_local_source_plays_whole_games_and_takes_weights():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, TINY)
    net = build_network(game, config, seed=0)
    source = LocalSelfPlay(game, net, config, np.random.default_rng(0))
    finished = []
    while len(finished) < 4:
        finished += source.collect()
    assert all(len(t) >= 5 for t in finished)
    other = build_network(game, config, seed=1)
    source.publish(other.state_dict(), 1)
    for name, value in source.net.state_dict().items():
        assert (value == other.state_dict()[name]).all()


def test_process_source_waits_for_allowance_then_ships_games():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, TINY)
    net = build_network(game, config, seed=0)
    source = ProcessSelfPlay("tictactoe", {}, net, network_spec(net), config, seed=0)
    try:
        time.sleep(1.0)  # time enough to play games, were any allowed
        assert source.collect() == []  # nothing allowed yet
        source.allow(20)
        finished = []
        deadline = time.monotonic() + 60
        while sum(len(t) for t in finished) < 20 and time.monotonic() < deadline:
            finished += source.collect()
        assert sum(len(t) for t in finished) >= 20
        # the throttle holds: self-play stops within one move of its B games past the allowance
        time.sleep(0.5)
        finished += source.collect()
        overshoot = config.selfplay.num_parallel_games * game.max_game_length
        assert sum(len(t) for t in finished) < 20 + overshoot
        for t in finished:
            state = game.new_initial_state()
            for action in t.actions:
                state.apply_action(int(action))
            assert state.is_terminal()
        source.publish(net.state_dict(), 1)
    finally:
        source.close()
    assert not any(process.is_alive() for process in source.processes)


def test_two_process_source_shares_one_allowance_and_merges_what_they_report():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, TINY)
    net = build_network(game, config, seed=0)
    source = ProcessSelfPlay("tictactoe", {}, net, network_spec(net), config, seed=[0, 2, 0],
                             processes=2)
    try:
        source.allow(40)
        finished = []
        deadline = time.monotonic() + 60
        while sum(len(t) for t in finished) < 40 and time.monotonic() < deadline:
            finished += source.collect()
        time.sleep(0.5)
        finished += source.collect()
        shipped = sum(len(t) for t in finished)
        # one allowance over both: each child stops within one move of its games past it
        overshoot = 2 * config.selfplay.num_parallel_games * game.max_game_length
        assert 40 <= shipped < 40 + overshoot
        assert source.produced.value == shipped
        # Until both children have shipped games; the allowance is topped up, since one child
        # can take it all while the other is still starting (a slow CI machine's failure).
        deadline = time.monotonic() + 120
        while not all(source._metrics) and time.monotonic() < deadline:
            source.allow(source.produced.value + 40)
            finished += source.collect()
        assert all(source._metrics)
        metrics = source.metrics()
        assert metrics["cache/misses"] == sum(m["cache/misses"] for m in source._metrics)
        assert metrics["cache/hit_rate"] == metrics["cache/hits"] / (
            metrics["cache/hits"] + metrics["cache/misses"])
    finally:
        source.close()
    assert not any(process.is_alive() for process in source.processes)


def test_an_actor_takes_weights_only_when_they_are_refresh_steps_newer():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, [*TINY, "selfplay.weights_refresh_steps=3"])
    net = build_network(game, config, seed=0)
    source = LocalSelfPlay(game, net, config, np.random.default_rng(0))
    newer = build_network(game, config, seed=1).state_dict()

    def holds(weights):
        return all((v == weights[k]).all() for k, v in source.net.state_dict().items())

    source.publish(newer, 2)
    assert not holds(newer) and source.version == 0
    source.publish(newer, 3)
    assert holds(newer) and source.version == 3
    source.collect()  # one move of every game: the actor's evaluation cache reports its lookups
    metrics = source.metrics()
    assert metrics["cache/misses"] > 0
    assert metrics["cache/hit_rate"] == metrics["cache/hits"] / (
        metrics["cache/hits"] + metrics["cache/misses"])


def test_missing_package_tells_a_missing_extra_from_a_broken_import():
    from selfplay.errors import missing_package

    assert missing_package(ImportError("x", name="ray"), "ray")
    assert missing_package(ImportError("x", name="ray.util.queue"), "ray")
    assert not missing_package(ImportError("x", name="rayon"), "ray")
    assert not missing_package(ImportError("x", name="selfplay.sources.ray"), "ray")
    assert not missing_package(ImportError("cannot import name"), "ray")  # name is None


def _protocol_members() -> dict[str, object]:
    return {name: value for name, value in vars(SelfPlaySource).items()
            if not name.startswith("_") and (callable(value) or isinstance(value, property))}


@pytest.mark.parametrize("module, name", [("selfplay.sources.local", "LocalSelfPlay"),
                                          ("selfplay.sources.process", "ProcessSelfPlay"),
                                          ("selfplay.sources.ray", "RaySelfPlay")])
def test_every_backend_has_the_source_protocol_s_members_and_signatures(module, name):
    if module.endswith(".ray"):
        pytest.importorskip("ray", reason="Ray is not installed (pip install 'zeroplay[ray]')")
    backend = getattr(importlib.import_module(module), name)
    members = _protocol_members()
    assert set(members) == {"resign_stats", "collect", "publish", "allow", "metrics", "close"}
    for member, declared in members.items():
        implemented = getattr(backend, member, None)
        assert implemented is not None, f"{name} has no {member}"
        if isinstance(declared, property):
            assert isinstance(implemented, property), f"{name}.{member} is not a property"
            continue
        expected = [(p.name, p.kind) for p in inspect.signature(declared).parameters.values()]
        actual = [(p.name, p.kind) for p in inspect.signature(implemented).parameters.values()]
        assert actual == expected, f"{name}.{member}{inspect.signature(implemented)}"


def test_a_local_source_is_a_self_play_source_at_run_time():
    game = games.make("tictactoe")
    config = load_config("tictactoe", None, TINY)
    source = LocalSelfPlay(game, build_network(game, config, seed=0), config,
                           np.random.default_rng(0))
    assert isinstance(source, SelfPlaySource)
    assert not isinstance(object(), SelfPlaySource)
