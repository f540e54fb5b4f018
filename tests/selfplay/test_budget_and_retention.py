"""A run's resources: a `--minutes` run fits or skips its final arena (how closely it meets the
budget is bench/budget.py's), checkpoint retention keeps exactly what it promises and `--resume`
works after a prune, and every CLI verb sets torch's thread count in its one set-up place."""

import json
import math
import os
import re
import subprocess
import sys
import time

import pytest
import torch

from selfplay import cli
from selfplay.checkpoint import list_checkpoints, load_checkpoint, prune_checkpoints
from selfplay.config import load_config
from selfplay.training.trainer import train
from tests.conftest import TINY_NET

TINY = ["selfplay.num_parallel_games=8", "search.num_simulations=4",
        "learner.min_buffer_positions=50", "learner.batch_size=16", "learner.optimizer=adam",
        *TINY_NET, "run.log_every=1000"]


def _steps(run_dir) -> list[int]:
    return [step for step, _ in list_checkpoints(run_dir)]


# --- retention -------------------------------------------------------------------------------

@pytest.mark.parametrize("keep_last, keep_every, keep_steps, kept", [
    (2, 0, (), [35, 40]),
    (2, 20, (), [0, 20, 35, 40]),
    (2, 0, (0,), [0, 35, 40]),
    (1, 15, (5,), [0, 5, 15, 30, 40]),
    (0, 20, (), list(range(0, 45, 5))),  # 0 keeps all
    (100, 0, (), list(range(0, 45, 5))),
])
def test_prune_keeps_the_newest_the_multiples_and_the_named_steps(tmp_path, keep_last, keep_every,
                                                                   keep_steps, kept):
    for step in range(0, 45, 5):
        (tmp_path / f"ckpt_{step:06d}.pt").write_bytes(b"x")
    (tmp_path / "buffer.npz").write_bytes(b"y")
    deleted = prune_checkpoints(tmp_path, keep_last=keep_last, keep_every=keep_every,
                                keep_steps=keep_steps)
    assert _steps(tmp_path) == kept
    assert sorted(p.name for p in deleted) == [f"ckpt_{s:06d}.pt" for s in range(0, 45, 5)
                                                 if s not in kept]
    assert (tmp_path / "buffer.npz").exists()  # only checkpoints are pruned


def test_a_run_keeps_exactly_the_promised_checkpoints_and_resumes_after_pruning(tmp_path):
    config = load_config("tictactoe", None, [
        *TINY, "run.checkpoint_every_steps=5", "run.keep_checkpoints=2", "run.keep_every=10",
        "run.arena_games=2", "run.arena_simulations=2"])
    train("tictactoe", config, tmp_path, steps=27, progress=False)
    # newest two (25, 27), multiples of 10 (0, 10, 20), and the anchor (0)
    assert _steps(tmp_path) == [0, 10, 20, 25, 27]
    results_before = len(load_checkpoint(tmp_path / "ckpt_000027.pt").extra["arena_results"])

    summary = train("tictactoe", config, tmp_path, steps=8, resume=True, progress=False)
    assert summary.steps == 35
    assert _steps(tmp_path) == [0, 10, 20, 30, 35]
    last = load_checkpoint(tmp_path / "ckpt_000035.pt")
    # the Elo history of pruned checkpoints survives in the newest checkpoint
    assert len(last.extra["arena_results"]) > results_before
    assert "ckpt_000005.pt" in {r["second"] for r in last.extra["arena_results"]}


def test_arenas_every_n_steps_play_the_last_rated_checkpoint_which_retention_keeps(tmp_path):
    """Checkpoints every 5 steps, arenas every 15: each arena plays the last rated checkpoint
    (kept though older than keep_checkpoints=1) and the anchor; the run's end always rates."""
    config = load_config("tictactoe", None, [
        *TINY, "run.checkpoint_every_steps=5", "run.arena_every_steps=15",
        "run.keep_checkpoints=1", "run.arena_games=2", "run.arena_simulations=2"])
    train("tictactoe", config, tmp_path, steps=35, progress=False)
    results = load_checkpoint(tmp_path / "ckpt_000035.pt").extra["arena_results"]
    pairs = sorted({(r["first"], r["second"]) for r in results})
    assert pairs == [("ckpt_000015.pt", "ckpt_000000.pt"), ("ckpt_000030.pt", "ckpt_000000.pt"),
                     ("ckpt_000030.pt", "ckpt_000015.pt"), ("ckpt_000035.pt", "ckpt_000000.pt"),
                     ("ckpt_000035.pt", "ckpt_000030.pt")]
    assert _steps(tmp_path) == [0, 35]  # the anchor, the newest (also the last rated)

    # Resumed: the next arena (step 45) finds the last rated checkpoint from the results.
    train("tictactoe", config, tmp_path, steps=10, resume=True, progress=False)
    results = load_checkpoint(tmp_path / "ckpt_000045.pt").extra["arena_results"]
    assert {r["second"] for r in results if r["first"] == "ckpt_000045.pt"} == {
        "ckpt_000000.pt", "ckpt_000035.pt"}


def test_the_arena_plans_its_matches_from_the_results_and_skips_one_the_budget_cannot_fit(
        tmp_path):
    from types import SimpleNamespace

    import games
    from selfplay.arena.matches import PairResult
    from selfplay.training.budget import Budget
    from selfplay.training.gating import CheckpointArena
    from selfplay.training.report import PhaseClock

    config = load_config("tictactoe", None, [*TINY, "run.checkpoint_every_steps=5",
                                             "run.arena_every_steps=15", "run.arena_games=2"])
    logged, notes = [], []
    folder = SimpleNamespace(history=[(s, tmp_path / f"ckpt_{s:06d}.pt") for s in (0, 5, 10)],
                             log_scalars=lambda step, values: logged.append((step, values)))
    budget = Budget("local", probe=lambda: 1.0)
    arena = CheckpointArena(games.make("tictactoe"), config, folder, budget,
                            PhaseClock(("arena",)), note=notes.append)
    assert [arena.due(step) for step in (5, 10, 15, 30)] == [False, False, True, True]
    assert arena.steps_to_keep() == (0, 0)  # nothing rated yet: the anchor is the last rated
    assert arena.final_matches(10) == 1  # against the anchor only
    arena.results = [PairResult("ckpt_000005.pt", "ckpt_000000.pt", 1, 0, 1)]
    assert arena.steps_to_keep() == (0, 5)
    assert arena.final_matches(10) == 2  # the last rated and the anchor
    arena.rated_steps.add(10)
    assert arena.final_matches(10) == 0  # nothing new to rate

    folder.history.append((15, tmp_path / "ckpt_000015.pt"))
    budget.start(minutes=1, steps=None, step=15, elapsed_before=0.0)
    budget.arena_took(1, 100.0)  # two matches of 100 s do not fit in a minute
    assert arena.rate(15, game_length=9.0) is False
    assert 15 in arena.rated_steps and arena.results == [PairResult("ckpt_000005.pt",
                                                                    "ckpt_000000.pt", 1, 0, 1)]
    assert re.fullmatch(r"zeroplay train: arena for ckpt_000015.pt skipped: expected to take "
                        r"200 s, \d+ s of the budget left", notes[0])
    assert arena.notes == [notes[0][len("zeroplay train: "):]]
    assert logged == [(15, {"arena/skipped": 1})]


def test_arena_every_steps_must_be_a_multiple_of_the_checkpoint_interval():
    with pytest.raises(ValueError, match=r"run.arena_every_steps must be 0 or a multiple of "
                                         r"run.checkpoint_every_steps \(5\), got 12"):
        load_config("tictactoe", None, ["run.checkpoint_every_steps=5",
                                        "run.arena_every_steps=12"])


# --- the time budget -------------------------------------------------------------------------

def _logged_learning_rates(run_dir) -> dict[int, float]:
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return {row["step"]: row["loss/lr"] for row in rows if "loss/lr" in row}


def test_cosine_budget_anneals_over_the_steps_budget_across_a_resume(tmp_path):
    config = load_config("tictactoe", None, [
        *TINY, "run.log_every=1", "run.arena_games=0", "learner.lr=0.01",
        "learner.lr_schedule=cosine_budget", "learner.lr_final_factor=0.1"])
    train("tictactoe", config, tmp_path, steps=10, progress=False)
    first = _logged_learning_rates(tmp_path)
    assert first[1] == pytest.approx(0.001 + 0.009 * 0.5 * (1 + math.cos(math.pi * 0 / 10)))
    assert first[10] == pytest.approx(0.001 + 0.009 * 0.5 * (1 + math.cos(math.pi * 9 / 10)))
    # resumed for 30 more: the cosine now spans all 40 steps, the first run's 10 included
    train("tictactoe", config, tmp_path, steps=30, resume=True, progress=False)
    rates = _logged_learning_rates(tmp_path)
    assert rates[11] == pytest.approx(0.001 + 0.009 * 0.5 * (1 + math.cos(math.pi * 10 / 40)))
    assert rates[40] == pytest.approx(0.001 + 0.009 * 0.5 * (1 + math.cos(math.pi * 39 / 40)))
    assert all(rates[s + 1] < rates[s] for s in range(11, 40))


def test_the_budget_share_counts_a_resumed_runs_earlier_time(monkeypatch):
    from selfplay.training.budget import Budget
    monkeypatch.setattr(time, "monotonic", lambda: 1_000.0)
    # resumed after 30 minutes for 60 more
    budget = Budget("local", probe=lambda: 0.0)
    budget.start(minutes=60, steps=None, step=0, elapsed_before=1_800.0)
    monkeypatch.setattr(time, "monotonic", lambda: 1_000.0 + 600.0)  # 10 minutes in
    # 40 of the 90 minutes gone
    assert budget.spent_share(0) == pytest.approx(40 / 90)
    # with a step budget too, the further of the two
    budget.max_steps, budget.start_step = 100, 50
    assert budget.spent_share(120) == pytest.approx(120 / 150)
    budget.deadline = None
    assert budget.spent_share(0) == 0.0


def test_the_arena_estimate_times_searches_no_cache_has_answered_before(monkeypatch):
    # A player whose search costs 10 ms per position its own cache has not seen: timing the same
    # positions twice with one player would read ~0 s the second time.
    import games
    from selfplay import algorithms
    from selfplay.model_io import build_network
    from selfplay.training.budget import time_arena_search

    class CachingPlayer:
        def __init__(self, *args, **kwargs):
            self.seen = set()

        def choose(self, states, rng):
            new = {s.observation(s.current_player()).tobytes() for s in states} - self.seen
            self.seen |= new
            time.sleep(0.01 * len(new))
            return [0] * len(states)

    config = load_config("tictactoe", None, [*TINY, "run.arena_games=20"])
    game = games.make("tictactoe")
    algorithm = algorithms.get(config.run.algorithm)
    monkeypatch.setattr(algorithm, "player", CachingPlayer)
    net = build_network(game, config, seed=0)
    # 10 openings of 2 random plies (72 such positions): most of them distinct
    assert time_arena_search(game, algorithm, net, config, step=0) >= 0.01 * 6


def test_the_budget_stops_for_its_steps_or_to_leave_the_final_save_and_arena_their_time(
        monkeypatch):
    from selfplay.training.budget import Budget
    now = [1_000.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    probes = []
    budget = Budget("process", probe=lambda: probes.append(1) or 0.5)
    budget.start(minutes=None, steps=10, step=20, elapsed_before=0.0)
    assert not budget.spent(29, lambda: 1, game_length=9.0)
    assert budget.spent(30, lambda: 1, game_length=9.0)
    assert not probes  # a step budget never estimates the final arena

    budget.start(minutes=1, steps=None, step=0, elapsed_before=0.0)
    budget.save_took(3.0)
    # the reserve: closing a process source (2 s), twice the last save (6 s), the final arena
    now[0] = 1_000.0 + 60 - 8.5
    assert not budget.spent(5, lambda: 0, game_length=9.0)
    assert budget.spent(5, lambda: 0, game_length=None) is False
    # before any arena of its own: the probe's search (0.5 s) * 2 sides * 9 plies per match
    assert budget.arena_seconds(2, game_length=None) is None and not probes
    assert budget.arena_seconds(2, game_length=9.0) == pytest.approx(18.0)
    assert budget.spent(5, lambda: 1, game_length=9.0)  # 8 s + 9 s > 8.5 s left
    assert len(probes) == 1  # timed once
    budget.arena_took(2, 1.0)  # measured: 0.5 s a match, estimates go by it
    assert budget.arena_seconds(3, game_length=9.0) == pytest.approx(1.5)
    assert budget.seconds_left() == pytest.approx(8.5) and budget.total_seconds == 60
    assert budget.elapsed() == pytest.approx(60 - 8.5)


def test_a_minutes_run_plays_or_skips_its_final_arena(tmp_path):
    # An arena worth several seconds: the loop must stop early enough to fit it, or skip it.
    # How closely the wall time meets the budget is a timing: bench/budget.py measures it.
    config = load_config("tictactoe", None, [
        *TINY, "run.checkpoint_every_steps=100000", "run.arena_games=40",
        "run.arena_simulations=16"])
    start = time.monotonic()
    summary = train("tictactoe", config, tmp_path, minutes=15 / 60, progress=False)
    wall = time.monotonic() - start
    assert summary.steps > 0
    assert set(summary.phase_seconds) == {"self-play", "learning", "arena", "checkpoints"}
    assert "time: self-play" in summary.line()
    arena_played = summary.phase_seconds["arena"] > 0 and not summary.notes
    skipped = any("arena for" in note and "skipped" in note for note in summary.notes)
    assert arena_played or skipped, summary.line()
    assert sum(summary.phase_seconds.values()) <= wall


# --- threads -------------------------------------------------------------------------------

VERB_ARGS = {
    "games": ["games"],
    "analyze": ["analyze", "tictactoe"],
    "train": ["train", "tictactoe"],
    "arena": ["arena", "random", "random", "--game", "tictactoe"],
    "play": ["play", "tictactoe", "--checkpoint", "x.pt"],
    "eval": ["eval", "connect4", "--checkpoint", "x.pt", "--benchmark", "b.jsonl"],
}


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads(), {k: os.environ.get(k) for k in ("OMP_NUM_THREADS",
                                                                       "MKL_NUM_THREADS")}
    yield
    torch.set_num_threads(before[0])
    for key, value in before[1].items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.mark.parametrize("verb", sorted(VERB_ARGS))
@pytest.mark.parametrize("threads, expected", [([], 1), (["--threads", "3"], 3)])
def test_every_verb_runs_with_the_thread_count_set(verb, threads, expected, monkeypatch,
                                                   restore_threads):
    seen = {}

    def record(args):
        seen["threads"] = torch.get_num_threads()
        return 0

    monkeypatch.setattr(cli, f"_cmd_{verb}", record)
    torch.set_num_threads(2)
    assert cli.main([*VERB_ARGS[verb], *threads]) == 0
    assert seen == {"threads": expected}


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="torch's default is already 1 thread")
def test_threads_reach_a_torch_imported_after_the_set_up():
    """Light verbs import torch late or never: the set-up must reach it through the
    environment, in this process and in the processes it starts (torch caps an environment
    count at the cores, so the check sets 1 where torch's default is the core count)."""
    code = ("import sys; from selfplay.cli import configure_threads; configure_threads(1); "
            "import torch, subprocess; print(torch.get_num_threads()); "
            "print(subprocess.run([sys.executable, '-c', 'import torch; "
            "print(torch.get_num_threads())'], capture_output=True, text=True).stdout.strip())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert out == ["1", "1"]


def test_threads_must_be_positive(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["games", "--threads", "0"])
    assert exit_info.value.code == 2
    assert "expected a positive integer, got '0'" in capsys.readouterr().err
