"""The Ray backend on a local Ray cluster: short runs of both algorithms make checkpoints that
load, a SIGKILLed actor is restarted and the run goes on, no partial game reaches the buffer,
--resume continues the step count; without Ray the local default works and --ray is one line."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import games
from selfplay.arena.players import load_player
from selfplay.checkpoint import latest_checkpoint, load_checkpoint
from selfplay.cli import main
from selfplay.config import load_config
from selfplay.model_io import build_network, network_spec
from selfplay.sources import RAY_MISSING
from selfplay.training.trainer import train

TINY = ["selfplay.num_parallel_games=4", "search.num_simulations=4",
        "learner.min_buffer_positions=50", "learner.batch_size=16",
        "run.checkpoint_every_steps=5", "run.arena_games=0", "network.channels=8",
        "network.hidden=16", "run.log_every=1", "run.backend=ray", "ray.moves_per_call=2"]


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'zeroplay[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _replays_to_the_end(game, trajectory) -> bool:
    state = game.new_initial_state()
    for action in trajectory.actions:
        state.apply_action(int(action))
    return state.is_terminal() or trajectory.end == "resigned"


@pytest.mark.parametrize("algorithm", ["alphazero", "muzero"])
def test_a_short_run_on_ray_makes_checkpoints_that_load_and_play(ray_cluster, tmp_path, algorithm):
    config = load_config("tictactoe", None, TINY, algorithm=algorithm)
    summary = train("tictactoe", config, tmp_path, steps=6, progress=False)
    assert summary.steps == 6
    checkpoint = latest_checkpoint(tmp_path)
    assert load_checkpoint(checkpoint).step == 6
    game = games.make("tictactoe")
    player = load_player(str(checkpoint), game, num_simulations=4)
    state = game.new_initial_state()
    assert state.legal_actions_mask()[player.choose([state], np.random.default_rng(0))[0]]
    lines = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    ray_lines = [line for line in lines if "ray/positions_per_s" in line]
    assert ray_lines and ray_lines[-1]["ray/positions_per_s"] > 0
    assert ray_lines[-1]["ray/actor_restarts"] == 0
    assert "ray/actor0_positions_per_s" in ray_lines[-1]
    # the actor is gone with the run: the cluster has its CPUs back
    deadline = time.monotonic() + 20
    while ray_cluster.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ray_cluster.available_resources().get("CPU", 0) == 2


def test_resume_of_a_ray_run_continues_its_step_count(ray_cluster, tmp_path):
    config = load_config("tictactoe", None, TINY)
    train("tictactoe", config, tmp_path, steps=3, progress=False)
    summary = train("tictactoe", config, tmp_path, steps=2, resume=True, progress=False)
    assert summary.steps == 5 and load_checkpoint(latest_checkpoint(tmp_path)).step == 5


def test_a_killed_actor_restarts_from_the_newest_weights_and_no_partial_game_arrives(ray_cluster):
    from selfplay.sources.ray import RaySelfPlay

    game = games.make("tictactoe")
    config = load_config("tictactoe", None, [*TINY, "ray.moves_per_call=1"])
    net = build_network(game, config, seed=0)
    source = RaySelfPlay("tictactoe", {}, net, network_spec(net), config, seed=[0], version=0)
    try:
        actor = source.actors[0]
        first_pid = ray_cluster.get(actor.handle.pid.remote())
        newest = build_network(game, config, seed=1)
        source.publish(newest.state_dict(), 7)
        source.allow(10**9)
        finished = []
        while not finished:
            finished += source.collect()
        assert actor.call is not None  # a call is in flight: kill the actor in the middle of it
        os.kill(first_pid, signal.SIGKILL)
        deadline = time.monotonic() + 120
        after = []
        while (actor.restarts == 0 or len(after) < 8) and time.monotonic() < deadline:
            got = source.collect()
            if actor.restarts:
                after += got
            else:
                finished += got
        metrics = source.metrics()
        assert actor.restarts == 1 and metrics["ray/actor_restarts"] == 1
        assert len(after) >= 8
        # every chunk, after the restart too, was played with version 7, not the constructor's 0
        assert metrics["ray/weight_lag_max"] == 0
        source.allow(0)  # no new calls: the actor is idle once its call returns
        while actor.call is not None:
            after += source.collect()
        assert ray_cluster.get(actor.handle.pid.remote()) != first_pid
        for trajectory in finished + after:
            assert _replays_to_the_end(game, trajectory)
    finally:
        source.close()


def test_allowance_holds_the_actors_back(ray_cluster):
    from selfplay.sources.ray import RaySelfPlay

    game = games.make("tictactoe")
    config = load_config("tictactoe", None, TINY)
    net = build_network(game, config, seed=0)
    source = RaySelfPlay("tictactoe", {}, net, network_spec(net), config, seed=[0])
    try:
        time.sleep(1.0)
        assert source.collect() == [] and source.actors[0].call is None  # nothing allowed
        source.allow(20)
        received = []
        deadline = time.monotonic() + 60
        while sum(len(t) for t in received) < 20 and time.monotonic() < deadline:
            received += source.collect()
        while source.actors[0].call is not None:
            received += source.collect()
        # no call leaves past the allowance: at most one call's games beyond it
        one_call = config.selfplay.num_parallel_games * config.ray.moves_per_call
        assert 20 <= sum(len(t) for t in received) < 20 + one_call + game.max_game_length
        assert source.collect() == []
    finally:
        source.close()


def test_without_ray_the_local_default_works_and_ray_is_one_line(tmp_path, monkeypatch, capfd):
    # the local default never imports Ray
    code = ("import sys; from selfplay.cli import main; "
            "rc = main(['train', 'tictactoe', '--run-dir', sys.argv[1], '--steps', '1', "
            "'--no-progress', " + ", ".join(f"'--set', '{k}'" for k in TINY[:-2]) + "]); "
            "assert 'ray' not in sys.modules, 'ray was imported'; sys.exit(rc)")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "local")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    # Ray absent: --ray is a one-line error naming the extra, and nothing is written
    monkeypatch.setitem(sys.modules, "ray", None)
    monkeypatch.delitem(sys.modules, "selfplay.sources.ray", raising=False)
    run_dir = tmp_path / "ray"
    rc = main(["train", "tictactoe", "--ray", "--run-dir", str(run_dir), "--steps", "1",
               "--no-progress", *[arg for key in TINY[:-2] for arg in ("--set", key)]])
    out, err = capfd.readouterr()
    assert rc == 2 and err.strip().splitlines() == [f"zeroplay train: error: {RAY_MISSING}"]
    assert "pip install 'zeroplay[ray]'" in err


def test_ray_flags_are_the_config_keys_and_need_ray(tmp_path, capfd):
    from selfplay.cli import _ray_overrides, build_parser

    parser = build_parser()
    args = parser.parse_args(["train", "tictactoe", "--ray", "--actors", "3", "--actor-cpus",
                              "2", "--learner-gpus", "1"])
    assert _ray_overrides(args) == ["run.backend=ray", "ray.address=null", "ray.actors=3",
                                    "ray.actor_cpus=2.0", "ray.learner_gpus=1.0",
                                    "run.device=cuda"]
    args = parser.parse_args(["train", "tictactoe", "--ray", "10.0.0.1:6379"])
    assert _ray_overrides(args) == ["run.backend=ray", 'ray.address="10.0.0.1:6379"']
    rc = main(["train", "tictactoe", "--actors", "2", "--run-dir", str(tmp_path), "--steps", "1"])
    assert rc == 2 and "add --ray" in capfd.readouterr().err
    assert not any(tmp_path.iterdir())



def test_ctrl_c_stops_the_actors_and_writes_a_final_checkpoint(ray_cluster, tmp_path):
    """SIGINT to `zeroplay train --ray` (a bare --ray: a local cluster of its own, even with
    this test's cluster running and named by RAY_ADDRESS): exit 130, a final checkpoint past
    the last periodic one, and no SelfPlayActor of its cluster left behind."""
    run_dir = tmp_path / "run"
    sets = [arg for key in TINY[:-2] for arg in ("--set", key)]
    env = dict(os.environ, RAY_ADDRESS=ray_cluster.get_runtime_context().gcs_address)
    existing = set(_actor_processes())  # this module's cluster's, if any
    process = subprocess.Popen([sys.executable, "-m", "selfplay.cli", "train", "tictactoe",
                                "--ray", "--run-dir", str(run_dir), "--minutes", "5",
                                "--no-progress", *sets, "--set", "run.checkpoint_every_steps=1000"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               env=env)
    try:
        deadline = time.monotonic() + 180
        metrics = run_dir / "metrics.jsonl"
        while time.monotonic() < deadline and process.poll() is None and not (
                metrics.exists() and '"loss/loss"' in metrics.read_text()):
            time.sleep(0.5)
        assert process.poll() is None, process.communicate(timeout=30)[1]
        assert metrics.exists()
        ours = set(_actor_processes()) - existing
        process.send_signal(signal.SIGINT)
        try:
            returncode = process.wait(timeout=120)
        except subprocess.TimeoutExpired:  # stuck: fail with every thread's stack (SIGUSR1)
            process.send_signal(signal.SIGUSR1)
            time.sleep(2)
            process.kill()
            pytest.fail("no exit 120 s after SIGINT; its stacks:\n" + process.communicate()[1])
        assert returncode == 130, process.communicate(timeout=30)[1]
    finally:
        process.kill()
    steps = sorted(load_checkpoint(p).step for p in run_dir.glob("ckpt_*.pt"))
    assert steps[0] == 0 and steps[-1] > 0  # the final checkpoint holds the steps trained
    time.sleep(2)
    assert ours and not ours & set(_actor_processes()), ours


def _actor_processes() -> list[str]:
    return subprocess.run(["pgrep", "-f", "SelfPlayActor"], capture_output=True,
                          text=True).stdout.split()
