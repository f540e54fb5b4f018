"""No silent stall: a resigned game always leaves positions, and a run whose self-play gives
none stops with the reason (the StallWatch, driven here by a fake clock of self-play seconds)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from selfplay.checkpoint import latest_checkpoint
from selfplay.training.stall import STALL_ROUNDS, STALL_SECONDS, SelfPlayStalled, StallWatch

_SCRIPT = Path(sys.executable).with_name("zeroplay")
ZEROPLAY = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "selfplay.cli"]
ISSUE_COMMAND = ["train", "tictactoe", "--set", "selfplay.resign_threshold=0.5",
                 "--set", "selfplay.resign_check_fraction=0", "--steps", "5"]


class _Game:
    """What the watch reads of a finished game: its length (positions) and how it ended."""

    def __init__(self, positions: int, end: str = "terminated"):
        self.positions, self.end = positions, end

    def __len__(self) -> int:
        return self.positions


class _Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _watch():
    clock = _Clock()
    return StallWatch(clock), clock


# --- the watch ---------------------------------------------------------------------------------

def test_rounds_of_games_that_all_resigned_before_a_position_stop_the_run():
    watch, clock = _watch()
    for _ in range(STALL_ROUNDS - 1):
        clock.now += 0.01
        watch.observe([_Game(0, "resigned")] * 4)
    with pytest.raises(SelfPlayStalled, match="all resigned before recording a position") as info:
        watch.observe([_Game(0, "resigned")] * 4)
    message = str(info.value)
    assert "\n" not in message and f"last {4 * STALL_ROUNDS} games" in message


def test_empty_games_stop_the_run_after_the_seconds_too_when_rounds_are_few():
    watch, clock = _watch()  # a remote backend: few rounds, each with games
    watch.observe([_Game(0, "terminated")])
    clock.now += STALL_SECONDS - 1
    watch.observe([])  # a round with no game keeps the stretch going
    watch.observe([_Game(0, "terminated")])
    clock.now += 1
    with pytest.raises(SelfPlayStalled, match="ended at once, before their first move"):
        watch.observe([_Game(0, "terminated")])


def test_mixed_empty_ends_are_counted_in_the_reason():
    watch, _ = _watch()
    counts = rf"\({STALL_ROUNDS} resigned, {STALL_ROUNDS} terminated\)"
    with pytest.raises(SelfPlayStalled, match=counts):
        for _ in range(STALL_ROUNDS):
            watch.observe([_Game(0, "resigned"), _Game(0, "terminated")])


def test_a_position_starts_the_count_again():
    watch, clock = _watch()
    for _ in range(3):
        for _ in range(STALL_ROUNDS - 1):
            clock.now += 1.0
            watch.observe([_Game(0, "resigned")])
        watch.observe([_Game(0, "resigned"), _Game(5)])
    assert watch.empty_rounds == 0


def test_rounds_without_a_finished_game_never_stall():
    """A big game's first moves on a slow machine, a Ray cluster starting, a long episode."""
    watch, clock = _watch()
    for _ in range(10 * STALL_ROUNDS):
        clock.now += 10 * STALL_SECONDS
        watch.observe([])
    watch.observe([_Game(40)])
    assert watch.empty_rounds == 0


def test_rounds_without_a_finished_game_keep_an_empty_stretch_going():
    watch, clock = _watch()
    for _ in range(STALL_ROUNDS - 1):
        watch.observe([_Game(0, "resigned")])
        watch.observe([])
    clock.now += 1
    with pytest.raises(SelfPlayStalled, match=f"over {STALL_ROUNDS} rounds"):
        watch.observe([_Game(0, "resigned")])


# --- the run -----------------------------------------------------------------------------------

def test_the_issues_command_trains_every_resigned_game_leaving_positions(tmp_path):
    """The issue's command ran for minutes without a step: every game resigned at its first
    move. A player now resigns only once it has a recorded position, so every resigned game
    keeps the positions before its resignation, with the loss."""
    result = subprocess.run([*ZEROPLAY, *ISSUE_COMMAND, "--no-progress"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "trained tictactoe: 5 steps" in result.stdout
    games = [json.loads(line) for line in
             (tmp_path / "runs" / "tictactoe" / "games.jsonl").read_text().splitlines()]
    resigned = [g for g in games if g.get("end") == "resigned"]
    assert resigned and all(len(g["actions"]) >= 2 for g in resigned)


# Today's actor with the old resignation back: every game resigns at its first position.
_RESIGN_AT_ONCE = ("import sys; from selfplay.sources.actor import Actor; "
                   "Actor._resigns = lambda self, record, player, value: True; "
                   "from selfplay.cli import main; sys.exit(main(sys.argv[1:]))")


def test_a_run_whose_games_leave_no_position_stops_with_one_line_and_exit_code_1(tmp_path):
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-c", _RESIGN_AT_ONCE, *ISSUE_COMMAND, "--run-dir", str(run_dir),
         "--no-progress"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert result.stderr.startswith("zeroplay train: error: self-play stalled: ")
    assert "all resigned before recording a position" in result.stderr
    assert latest_checkpoint(run_dir) is not None  # the final checkpoint, as any stop leaves
