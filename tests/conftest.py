"""Shared test set-up: the tiny training overrides that many tests start from.

They are plain lists of ``section.key=value`` overrides (``load_config(game, None, [...])``),
importable as ``from tests.conftest import TINY_NET, TINY_TRAIN``, since tests build them into
module-level lists and parametrizations where a fixture cannot reach."""

TINY_NET = ["network.blocks=1", "network.channels=8", "network.hidden=16"]
"""A net small enough that a training step takes no noticeable time."""

TINY_TRAIN = ["selfplay.num_parallel_games=8", "search.num_simulations=4", "run.arena_games=0",
              "learner.min_buffer_positions=30", "learner.batch_size=16", *TINY_NET]
"""A training run that starts learning after a few games and plays no arena."""


def bench_script(name: str):
    """``bench/<name>.py`` loaded as a module (bench/ is scripts, not a package), for the tests
    of its pure parts."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
