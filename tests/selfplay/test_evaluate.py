"""Pons-style mistake rates: reading labelled files, the mistake rule, the rate of a chooser,
and the Pons sets that ship with the package (named by ``BENCHMARKS``).

The sample is the first 20 positions of the package's own pons_L3_R1_end_easy.jsonl."""

from pathlib import Path

import numpy as np
import pytest

import games
from games import play_actions
from selfplay.commands.evaluate import (BENCHMARKS, PONS_DIR, PONS_SETS, LabelledPosition,
                                        benchmark_files, mistake_rate, read_benchmark)

SAMPLE = PONS_DIR / "pons_L3_R1_end_easy.jsonl"
SAMPLE_SIZE = 20  # positions of SAMPLE the tests read


def _sign(score):
    return (score > 0) - (score < 0)


def test_read_benchmark_on_the_sample():
    positions = read_benchmark(SAMPLE, limit=SAMPLE_SIZE)
    assert len(positions) == 20
    first = positions[0]  # {"moves": "2252576253462244111563365343671351441", ...}
    assert first.move_scores == [None, None, None, None, None, -1, -2]
    assert first.actions[:4] == [1, 1, 4, 1]  # Pons' 1-indexed columns become actions c - 1
    game = games.make("connect4")
    for position in positions:
        assert all(0 <= a < 7 for a in position.actions)
        state = play_actions(game, position.actions)
        assert not state.is_terminal()
        legal = state.legal_actions_mask()
        # null exactly where the column is full
        assert [s is not None for s in position.move_scores] == legal.tolist()


def test_blank_lines_are_skipped(tmp_path):
    path = tmp_path / "gaps.jsonl"
    lines = SAMPLE.read_text().splitlines()[:2]
    path.write_text(f"\n{lines[0]}\n\n{lines[1]}\n")
    assert len(read_benchmark(path)) == 2


@pytest.mark.parametrize("bad", [
    "not json",
    '{"moves": "44"}',  # no move_scores
    '{"move_scores": [0, 0, 0, 0, 0, 0, 0]}',  # no moves
    '{"moves": "44", "move_scores": [0, 0, 0]}',  # not 7 scores
    '{"moves": "44", "move_scores": [0, 0, 0, "x", 0, 0, 0]}',
    '{"moves": "4a", "move_scores": [0, 0, 0, 0, 0, 0, 0]}',  # not a column
])
def test_malformed_line_names_file_and_line(tmp_path, bad):
    path = tmp_path / "broken.jsonl"
    good = SAMPLE.read_text().splitlines()[0]
    path.write_text(f"{good}\n{good}\n{bad}\n{good}\n")
    with pytest.raises(ValueError) as error:
        read_benchmark(path)
    message = str(error.value)
    assert "broken.jsonl" in message and "line 3" in message
    assert "\n" not in message


def test_missing_file_is_a_one_line_error(tmp_path):
    with pytest.raises(ValueError, match="cannot read benchmark file .*nope.jsonl"):
        read_benchmark(tmp_path / "nope.jsonl")


def test_mistake_is_a_worse_outcome_sign():
    mixed = LabelledPosition(actions=[], move_scores=[3, 0, -2, None, 1, -5, 0])
    assert [bool(mixed.mistake(a)) for a in range(7)] == [
        False,  # a win
        True,  # a draw where a win exists
        True,  # a loss
        True,  # a full column is never right
        False,  # a slower win is still a win: only the sign counts
        True,
        True,
    ]
    draw_or_loss = LabelledPosition(actions=[], move_scores=[None, 0, -1, 0, -8, None, None])
    assert [bool(draw_or_loss.mistake(a)) for a in (1, 2, 3, 4)] == [False, True, False, True]
    # every move loses: none is a mistake, however soon it loses
    lost = LabelledPosition(actions=[], move_scores=[-1, -3, -20, None, -2, -2, -1])
    assert not any(bool(lost.mistake(a)) for a in (0, 1, 2, 4, 5, 6))
    assert bool(lost.mistake(3))


def _labels_by_board(game, positions):
    """{board key: move_scores}, so that a chooser handed states can look its labels up."""
    table = {}
    for position in positions:
        state = play_actions(game, position.actions)
        table[_key(state)] = position.move_scores
    return table


def _key(state):
    return state.observation(state.current_player()).tobytes()


def _chooser(table, pick):
    def choose(states):
        actions = []
        for state in states:
            scores = table[_key(state)]
            legal = [a for a, s in enumerate(scores) if s is not None]
            actions.append(pick(legal, [_sign(scores[a]) for a in legal]))
        return np.asarray(actions, np.int64)
    return choose


def test_mistake_rate_of_perfect_and_worst_choosers():
    game = games.make("connect4")
    positions = read_benchmark(SAMPLE, limit=SAMPLE_SIZE)
    table = _labels_by_board(game, positions)
    assert len(table) == len(positions)  # distinct boards: the lookup is unambiguous

    perfect = _chooser(table, lambda legal, signs: legal[int(np.argmax(signs))])
    mistakes, total = mistake_rate(game, positions, perfect)
    assert (mistakes, total) == (0, 20)

    worst = _chooser(table, lambda legal, signs: legal[int(np.argmin(signs))])
    mistakes, total = mistake_rate(game, positions, worst)
    mixed = sum(len({_sign(s) for s in p.move_scores if s is not None}) > 1 for p in positions)
    assert mixed > 0
    assert mistakes == mixed  # the worst move is a mistake exactly where the signs differ
    assert total == 20


def test_mistake_rate_counts_are_plain_ints():
    """The counts go into `zeroplay eval --json`; numpy integers do not serialise."""
    game = games.make("connect4")
    positions = read_benchmark(SAMPLE, limit=SAMPLE_SIZE)
    first_legal = lambda states: np.asarray([int(np.flatnonzero(s.legal_actions_mask())[0])
                                             for s in states])
    mistakes, total = mistake_rate(game, positions, first_legal)
    assert type(mistakes) is int and type(total) is int


def test_pons_names_the_six_shipped_sets_of_1000_positions():
    files = benchmark_files(["pons"])
    assert [file.label for file in files] == list(PONS_SETS)
    assert len(set(PONS_SETS)) == 6
    for file in files:
        assert Path(file.path).parent == PONS_DIR
        assert len(read_benchmark(file.path)) == 1000
    readme = (PONS_DIR / "README.md").read_text()
    assert "Pascal Pons" in readme and all(f"{name}.jsonl" in readme for name in PONS_SETS)


def test_each_shipped_set_is_a_benchmark_name_of_its_own():
    (file,) = benchmark_files(["pons_L1_R3_begin_hard"])
    assert file.label == "pons_L1_R3_begin_hard" and file.path == str(BENCHMARKS["pons"][-1])


def test_a_path_stays_the_path_as_given(tmp_path):
    given = ["./mine.jsonl", str(tmp_path / "a.jsonl"), "runs//labelled"]
    assert [(f.label, f.path) for f in benchmark_files(given)] == [(g, g) for g in given]


def test_an_unknown_name_is_a_one_line_error_naming_the_known_ones():
    with pytest.raises(ValueError) as error:
        benchmark_files(["pons", "ponz"])
    message = str(error.value)
    assert message.startswith("unknown benchmark 'ponz'; expected a file of labelled positions "
                              "or one of: pons, pons_L3_R1_end_easy, ")
    assert "\n" not in message


def test_limit_reads_the_first_positions():
    first = read_benchmark(SAMPLE, limit=3)
    assert first == read_benchmark(SAMPLE, limit=SAMPLE_SIZE)[:3]


def test_perfect_play_of_minimax_is_perfect_and_of_a_random_player_is_not():
    from engine import RandomPlayer
    from games.minimax import MinimaxPlayer
    from selfplay.commands.evaluate import perfect_play

    game = games.make("tictactoe")
    perfect = perfect_play(game, MinimaxPlayer(), np.random.default_rng(0), games=20)
    assert (perfect.positions, perfect.non_optimal, perfect.losses, perfect.draws) == (
        4520, 0, 0, 20)
    assert perfect.optimal_share == 1.0
    chance = perfect_play(game, RandomPlayer(), np.random.default_rng(0), games=20)
    assert chance.non_optimal > 500 and chance.losses > 5
    assert chance.as_dict()["optimal_share"] == pytest.approx(1 - chance.non_optimal / 4520)
