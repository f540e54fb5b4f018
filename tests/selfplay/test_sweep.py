"""bench/sweep.py's bookkeeping, with a stand-in for `zeroplay`: a run cut short resumes for the
minutes it still owes, checkpoints are scored once at the marks, and the table pools seeds."""

import json
import subprocess
from pathlib import Path

import pytest
import torch
from tests.conftest import bench_script

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sweep():
    return bench_script("sweep")


class FakeZeroplay:
    """`zeroplay` in the sweep's subprocess calls: ``train`` writes a checkpoint a minute (100
    steps) of the minutes (or steps) asked, after those the run dir has (``--set
    fake.stop_at=M`` stops the first call at M minutes, as a session's end would); ``eval``
    reads the mistakes per set off the checkpoint's step (10 more for config a's runs). Every
    call is kept."""

    STDOUT = subprocess.STDOUT
    CompletedProcess = subprocess.CompletedProcess

    def __init__(self):
        self.calls = []

    def call(self, command, **_):
        args = command[1:]
        self.calls.append(args)
        run_dir = Path(args[args.index("--run-dir") + 1])
        minutes = (float(args[args.index("--minutes") + 1]) if "--minutes" in args
                   else int(args[args.index("--steps") + 1]) / 100)  # 100 steps a minute
        sets = dict(a.split("=", 1) for a in args if "=" in a)
        done = sorted(run_dir.glob("ckpt_*.pt"))
        start = len(done) - 1 if done else 0
        if not done:
            torch.save({"step": 0, "extra": {"elapsed_seconds": 0.0}}, run_dir / "ckpt_000000.pt")
        stop = float(sets.get("fake.stop_at", 1e9)) if "--resume" not in args else 1e9
        for m in range(start + 1, start + int(round(minutes)) + 1):
            if m > stop:
                break
            torch.save({"step": 100 * m, "extra": {"elapsed_seconds": 60.0 * m}},
                       run_dir / f"ckpt_{100 * m:06d}.pt")
        return 0

    def run(self, command, **_):
        args = command[1:]
        self.calls.append(args)
        checkpoint = Path(args[args.index("--checkpoint") + 1])
        step = torch.load(checkpoint, weights_only=True)["step"]
        worse = 10 if checkpoint.parent.name.startswith("a_") else 0  # config a: 10 more
        if args[1] == "tictactoe":  # non-optimal moves and losses fall with the steps
            out = {"positions": 4520, "non_optimal": max(0, 900 - step) + worse,
                   "games": 200, "losses": max(0, 40 - step // 25), "draws": 0}
            return subprocess.CompletedProcess(command, 0, stdout=json.dumps(out), stderr="")
        if "--episodes" in args:  # the return rises with the steps
            n = int(args[args.index("--episodes") + 1])
            out = {"episodes": n, "mean_return": step / 2 - worse, "std_return": 10.0}
            return subprocess.CompletedProcess(command, 0, stdout=json.dumps(out), stderr="")
        files = args[args.index("--benchmark") + 1:]
        rows = [{"file": f, "positions": 100, "mistakes": max(0, 50 - step // 20) + worse}
                for f in files]
        return subprocess.CompletedProcess(command, 0, stdout=json.dumps(rows), stderr="")


def _install_fake(sweep, monkeypatch) -> FakeZeroplay:
    fake = FakeZeroplay()
    monkeypatch.setattr(sweep, "ZEROPLAY", ["zeroplay"])
    monkeypatch.setattr(sweep, "subprocess", fake)
    return fake


def _one_position_set(tmp_path: Path) -> Path:
    pons = tmp_path / "pons_begin_easy.jsonl"
    pons.write_text(json.dumps({"i": 0}) + "\n")
    return pons


def test_a_sweep_resumes_scores_each_mark_once_and_pools_seeds(sweep, tmp_path, monkeypatch):
    fake = _install_fake(sweep, monkeypatch)
    sets = []
    for name in ("pons_begin_easy", "pons_begin_hard"):
        path = tmp_path / f"{name}.jsonl"
        path.write_text("\n".join(json.dumps({"i": i}) for i in range(10)) + "\n")
        sets.append(str(path))
    out = tmp_path / "out"
    base = ["--out", str(out), "--minutes", "4", "--score-every", "2", "--positions", "5",
            "--benchmark", *sets, "--seeds", "0", "1"]
    # First call: run a stops at 3 of its 4 minutes (cut short), then a's seed 1 and b run.
    assert sweep.main([*base, "--config", "a=fake.stop_at=3", "--config", "b="]) == 0
    calls = list(fake.calls)
    trains = [c for c in calls if c[0] == "train"]
    run_a0 = [c for c in trains if c[c.index("--run-dir") + 1].endswith("a_s0")]
    # a_s0: the first call reached 3 minutes, so the sweep resumed it for the 1 it still owed.
    assert len(run_a0) == 2 and "--resume" in run_a0[1]
    assert float(run_a0[1][run_a0[1].index("--minutes") + 1]) == pytest.approx(1.0)
    state = json.loads((out / "sweep.json").read_text())
    # Marks at 2 and 4 minutes: two checkpoints scored per run, on the cut sets of 5 positions.
    assert sorted(state["runs"]["a_s0"]["scores"]) == ["ckpt_000200.pt", "ckpt_000400.pt"]
    assert all(len(Path(s).read_text().split("\n")) == 6 for s in
               (out / "sets_5").glob("*.jsonl"))
    evals = sum(c[0] == "eval" for c in calls)
    assert evals == 8
    # A second call with the same arguments trains and scores nothing again.
    assert sweep.main([*base, "--config", "a=fake.stop_at=3", "--config", "b="]) == 0
    calls = fake.calls
    assert sum(c[0] == "eval" for c in calls) == evals and len(calls) == len(trains) + evals
    # The table: each config's last checkpoint (step 400: 50 - 20 = 30 of 100, a 40), seeds
    # pooled, and each seed against the baseline ("base" by default: none here).
    table = json.loads((out / "table.json").read_text())
    assert table["a"]["pooled"]["BE"] == [80, 200] and table["b"]["mean"] == pytest.approx(30.0)
    assert table["a"]["vs_baseline"] == {}
    assert "| **a (`fake.stop_at=3`)** | all 2 | 4 | 400 |" in (out / "table.md").read_text()
    assert sweep.main([*base, "--config", "a=fake.stop_at=3", "--config", "b=",
                       "--baseline", "b", "--report-only"]) == 0
    table = json.loads((out / "table.json").read_text())
    assert table["a"]["vs_baseline"] == {"0": 10.0, "1": 10.0} and not table["b"]["vs_baseline"]
    assert "| 40.00 | +10.00 |" in (out / "table.md").read_text()
    # Scores also land in each run's metrics.jsonl, once per checkpoint.
    logged = [json.loads(line) for line in (out / "runs" / "b_s1" / "metrics.jsonl").open()]
    assert [row["step"] for row in logged] == [200, 400]
    assert logged[-1]["eval/pons_BH_mistake_rate"] == pytest.approx(0.3)
    # The same name with other overrides is refused rather than mixed into the old runs.
    with pytest.raises(SystemExit, match="a_s0 was run with"):
        sweep.main([*base, "--config", "a=fake.stop_at=2"])


def test_a_step_budget_resumes_for_the_steps_owed_and_marks_by_steps(sweep, tmp_path,
                                                                       monkeypatch):
    fake = _install_fake(sweep, monkeypatch)
    pons = _one_position_set(tmp_path)
    out = tmp_path / "out"
    args = ["--out", str(out), "--steps", "500", "--score-every-steps", "200", "--seeds", "0",
            "--benchmark", str(pons), "--config", "a=fake.stop_at=3"]
    assert sweep.main(args) == 0
    trains = [c for c in fake.calls if c[0] == "train"]
    # Cut short at step 300 of 500: resumed for the 200 steps it still owed.
    assert [c[c.index("--steps") + 1] for c in trains] == ["500", "200"]
    assert "--resume" in trains[1] and not any("--minutes" in c for c in trains)
    state = json.loads((out / "sweep.json").read_text())
    # Marks at steps 200 and 400, and the last checkpoint, 500.
    assert sorted(state["runs"]["a_s0"]["scores"]) == [
        "ckpt_000200.pt", "ckpt_000400.pt", "ckpt_000500.pt"]
    assert state["budget"] == "steps"
    assert "500 steps per run" in (out / "table.md").read_text()
    # Nothing is owed on a second call, and the folder's budget cannot change unit.
    calls = len(fake.calls)
    assert sweep.main(args) == 0 and len(fake.calls) == calls
    with pytest.raises(SystemExit, match="budgeted in steps, now minutes"):
        sweep.main(["--out", str(out), "--minutes", "5", "--seeds", "0", "--benchmark",
                    str(pons), "--config", "a=fake.stop_at=3"])
    with pytest.raises(SystemExit):  # marks in steps need a step budget
        sweep.main(["--out", str(out), "--score-every-steps", "10", "--benchmark", str(pons)])


def test_a_second_sweep_on_the_same_folder_is_refused_while_reports_still_read(
        sweep, tmp_path, monkeypatch):
    fake = _install_fake(sweep, monkeypatch)
    pons = _one_position_set(tmp_path)
    out = tmp_path / "out"
    args = ["--out", str(out), "--minutes", "2", "--score-every", "2", "--seeds", "0",
            "--benchmark", str(pons), "--config", "a="]
    out.mkdir()
    with sweep.sweep_lock(out):  # another sweep's hold on the folder
        with pytest.raises(SystemExit, match="another sweep is running on"):
            sweep.main(args)
        assert fake.calls == []  # refused before training anything
        assert sweep.main([*args, "--report-only"]) == 0  # reading beside it is fine
        assert not (out / "sweep.json").exists()  # ... and writes no state
    assert sweep.main(args) == 0  # the lock went with its holder
    assert json.loads((out / "sweep.json").read_text())["runs"]["a_s0"]["scores"]


def test_wilson_interval_and_config_parsing(sweep):
    lo, hi = sweep.wilson(0, 500)
    assert lo == 0.0 and 0.007 < hi < 0.008  # a rate of 0 still has an upper bound
    lo, hi = sweep.wilson(50, 500)
    assert lo < 0.1 < hi and hi - lo == pytest.approx(0.0535, abs=0.002)
    assert sweep.parse_config("mix=learner.value_target_mix=0.5,run.seed=1") == (
        "mix", ["learner.value_target_mix=0.5", "run.seed=1"])
    assert sweep.parse_config("base=") == ("base", [])
    with pytest.raises(SystemExit, match="NAME=KEY=VALUE"):
        sweep.parse_config("=a=1")


def test_the_default_benchmark_is_the_six_pons_sets_inside_the_repository(sweep):
    """A clean clone has no ../shared: the sweep scores on the sets zeroplay ships."""
    assert len(sweep.PONS) == 6
    for path in map(Path, sweep.PONS):
        assert path.is_file() and ROOT in path.parents
    assert sorted(sweep.set_name(p) for p in sweep.PONS) == sorted(sweep.ORDER)


def test_a_muzero_sweep_trains_with_muzero_and_keeps_its_folder_to_it(sweep, tmp_path,
                                                                        monkeypatch):
    fake = _install_fake(sweep, monkeypatch)
    pons = _one_position_set(tmp_path)
    out = tmp_path / "out"
    args = ["--out", str(out), "--minutes", "2", "--seeds", "0", "--benchmark", str(pons),
            "--algo", "muzero"]
    assert sweep.main(args) == 0
    trains = [c for c in fake.calls if c[0] == "train"]
    assert trains and all(c[c.index("--algo") + 1] == "muzero" for c in trains)
    assert any(c[0] == "eval" for c in fake.calls)  # its checkpoints scored as AlphaZero's are
    assert "connect4 (muzero)" in (out / "table.md").read_text()
    with pytest.raises(SystemExit, match="sweep of muzero runs, now alphazero"):
        sweep.main(args[:-2])


def test_tictactoe_and_single_player_sweeps_score_with_their_own_measures(sweep, tmp_path,
                                                                           monkeypatch):
    fake = _install_fake(sweep, monkeypatch)
    ttt = tmp_path / "ttt"
    assert sweep.main(["--out", str(ttt), "--game", "tictactoe", "--minutes", "3", "--seeds",
                       "0", "1", "--config", "base=", "--config", "a="]) == 0
    evals = [c for c in fake.calls if c[0] == "eval"]
    assert evals and all("--benchmark" not in c and "--sims" not in c for c in evals)
    table = (ttt / "table.md").read_text()
    assert "| non-optimal | losses | mean |" in table
    # step 300: 600 of 4520 non-optimal (config a: 610), 28 of 200 losses, both seeds pooled
    low, high = sweep.wilson(1200, 9040)
    assert f"13.3 [{100 * low:.1f}, {100 * high:.1f}]" in table
    assert "14.0 [" in table  # the losses: 56 of 400
    a = json.loads((ttt / "table.json").read_text())["a"]
    assert a["vs_baseline"] == {"0": pytest.approx(100 * 10 / 4520 / 2),
                                "1": pytest.approx(100 * 10 / 4520 / 2)}
    metrics = [json.loads(line) for line in
               (ttt / "runs" / "base_s0" / "metrics.jsonl").read_text().splitlines()]
    assert metrics[-1]["eval/tictactoe_non_optimal_rate"] == pytest.approx(600 / 4520)
    assert metrics[-1]["eval/tictactoe_losses_rate"] == pytest.approx(28 / 200)

    cartpole = tmp_path / "cartpole"
    assert sweep.main(["--out", str(cartpole), "--game", "gym:CartPole-v1", "--minutes", "3",
                       "--seeds", "0", "1", "--episodes", "5", "--config", "base=",
                       "--config", "a="]) == 0
    evals = [c for c in fake.calls if c[0] == "eval" and c[1] == "gym:CartPole-v1"]
    assert evals and all(c[c.index("--episodes") + 1] == "5" for c in evals)
    result = json.loads((cartpole / "table.json").read_text())
    base = result["base"]["pooled"]["return"]
    # 10 episodes with mean 150 and population std 10: the sample std is 10 * sqrt(10 / 9)
    assert base["mean"] == pytest.approx(150.0) and base["n"] == 10
    assert base["high"] - base["mean"] == pytest.approx(1.96 * 10 * (10 / 9) ** 0.5 / 10 ** 0.5)
    assert result["a"]["vs_baseline"] == {"0": pytest.approx(-10.0), "1": pytest.approx(-10.0)}
    assert "| return | mean |" in (cartpole / "table.md").read_text()
    metrics = (cartpole / "runs" / "a_s1" / "metrics.jsonl").read_text().splitlines()
    assert json.loads(metrics[-1])["eval/mean_return"] == pytest.approx(140.0)
