"""The local training loop: a tiny tic-tac-toe run writes checkpoints that load and play; a run
killed mid-way resumes from its last checkpoint with its buffer and optimiser; same seed, same
weights; bad input is a one-line error that leaves the run's files as they were."""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import games
from selfplay.arena.matches import RandomPlayer, parse_player, play_match
from selfplay.checkpoint import list_checkpoints, load_checkpoint
from selfplay.cli import main
from selfplay.config import config_from_dict, load_config
from selfplay.replay.buffer import ReplayBuffer
from selfplay.training.trainer import BUFFER_FILE, resumed_config, train

TINY = ["selfplay.num_parallel_games=4", "search.num_simulations=4",
        "learner.min_buffer_positions=50", "learner.batch_size=16",
        "learner.optimizer=adam", "run.checkpoint_every_steps=5", "run.arena_games=2",
        "run.arena_simulations=4", "network.channels=8", "network.hidden=16", "run.log_every=1"]
SETS = [arg for key in TINY for arg in ("--set", key)]
SUMMARY = re.compile(r"trained tictactoe: (\d+) steps \(network v(\d+)\), (\d+) games, ")
_SCRIPT = Path(sys.executable).with_name("zeroplay")
ZEROPLAY = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "selfplay.cli"]


def _tiny_config(*extra):
    return load_config("tictactoe", None, [*TINY, *extra])


def _snapshot(run_dir: Path) -> dict:
    """{relative path: bytes} of every file in a run directory."""
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*"))
            if p.is_file()}


def _steps(run_dir) -> list[int]:
    return [step for step, _ in list_checkpoints(run_dir)]


def _states_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _one_error_line(capfd, verb="train") -> str:
    out, err = capfd.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"zeroplay {verb}: error: ")
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A finished 6-step run (checkpoints at steps 0, 5 and 6)."""
    run_dir = tmp_path_factory.mktemp("tiny") / "run"
    config = _tiny_config()
    summary = train("tictactoe", config, run_dir, steps=6, progress=False)
    return run_dir, config, summary


@pytest.mark.parametrize("processes", [1, 2])
def test_a_process_backend_fills_a_buffer_larger_than_its_lead_and_trains(tmp_path, processes):
    """Self-play in child processes must not stall short of min_buffer_positions (here 300,
    well past the 16 * B = 64 positions of slack), where the learner waits for it."""
    config = _tiny_config("run.backend=process", "learner.min_buffer_positions=300",
                          "run.arena_games=0", f"run.selfplay_processes={processes}")
    summary = train("tictactoe", config, tmp_path, minutes=1.5, steps=3, progress=False)
    assert summary.steps == 3 and summary.positions >= 300


def test_tiny_run_writes_checkpoints_that_load_and_play(tiny_run):
    run_dir, config, summary = tiny_run
    assert summary.steps == 6 and summary.network_version == 6
    assert summary.checkpoint == str(run_dir / "ckpt_000006.pt")
    assert _steps(run_dir) == [0, 5, 6]
    assert (run_dir / BUFFER_FILE).is_file()
    assert not [p.name for p in run_dir.iterdir() if p.name.endswith(".tmp")]
    metrics = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert len(metrics) >= 6  # log_every=1: a line per step (plus arena lines)

    raw = torch.load(summary.checkpoint, weights_only=True)
    assert raw["step"] == 6 and raw["game"] == "tictactoe"
    checkpoint = load_checkpoint(summary.checkpoint, expected_game="tictactoe")
    assert (checkpoint.step, checkpoint.network_version) == (6, 6)
    assert config_from_dict(checkpoint.config) == config
    assert checkpoint.optimizer_state is not None
    assert ReplayBuffer.load(run_dir / BUFFER_FILE).total_added >= 50

    game = games.make("tictactoe")
    player = parse_player(f"{summary.checkpoint}:4", game, default_simulations=4)
    rng = np.random.default_rng(0)
    state = game.new_initial_state()
    while not state.is_terminal():  # the checkpoint plays both sides, legally, to the end
        action = int(player.choose([state], rng)[0])
        assert state.legal_actions_mask()[action], (action, state.legal_actions())
        state.apply_action(action)
    assert sorted(state.returns()) in ([-1.0, 1.0], [0.0, 0.0])
    result = play_match(game, player, RandomPlayer(), 2, rng)
    assert result.games == 2


def _adam_steps(optimizer_state: dict) -> set[int]:
    return {int(s["step"]) for s in optimizer_state["state"].values()}


def test_killed_run_resumes_from_its_checkpoint_with_buffer_and_optimizer(tmp_path):
    run_dir = tmp_path / "run"
    log_path = tmp_path / "first.log"
    with open(log_path, "w") as log:
        first = subprocess.Popen([*ZEROPLAY, "train", "tictactoe", "--run-dir", str(run_dir),
                                  "--steps", "100000", "--no-progress", *SETS],
                                 stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 120
            while not [s for s in _steps(run_dir) if s > 0]:
                assert first.poll() is None, log_path.read_text()
                assert time.monotonic() < deadline, "no checkpoint after step 0 within 120 s"
                time.sleep(0.05)
        finally:
            os.kill(first.pid, signal.SIGKILL)
            first.wait()
    assert first.returncode == -signal.SIGKILL  # killed, not finished

    step, last = list_checkpoints(run_dir)[-1]
    assert step > 0 and step % 5 == 0
    before = load_checkpoint(last)
    assert _adam_steps(before.optimizer_state) == {step}
    buffer_before = ReplayBuffer.load(run_dir / BUFFER_FILE)
    assert buffer_before.total_added >= 50
    steps_before = _steps(run_dir)
    kept = {p.name: p.read_bytes() for _, p in list_checkpoints(run_dir)}
    metrics_before = (run_dir / "metrics.jsonl").read_text()

    resumed = subprocess.run([*ZEROPLAY, "train", "tictactoe", "--run-dir", str(run_dir),
                              "--resume", "--steps", "3", "--no-progress"],
                             capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    match = SUMMARY.search(resumed.stdout)
    assert match, resumed.stdout
    steps, version, games_played = map(int, match.groups())
    assert (steps, version) == (step + 3, step + 3)  # continued, not restarted at 0

    assert _steps(run_dir) == [*steps_before, step + 3]
    for name, content in kept.items():  # the killed run's checkpoints are untouched
        assert (run_dir / name).read_bytes() == content
    after = load_checkpoint(run_dir / f"ckpt_{step + 3:06d}.pt", expected_game="tictactoe")
    assert (after.step, after.network_version) == (step + 3, step + 3)
    # Adam's per-parameter step counts went on from the checkpoint's: its state was loaded
    assert _adam_steps(after.optimizer_state) == {step + 3}
    # the buffer went on from the saved one: its games plus this run's
    buffer_after = ReplayBuffer.load(run_dir / BUFFER_FILE)
    assert buffer_after.games_added == buffer_before.games_added + games_played
    assert buffer_after.total_added > buffer_before.total_added
    assert (run_dir / "metrics.jsonl").read_text().startswith(metrics_before)  # appended


def test_resumed_run_does_not_replay_the_first_runs_sampling(tmp_path, monkeypatch):
    """train.py: "A resumed run must not replay the first run's random numbers." The replay
    samples of a resumed run must come from a fresh stream, not the first run's again."""
    seen = []
    original = ReplayBuffer.sample

    def recording_sample(self, batch_size, rng, **draws):
        seen.append(rng.bit_generator.state["state"]["state"])
        return original(self, batch_size, rng, **draws)

    monkeypatch.setattr(ReplayBuffer, "sample", recording_sample)
    config = _tiny_config("run.arena_games=0")
    train("tictactoe", config, tmp_path, steps=5, progress=False)
    first_run = seen[:]
    seen.clear()
    train("tictactoe", config, tmp_path, steps=2, resume=True, progress=False)
    assert seen and seen[0] != first_run[0]


def test_a_ctrl_c_whose_exception_is_swallowed_still_stops_the_run(tmp_path, monkeypatch):
    """SIGINT while a C extension swallows the KeyboardInterrupt (as a Ray call may): the loop
    sees the signal's flag, stops with KeyboardInterrupt and writes its final checkpoint."""
    from selfplay.training.learner import Learner

    original = Learner.train_step
    calls = []

    def train_step_swallowing_a_ctrl_c(self, *args, **kwargs):
        calls.append(self.step)
        if len(calls) == 3:
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass  # swallowed, as a C extension might
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Learner, "train_step", train_step_swallowing_a_ctrl_c)
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN where pytest runs in the background
    with pytest.raises(KeyboardInterrupt):
        train("tictactoe", _tiny_config("run.arena_games=0"), tmp_path, steps=200,
              progress=False)
    assert len(calls) < 200
    assert list_checkpoints(tmp_path)[-1][0] == len(calls)  # the final one: every step trained
    assert signal.getsignal(signal.SIGINT) == before  # restored


def test_resume_without_a_checkpoint_is_a_one_line_error(tmp_path, capfd):
    missing = tmp_path / "missing"
    assert main(["train", "tictactoe", "--run-dir", str(missing), "--resume", "--steps", "1",
                 "--no-progress"]) == 2
    assert "no checkpoint in" in _one_error_line(capfd)
    assert not missing.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "tictactoe", "--run-dir", str(empty), "--resume", "--steps", "1",
                 "--no-progress"]) == 2
    assert "no checkpoint in" in _one_error_line(capfd)
    assert list(empty.iterdir()) == []


def test_same_seed_same_weights(tmp_path):
    """Two runs, one in this process and one through the CLI, with the same seed and steps."""
    here = tmp_path / "here"
    train("tictactoe", _tiny_config(), here, steps=6, progress=False)
    cli = tmp_path / "cli"
    done = subprocess.run([*ZEROPLAY, "train", "tictactoe", "--run-dir", str(cli), "--steps", "6",
                           "--no-progress", *SETS], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert _steps(here) == _steps(cli) == [0, 5, 6]
    for (_, a), (_, b) in zip(list_checkpoints(here), list_checkpoints(cli)):
        a, b = load_checkpoint(a), load_checkpoint(b)
        assert _states_equal(a.model_state, b.model_state), a.path.name
        assert a.optimizer_state["state"].keys() == b.optimizer_state["state"].keys()
        for key, value in a.optimizer_state["state"].items():
            assert _states_equal(value, b.optimizer_state["state"][key]), (a.path.name, key)
    buffers = [ReplayBuffer.load(d / BUFFER_FILE) for d in (here, cli)]
    assert buffers[0].total_added == buffers[1].total_added
    np.testing.assert_array_equal(buffers[0].sample(64, np.random.default_rng(0)).policies,
                                  buffers[1].sample(64, np.random.default_rng(0)).policies)


def test_under_ema_decay_checkpoints_and_actors_play_the_average_and_a_resume_goes_on(
        tmp_path, monkeypatch):
    from selfplay.sources.local import LocalSelfPlay
    from selfplay.training.trainer import TRAINED_WEIGHTS_KEY, Trainer

    published = []
    original = LocalSelfPlay.publish

    def recording(self, weights, version):
        published.append((version, {k: v.clone() for k, v in weights.items()}))
        original(self, weights, version)

    monkeypatch.setattr(LocalSelfPlay, "publish", recording)
    run = tmp_path / "run"
    config = _tiny_config("run.arena_games=0", "learner.ema_decay=0.9")
    train("tictactoe", config, run, steps=6, progress=False)
    last = load_checkpoint(list_checkpoints(run)[-1][1])
    trained = last.extra[TRAINED_WEIGHTS_KEY]
    assert last.step == 6 and not _states_equal(last.model_state, trained)
    assert published[-1][0] == 6 and _states_equal(published[-1][1], last.model_state)

    resumed = Trainer("tictactoe", config, run, progress=False)
    resumed._resume_or_refuse(True)
    assert _states_equal(resumed.net.state_dict(), trained)  # trains on from its own weights
    assert _states_equal(resumed.learner.play_state(), last.model_state)  # averages on
    again = train("tictactoe", config, run, steps=2, resume=True, progress=False)
    after = load_checkpoint(again.checkpoint)
    assert again.steps == 8 and not _states_equal(after.model_state, last.model_state)

    plain = train("tictactoe", _tiny_config("run.arena_games=0"), tmp_path / "plain", steps=1,
                  progress=False)
    assert TRAINED_WEIGHTS_KEY not in load_checkpoint(plain.checkpoint).extra


def test_under_repeated_positions_averaged_the_learner_trains_on_the_means_and_a_resume_rebuilds_them(
        tmp_path, monkeypatch):
    from selfplay.algorithms import alphazero
    from selfplay.training.trainer import Trainer

    openings = []  # per batch: (the sampled first positions' targets, every held copy's mean)
    original = alphazero.make_batch

    def recording(buffer, sample, rng, **kwargs):
        empty = buffer._move_indices[: len(buffer)] == 0  # every game's first position
        first = buffer._move_indices[sample.indices] == 0
        openings.append((sample.values[first], buffer._values[: len(buffer)][empty].mean()))
        return original(buffer, sample, rng, **kwargs)

    monkeypatch.setattr(alphazero, "make_batch", recording)
    run = tmp_path / "run"
    config = _tiny_config("run.arena_games=0", "buffer.repeated_positions=averaged")
    train("tictactoe", config, run, steps=3, progress=False)
    assert len(openings) == 3 and sum(len(v) for v, _ in openings) > 0
    for values, mean in openings:
        np.testing.assert_allclose(values, mean, atol=1e-6)

    resumed = Trainer("tictactoe", config, run, progress=False)
    resumed._resume_or_refuse(True)
    buffer = resumed.buffer  # loaded from the run's file, its index rebuilt
    empty = np.flatnonzero(buffer._move_indices[: len(buffer)] == 0)
    assert len(empty) > 1 and buffer._repeats.copies(empty).tolist() == [len(empty)] * len(empty)


def test_different_seeds_give_different_weights(tmp_path):
    a = train("tictactoe", _tiny_config("run.arena_games=0"), tmp_path / "a", steps=1,
              progress=False)
    b = train("tictactoe", _tiny_config("run.arena_games=0", "run.seed=1"), tmp_path / "b",
              steps=1, progress=False)
    assert not _states_equal(load_checkpoint(a.checkpoint).model_state,
                             load_checkpoint(b.checkpoint).model_state)


def test_config_error_names_the_closest_key_and_writes_nothing(tmp_path, capfd):
    run_dir = tmp_path / "run"
    assert main(["train", "tictactoe", "--run-dir", str(run_dir), "--steps", "1", "--no-progress",
                 "--set", "search.num_simulation=4"]) == 2
    line = _one_error_line(capfd)
    assert "'search.num_simulation'" in line and "did you mean 'search.num_simulations'" in line
    assert not run_dir.exists()


@pytest.mark.parametrize("args, message", [
    (["--set", "search.num_simulation=4"], "did you mean 'search.num_simulations'"),
    (["--set", "learner.batch_size=0"], "learner.batch_size must be >= 1"),
    (["--set", "learner.min_buffer_positions=10000000"], "exceeds buffer.capacity_positions"),
    (["--config", "other.json"], "continues with the run's own config"),
])
def test_bad_input_to_a_resume_leaves_the_run_as_it_was(tiny_run, tmp_path, capfd, args, message):
    run_dir = tmp_path / "run"
    shutil.copytree(tiny_run[0], run_dir)
    before = _snapshot(run_dir)
    assert main(["train", "tictactoe", "--run-dir", str(run_dir), "--resume", "--steps", "1",
                 "--no-progress", *args]) == 2
    assert message in _one_error_line(capfd)
    assert _snapshot(run_dir) == before


def test_a_resume_goes_on_with_the_runs_own_config_and_the_overrides_on_top(tiny_run):
    """What `train --resume` and `bench/single_player.py --resume` both read."""
    run_dir, config, _ = tiny_run
    resumed = resumed_config(run_dir, ["learner.lr=0.0005"])
    assert resumed.learner.lr == 0.0005 and resumed.network.channels == config.network.channels
    assert resumed.search.num_simulations == 4 != load_config("tictactoe").search.num_simulations
    assert resumed_config(run_dir, [], "alphazero").run.algorithm == "alphazero"
    with pytest.raises(ValueError, match=r"continues the run's algorithm \(alphazero\); got --algo muzero"):
        resumed_config(run_dir, [], "muzero")


def test_resume_as_another_game_leaves_the_run_as_it_was(tiny_run, tmp_path, capfd):
    run_dir = tmp_path / "run"
    shutil.copytree(tiny_run[0], run_dir)
    before = _snapshot(run_dir)
    assert main(["train", "connect4", "--run-dir", str(run_dir), "--resume", "--steps", "1",
                 "--no-progress"]) == 2
    assert "is for game 'tictactoe', not 'connect4'" in _one_error_line(capfd)
    assert _snapshot(run_dir) == before


@pytest.mark.parametrize("change", ["network.channels=16", "network.blocks=2"])
def test_resume_with_another_network_shape_is_a_one_line_error(tiny_run, tmp_path, capfd, change):
    """The checkpoint's weights do not fit the network --set asks for: a user mistake."""
    run_dir = tmp_path / "run"
    shutil.copytree(tiny_run[0], run_dir)
    before = _snapshot(run_dir)
    assert main(["train", "tictactoe", "--run-dir", str(run_dir), "--resume", "--steps", "1",
                 "--no-progress", "--set", change]) == 2
    _one_error_line(capfd)
    assert _snapshot(run_dir) == before


def test_run_files_are_written_atomically_with_the_usual_permissions(tiny_run, tmp_path):
    from selfplay._io import atomic_write

    umask = os.umask(0o022)
    os.umask(umask)
    run_dir = tiny_run[0]
    for path in [*(p for _, p in list_checkpoints(run_dir)), run_dir / BUFFER_FILE]:
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path.name  # as open() makes them

    target = tmp_path / "sub" / "file.bin"
    assert atomic_write(target, lambda f: f.write(b"old")) == target
    with pytest.raises(RuntimeError, match="disk on fire"):
        def failing(f):
            f.write(b"half")
            raise RuntimeError("disk on fire")
        atomic_write(target, failing)
    assert target.read_bytes() == b"old"  # the old file stays whole
    assert [p.name for p in target.parent.iterdir()] == ["file.bin"]  # no temporary left
    atomic_write(target, lambda f: f.write(b"new"))
    assert target.read_bytes() == b"new"


def test_a_fresh_run_into_an_existing_run_dir_is_refused_and_touches_nothing(tmp_path, capfd):
    run_dir = tmp_path / "run"
    train("tictactoe", _tiny_config(), run_dir, steps=2, progress=False)
    before = _snapshot(run_dir)
    code = main(["train", "tictactoe", "--run-dir", str(run_dir), "--steps", "2", "--no-progress",
                 *[a for kv in TINY for a in ("--set", kv)]])
    assert code == 2
    line = _one_error_line(capfd)
    assert "already holds a run" in line and "--resume" in line
    assert _snapshot(run_dir) == before


def test_a_run_keeps_its_arena_games_and_a_few_self_play_games_for_replay(tiny_run):
    """games.jsonl (zeroplay serve's replay): every arena game with its players and moves, and
    at most SELFPLAY_GAMES_KEPT self-play games per checkpoint interval; the metrics carry the
    wall time and each rated checkpoint's Elo interval."""
    import json

    from selfplay.training.trainer import GAMES_FILE, METRICS_FILE, SELFPLAY_GAMES_KEPT

    run_dir, config, _ = tiny_run
    kept = [json.loads(line) for line in (run_dir / GAMES_FILE).read_text().splitlines()]
    arena = [g for g in kept if g["kind"] == "arena"]
    # checkpoint 5 plays the first (also the previous one), 6 plays 5 and the first:
    # three matches of config.run.arena_games games
    assert len(arena) == config.run.arena_games * (1 + 2)
    game = games.make("tictactoe")
    for record in kept:
        state = game.new_initial_state()
        for action in record["actions"]:
            state.apply_action(action)
        if record["kind"] == "arena" or record["end"] == "terminated":
            assert state.is_terminal() and list(state.returns()) == record["returns"]
    for record in arena:
        names = {f"ckpt_{record['step']:06d}.pt"}
        assert names <= set(record["players"]) and len(set(record["players"])) == 2
    selfplay = [g for g in kept if g["kind"] == "selfplay"]
    assert selfplay and all(g["players"] == ["self-play", "self-play"] for g in selfplay)
    per_interval = {}
    for record in selfplay:
        interval = record["step"] // config.run.checkpoint_every_steps
        per_interval[interval] = per_interval.get(interval, 0) + 1
    assert max(per_interval.values()) <= SELFPLAY_GAMES_KEPT
    metrics = [json.loads(line) for line in (run_dir / METRICS_FILE).read_text().splitlines()]
    assert all(isinstance(m["time"], float) for m in metrics)
    rated = [m for m in metrics if "arena/elo" in m]
    assert [m["step"] for m in rated] == [5, 6]
    assert all(m["arena/elo_lower"] <= m["arena/elo"] <= m["arena/elo_upper"] for m in rated)
