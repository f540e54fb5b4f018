"""Learning efficiency by measurement: train several configs for N minutes each (on several
seeds), score their checkpoints over time, and write a table (markdown and JSON) and a plot of
each measure against wall time per config. The measures are `zeroplay eval`'s: connect4's
mistake rates on the Pons sets; tic-tac-toe's non-optimal moves over every reachable position
and losses in 200 games against a perfect player; a single-player game's mean return over
``--episodes`` episodes.

    python bench/sweep.py --out bench/results/sweep_c4 --minutes 15 --seeds 0 1 \\
        --config base= --config mix50=learner.value_target_mix=0.5 \\
        --config pcr=selfplay.full_search_fraction=0.25,selfplay.fast_simulations=8

Each config is ``NAME=KEY=VALUE,KEY=VALUE`` (``--set`` overrides of `zeroplay train`; an empty
list is the game's default config); ``--algo muzero`` trains every run with MuZero (its default
config under the overrides; one algorithm per folder) and scores its checkpoints the same way. Runs go to ``OUT/runs/NAME_sSEED`` with every checkpoint
kept (``run.keep_checkpoints=0``); the sweep's state is ``OUT/sweep.json``, written after every
step, so a sweep stopped anywhere (a session's end) continues where it was when started again
with the same arguments: a run cut short resumes from its newest checkpoint (``--resume``) for
the minutes it still owes, and checkpoints already scored are not scored again. One sweep at a
time holds a folder (``OUT/sweep.lock``); ``--report-only`` only reads it, so it can run beside
a sweep.

A budget of ``--steps`` instead of ``--minutes`` trains every run to the same number of
training steps (the cosine learning rate anneals over them), with marks every
``--score-every-steps`` and the plot against steps: the screen for a machine whose speed moves
between runs (an hour of the same config on the same kind of machine reaches very different
step counts on different days; docs/benchmarks.md#learner), where wall-time budgets compare
machines more than configs. The table still gives each run's minutes, so a config's cost in
wall time stays visible.

Scores: checkpoint by checkpoint at the wall-time marks ``--score-every`` apart (the first
checkpoint at or after each mark, and the last one), ``zeroplay eval`` at ``--sims`` simulations
(eval's default for the game unless given), connect4 on the first ``--positions`` positions of
every set. Each rate comes with its 95% Wilson interval, a return with the 95% normal interval
of its episodes; a config's row gives the mean over seeds and each seed's rates, so configs are
compared on seeds, not on one run's noise.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from selfplay.commands.evaluate import BENCHMARKS  # noqa: E402

PONS = [str(path) for path in BENCHMARKS["pons"]]  # the six sets that ship with zeroplay
SET_NAMES = {"begin_easy": "BE", "middle_easy": "ME", "end_easy": "EE",
             "begin_medium": "BM", "middle_medium": "MM", "begin_hard": "BH"}
ORDER = ["BE", "ME", "EE", "BM", "MM", "BH"]
_ZEROPLAY = Path(sys.executable).with_name("zeroplay")
ZEROPLAY = [str(_ZEROPLAY)] if _ZEROPLAY.exists() else [sys.executable, "-m", "selfplay.cli"]


def set_name(path: str) -> str:
    stem = Path(path).stem
    for key, short in SET_NAMES.items():
        if stem.endswith(key):
            return short
    return stem


def wilson(mistakes: int, total: int, z: float = 1.96) -> tuple[float, float]:
    """95% Wilson score interval of a rate (a rate of 0 still has an upper bound)."""
    if total == 0:
        return 0.0, 1.0
    p = mistakes / total
    centre = (p + z * z / (2 * total)) / (1 + z * z / total)
    half = z * math.sqrt(p * (1 - p) / total + z * z / (4 * total * total)) / (1 + z * z / total)
    return max(0.0, centre - half), min(1.0, centre + half)


def parse_config(text: str) -> tuple[str, list[str]]:
    name, _, overrides = text.partition("=")
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise SystemExit(f"--config must be NAME=KEY=VALUE,...; got {text!r}")
    return name, [o for o in overrides.split(",") if o]


# --- state ----------------------------------------------------------------------------------

def load_state(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {"runs": {}}


@contextlib.contextmanager
def sweep_lock(out: Path):
    """Holds ``OUT/sweep.lock`` for a sweep's whole run: its state is one file that each sweep
    rewrites from its own copy, so a second sweep on the same folder would undo the first's
    scores. The lock goes with the process, however it ends."""
    with open(out / "sweep.lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SystemExit(f"another sweep is running on {out} (it holds {out / 'sweep.lock'});"
                             f" wait for it, or use --report-only, or another --out") from None
        yield


def save_state(path: Path, state: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(state, indent=1))
    os.replace(tmp, path)


def checkpoints(run_dir: Path) -> list[tuple[Path, int, float]]:
    """(path, step, elapsed seconds) of the run's checkpoints, oldest first."""
    found = []
    for path in sorted(run_dir.glob("ckpt_*.pt")):
        try:
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
        except Exception:  # noqa: BLE001 - a checkpoint being written, or cut short
            continue
        found.append((path, int(ckpt["step"]), float(ckpt["extra"].get("elapsed_seconds", 0.0))))
    return sorted(found, key=lambda item: item[1])


# --- training and scoring -------------------------------------------------------------------

def train(args, run_dir: Path, overrides: list[str], seed: int) -> None:
    """Trains until the run's newest checkpoint is ``args.minutes`` old, or at ``args.steps``
    steps (resuming if needed)."""
    while True:
        done = checkpoints(run_dir)
        if args.steps is not None:
            owed = args.steps - (done[-1][1] if done else 0)
            if done and owed <= 0:
                return
            budget = ["--steps", str(owed)]
        else:
            owed = args.minutes - (done[-1][2] if done else 0.0) / 60.0
            if done and owed < 0.5:  # within the final checkpoint's reserve
                return
            budget = ["--minutes", f"{owed:.2f}"]
        command = [*ZEROPLAY, "train", args.game, "--algo", args.algo, *budget, "--run-dir",
                   str(run_dir), "--set", f"run.seed={seed}", "--set", "run.keep_checkpoints=0"]
        for override in overrides:
            command += ["--set", override]
        if done:
            command.append("--resume")
        print(f"  train: {' '.join(command[len(ZEROPLAY):])}", flush=True)
        with open(run_dir.parent / f"{run_dir.name}.log", "a") as log:
            code = subprocess.call(command, stdout=log, stderr=subprocess.STDOUT)
        if code != 0:
            raise SystemExit(f"training {run_dir} failed with exit code {code}; see its .log")
        if not done:
            continue  # the first call made checkpoints: check what it reached
        return


def marks_to_score(args, done: list[tuple[Path, int, float]]) -> list[tuple[Path, int, float]]:
    """The first checkpoint at or after each ``--score-every`` mark (in steps under
    ``--steps``), and the last."""
    chosen = []
    axis, every = ((1, args.score_every_steps) if args.steps is not None
                   else (2, args.score_every * 60.0))
    mark = every
    for item in done[1:]:  # the first (step 0) is the untrained net
        if item[axis] >= mark:
            chosen.append(item)
            while mark <= item[axis]:
                mark += every
    if done and (not chosen or chosen[-1] != done[-1]):
        chosen.append(done[-1])
    if args.score_untrained and done:
        chosen.insert(0, done[0])
    return chosen


def subset(args, out: Path) -> list[str]:
    """The benchmark files cut to their first ``--positions`` lines (kept in OUT/sets)."""
    if args.positions is None:
        return args.benchmark
    folder = out / f"sets_{args.positions}"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for path in args.benchmark:
        target = folder / Path(path).name
        if not target.exists():
            lines = [line for line in Path(path).read_text().split("\n") if line.strip()]
            target.write_text("\n".join(lines[: args.positions]) + "\n")
        paths.append(str(target))
    return paths


TICTACTOE = ["non-optimal", "losses"]  # tic-tac-toe's measures, as rates (count, of how many)
RETURN = "return"  # a single-player game's measure


def columns(game: str) -> list[str]:
    """The measures a game's checkpoints are scored on, in the table's order: the six Pons sets
    (connect4), the non-optimal moves and the losses against perfect play (tic-tac-toe), or
    the mean episode return (single-player games)."""
    if game == "tictactoe":
        return TICTACTOE
    if game == "connect4":
        return ORDER
    return [RETURN]


def eval_command(args, checkpoint: Path) -> list[str]:
    command = [*ZEROPLAY, "eval", args.game, "--checkpoint", str(checkpoint), "--json"]
    return command + (["--sims", str(args.sims)] if args.sims is not None else [])


def score(args, checkpoint: Path, sets: list[str]) -> dict:
    """One checkpoint's measures (``zeroplay eval``): name -> [count, of how many] for a rate
    (lower is better), or {"mean", "std", "n"} for the episode return (higher is better)."""
    command = eval_command(args, checkpoint)
    kind = columns(args.game)
    if kind is ORDER:
        command += ["--benchmark", *sets]
    elif kind is not TICTACTOE:
        command += ["--episodes", str(args.episodes)]
    started = time.time()
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"eval of {checkpoint} failed: {done.stderr.strip()[-400:]}")
    out = json.loads(done.stdout)
    if kind is ORDER:
        result = {set_name(row["file"]): [row["mistakes"], row["positions"]] for row in out}
    elif kind is TICTACTOE:
        result = {"non-optimal": [out["non_optimal"], out["positions"]],
                  "losses": [out["losses"], out["games"]]}
    else:
        result = {RETURN: {"mean": out["mean_return"], "std": out["std_return"],
                           "n": out["episodes"]}}
    print(f"  scored {checkpoint.name} in {time.time() - started:.0f} s: "
          + " ".join(f"{k} {display(v):.1f}" for k, v in result.items()), flush=True)
    return result


def display(value) -> float:
    """A measure as the table shows it: a rate in %, a return as it is."""
    if isinstance(value, dict):
        return value["mean"]
    count, total = value
    return 100 * count / total if total else float("nan")


def pooled_return(values: list[dict]) -> tuple[float, float, float]:
    """(mean, low, high) of the episodes of several runs together: the mean of all their
    episodes and its 95% normal interval."""
    n = sum(v["n"] for v in values)
    mean = sum(v["mean"] * v["n"] for v in values) / n
    # E[x^2] from each run's mean and (population) std, then the pooled sample variance.
    square = sum((v["std"] ** 2 + v["mean"] ** 2) * v["n"] for v in values) / n
    var = max(square - mean * mean, 0.0) * n / max(n - 1, 1)
    half = 1.96 * math.sqrt(var / n)
    return mean, mean - half, mean + half


def log_score(run_dir: Path, path: Path, scored: dict) -> None:
    """The checkpoint's measures as a line of the run's metrics.jsonl (``step``, ``time`` of the
    checkpoint file, ``eval/pons_<set>_mistake_rate``, ``eval/tictactoe_<measure>_rate`` or
    ``eval/mean_return``), beside the run's own curves; `zeroplay serve`'s Training view plots
    the Pons rates."""
    measures = {}
    for key, value in scored["sets"].items():
        if isinstance(value, dict):
            measures["eval/mean_return"] = value["mean"]
        elif value[1]:
            name = (f"pons_{key}_mistake_rate" if key in ORDER
                    else f"tictactoe_{key.replace('-', '_')}_rate")
            measures[f"eval/{name}"] = value[0] / value[1]
    line = {"step": scored["step"], "time": path.stat().st_mtime, **measures}
    with open(run_dir / "metrics.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")


# --- report ---------------------------------------------------------------------------------

def final_scores(state: dict, name: str) -> list[dict]:
    """Each seed's last scored checkpoint of config ``name``."""
    finals = []
    for run in state["runs"].values():
        if run["config"] == name and run["scores"]:
            last = max(run["scores"].values(), key=lambda s: s["seconds"])
            finals.append({"seed": run["seed"], **last})
    return sorted(finals, key=lambda s: s["seed"])


def seed_mean(final: dict) -> float:
    """One run's summary: its mean rate (%) over the measures it was scored on, or its mean
    return."""
    shown = [display(v) for v in final["sets"].values()]
    shown = [v for v in shown if not math.isnan(v)]
    return sum(shown) / max(len(shown), 1)


def pooled_cell(key: str, finals: list[dict]):
    """(the pooled measure, its table cell, its value) of one column over a config's seeds: a
    rate's pooled counts with their 95% Wilson interval, or the return of all the episodes with
    its 95% normal interval."""
    values = [f["sets"][key] for f in finals if key in f["sets"]]
    if values and isinstance(values[0], dict):
        mean, low, high = pooled_return(values)
        return ({"mean": mean, "low": low, "high": high, "n": sum(v["n"] for v in values)},
                f"{mean:.1f} [{low:.1f}, {high:.1f}]", mean)
    m, t = sum(v[0] for v in values), sum(v[1] for v in values)
    if not t:
        return (m, t), "-", None
    low, high = wilson(m, t)
    return (m, t), f"{100 * m / t:.1f} [{100 * low:.1f}, {100 * high:.1f}]", 100 * m / t


def report(args, state: dict, out: Path) -> None:
    configs = {run["config"]: run["overrides"] for run in state["runs"].values()}
    budget = f"{args.steps} steps" if args.steps is not None else f"{args.minutes:g} min"
    keys = columns(args.game)
    returns = keys == [RETURN]
    sims = f"{args.sims} simulations" if args.sims is not None else "eval's default simulations"
    scored_on = (f"{args.episodes} episodes per checkpoint" if returns
                 else "every reachable position and 200 games against perfect play"
                 if keys is TICTACTOE else f"{args.positions or 'all'} positions per set")
    what = ("Mean returns" if returns else
            "Non-optimal moves and losses against perfect play (%)" if keys is TICTACTOE
            else "Mistake rates (%)")
    better = "positive: a higher return" if returns else "negative: fewer mistakes"
    lines = [f"# Sweep: {args.game} ({state.get('algo', 'alphazero')}), {budget} per run, "
             f"{sims}, {scored_on}", "",
             f"{what} of each run's last checkpoint; a config's first line pools its seeds "
             "(with a 95% interval), then one line per seed.", "",
             f"The last column is the mean's difference from `{args.baseline}` on the same seed "
             f"({better}); seed-to-seed spread, not the intervals, is what decides.",
             "",
             "| config | seed | minutes | steps | " + " | ".join(keys)
             + f" | mean | vs {args.baseline} |",
             "|---|---|---|---|" + "---|" * (len(keys) + 2)]
    base_means = {f["seed"]: seed_mean(f) for f in final_scores(state, args.baseline)}
    table = {}
    for name, overrides in configs.items():
        finals = final_scores(state, name)
        if not finals:
            continue
        pooled, cells, rates = {}, [], {}
        for key in keys:
            pooled[key], cell, value = pooled_cell(key, finals)
            cells.append(cell)
            if value is not None:
                rates[key] = value
        mean = sum(rates.values()) / max(len(rates), 1)
        label = f"{name} (`{', '.join(overrides) or 'default'}`)"
        deltas = {f["seed"]: seed_mean(f) - base_means[f["seed"]] for f in finals
                  if f["seed"] in base_means and name != args.baseline}
        overall = (f"{sum(deltas.values()) / len(deltas):+.2f}" if deltas else "")
        lines.append(f"| **{label}** | all {len(finals)} | "
                     f"{sum(f['seconds'] for f in finals) / 60 / len(finals):.0f} | "
                     f"{sum(f['step'] for f in finals) // len(finals)} | " + " | ".join(cells)
                     + f" | **{mean:.2f}** | {overall} |")
        for f in finals:
            seed_values = [display(f["sets"][k]) if k in f["sets"] else float("nan")
                           for k in keys]
            delta = f"{deltas[f['seed']]:+.2f}" if f["seed"] in deltas else ""
            lines.append(f"| | {f['seed']} | {f['seconds'] / 60:.0f} | {f['step']} | "
                         + " | ".join(f"{r:.1f}" for r in seed_values)
                         + f" | {seed_mean(f):.2f} | {delta} |")
        table[name] = {"overrides": overrides, "pooled": pooled, "rates": rates, "mean": mean,
                       "seeds": finals, "vs_baseline": deltas}
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "table.json").write_text(json.dumps(table, indent=1))
    print("\n".join(lines))
    plot(state, out, keys, by_steps=args.steps is not None)


def plot(state: dict, out: Path, keys: list[str] = ORDER, by_steps: bool = False) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(no matplotlib: no plot; pip install matplotlib)")
        return
    rows, cols = (2, 3) if len(keys) > 3 else (1, len(keys))
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 3.5 * rows), sharex=True,
                             squeeze=False)
    colours = {}
    for run in sorted(state["runs"].values(), key=lambda r: (r["config"], r["seed"])):
        colour = colours.setdefault(run["config"], f"C{len(colours)}")
        scores = sorted(run["scores"].values(), key=lambda s: s["seconds"])
        for ax, key in zip(axes.flat, keys):
            points = [(s["step"] if by_steps else s["seconds"] / 60, display(s["sets"][key]))
                      for s in scores if key in s["sets"]]
            if points:
                ax.plot(*zip(*points), "o-", color=colour, alpha=0.8, ms=3,
                        label=run["config"] if run["seed"] == min(
                            r["seed"] for r in state["runs"].values()
                            if r["config"] == run["config"]) else None)
    for ax, key in zip(axes.flat, keys):
        ax.set_title(key)
        ax.set_ylabel("mean return" if key == RETURN else "%")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("training steps" if by_steps else "wall minutes")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    measure = "return" if keys == [RETURN] else "mistakes"
    path = out / f"{measure}_vs_{'steps' if by_steps else 'minutes'}.png"
    fig.savefig(path, dpi=90)
    print(f"plot: {path}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--game", default="connect4")
    parser.add_argument("--algo", choices=("alphazero", "muzero"), default="alphazero",
                        help="every run's algorithm (`zeroplay train --algo`), its default "
                             "config under the --config overrides")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=float, default=15.0, help="wall minutes per run")
    budget.add_argument("--steps", type=int, default=None,
                        help="training steps per run instead of minutes")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--config", action="append", default=[], metavar="NAME=OVERRIDES")
    parser.add_argument("--sims", type=int, default=None,
                        help="simulations per move when scoring (default eval's: connect4 600, "
                             "tictactoe 16, episodes 50)")
    parser.add_argument("--episodes", type=int, default=20,
                        help="single-player games: episodes per scored checkpoint")
    parser.add_argument("--positions", type=int, default=None,
                        help="positions per set (the first N; default all)")
    parser.add_argument("--score-every", type=float, default=5.0, metavar="MINUTES")
    parser.add_argument("--score-every-steps", type=int, default=None, metavar="STEPS",
                        help="with --steps: the marks' spacing (default a quarter of --steps)")
    parser.add_argument("--score-untrained", action="store_true")
    parser.add_argument("--benchmark", nargs="+", default=PONS)
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--baseline", default="base",
                        help="the config others are compared with, seed by seed")
    args = parser.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    if args.score_every_steps is not None and args.steps is None:
        parser.error("--score-every-steps needs --steps (wall-time marks: --score-every)")
    if args.score_every_steps is None and args.steps is not None:
        args.score_every_steps = max(args.steps // 4, 1)
    configs = [parse_config(c) for c in args.config] or [("base", [])]
    args.out.mkdir(parents=True, exist_ok=True)
    if args.report_only:  # reads the state, never writes it: safe beside a running sweep
        return sweep(args, configs)
    with sweep_lock(args.out):
        return sweep(args, configs)


def sweep(args, configs: list[tuple[str, list[str]]]) -> int:
    state_path = args.out / "sweep.json"
    state = load_state(state_path)
    unit = "steps" if args.steps is not None else "minutes"
    if state.setdefault("budget", unit) != unit and not args.report_only:
        raise SystemExit(f"{args.out} holds a sweep budgeted in {state['budget']}, now {unit}: "
                         f"use --{state['budget']} or another --out")
    # A folder written before --algo held AlphaZero runs.
    if state.setdefault("algo", args.algo if not state["runs"] else "alphazero") != args.algo \
            and not args.report_only:
        raise SystemExit(f"{args.out} holds a sweep of {state['algo']} runs, now {args.algo}: "
                         f"use --algo {state['algo']} or another --out")
    sets = subset(args, args.out)
    for name, overrides in configs:
        for seed in args.seeds:
            key = f"{name}_s{seed}"
            run = state["runs"].setdefault(key, {"config": name, "overrides": overrides,
                                                 "seed": seed, "scores": {}})
            if run["overrides"] != overrides:
                raise SystemExit(f"{key} was run with {run['overrides']}, now {overrides}: "
                                 f"use another name or another --out")
            if args.report_only:
                continue
            save_state(state_path, state)
            run_dir = args.out / "runs" / key
            run_dir.mkdir(parents=True, exist_ok=True)
            print(f"{key}: {', '.join(overrides) or 'default config'}", flush=True)
            train(args, run_dir, overrides, seed)
            for path, step, seconds in marks_to_score(args, checkpoints(run_dir)):
                if path.name not in run["scores"]:
                    run["scores"][path.name] = {"step": step, "seconds": seconds,
                                                "sets": score(args, path, sets)}
                    save_state(state_path, state)
                logged = run.setdefault("logged", [])
                if path.name not in logged:
                    log_score(run_dir, path, run["scores"][path.name])
                    logged.append(path.name)
                    save_state(state_path, state)
    report(args, state, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
