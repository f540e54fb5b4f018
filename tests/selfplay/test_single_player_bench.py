"""bench/single_player.py's stability measure: of the checkpoints after the first that reaches
the bar, the share that stay there."""

import pytest

from tests.conftest import bench_script


@pytest.fixture(scope="module")
def bench():
    return bench_script("single_player")


def test_stability_counts_the_checkpoints_after_the_first_at_the_bar(bench):
    scores = [(500, 120.0), (1000, 480.0), (1500, 500.0), (2000, 230.0), (2500, 475.0),
              (3000, 500.0)]
    assert bench.stability(scores, 475) == {"bar": 475, "first_step_at_bar": 1000,
                                            "checkpoints_after": 4, "share_at_bar_after": 0.75}
    assert bench.stability(scores[:1], 475)["first_step_at_bar"] is None
    last_only = bench.stability([(500, 100.0), (1000, 490.0)], 475)
    assert last_only["checkpoints_after"] == 0 and last_only["share_at_bar_after"] is None
