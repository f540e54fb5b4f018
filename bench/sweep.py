"""Learning efficiency by measurement: train several configs for N minutes each (on several
seeds), score their checkpoints over time on the Pons connect4 sets, and write a table
(markdown and JSON) and a plot of mistake rate against wall time per config.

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
on the first ``--positions`` positions of every set. Each rate comes with its 95% Wilson
interval; a config's row gives the mean over seeds and each seed's rates, so configs are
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


def score(args, checkpoint: Path, sets: list[str]) -> dict:
    command = [*ZEROPLAY, "eval", args.game, "--checkpoint", str(checkpoint), "--sims",
               str(args.sims), "--json", "--benchmark", *sets]
    started = time.time()
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"eval of {checkpoint} failed: {done.stderr.strip()[-400:]}")
    rows = json.loads(done.stdout)
    result = {set_name(row["file"]): [row["mistakes"], row["positions"]] for row in rows}
    print(f"  scored {checkpoint.name} in {time.time() - started:.0f} s: "
          + " ".join(f"{k} {100 * m / t:.1f}" for k, (m, t) in result.items()), flush=True)
    return result


def log_score(run_dir: Path, path: Path, scored: dict) -> None:
    """The checkpoint's mistake rates as a line of the run's metrics.jsonl (``step``, ``time``
    of the checkpoint file, ``eval/pons_<set>_mistake_rate``), where `zeroplay serve`'s
    Training view plots them beside the run's own curves."""
    line = {"step": scored["step"], "time": path.stat().st_mtime,
            **{f"eval/pons_{key}_mistake_rate": m / t
               for key, (m, t) in scored["sets"].items() if t}}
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
    """One run's mean mistake rate (%) over the sets it was scored on."""
    rates = [100 * m / t for m, t in final["sets"].values() if t]
    return sum(rates) / max(len(rates), 1)


def report(args, state: dict, out: Path) -> None:
    configs = {run["config"]: run["overrides"] for run in state["runs"].values()}
    budget = f"{args.steps} steps" if args.steps is not None else f"{args.minutes:g} min"
    lines = [f"# Sweep: {args.game} ({state.get('algo', 'alphazero')}), {budget} per run, "
             f"{args.sims} simulations, "
             f"{args.positions or 'all'} positions per set", "",
             "Mistake rates (%) of each run's last checkpoint; a config's first line is the mean over "
             "its seeds (the 95% interval of the pooled counts), then one line per seed.", "",
             f"The last column is the mean's difference from `{args.baseline}` on the same seed "
             "(negative: fewer mistakes); seed-to-seed spread, not the intervals, is what decides.",
             "",
             "| config | seed | minutes | steps | " + " | ".join(ORDER) + f" | mean | vs {args.baseline} |",
             "|---|---|---|---|" + "---|" * (len(ORDER) + 2)]
    base_means = {f["seed"]: seed_mean(f) for f in final_scores(state, args.baseline)}
    table = {}
    for name, overrides in configs.items():
        finals = final_scores(state, name)
        if not finals:
            continue
        pooled = {}
        for key in ORDER:
            m = sum(f["sets"][key][0] for f in finals if key in f["sets"])
            t = sum(f["sets"][key][1] for f in finals if key in f["sets"])
            pooled[key] = (m, t)
        rates = {k: 100 * m / t for k, (m, t) in pooled.items() if t}
        cells = [f"{rates[k]:.1f} [{100 * wilson(*pooled[k])[0]:.1f}, "
                 f"{100 * wilson(*pooled[k])[1]:.1f}]" if k in rates else "-" for k in ORDER]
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
            seed_rates = [100 * f["sets"][k][0] / f["sets"][k][1] if k in f["sets"] else float("nan")
                          for k in ORDER]
            delta = f"{deltas[f['seed']]:+.2f}" if f["seed"] in deltas else ""
            lines.append(f"| | {f['seed']} | {f['seconds'] / 60:.0f} | {f['step']} | "
                         + " | ".join(f"{r:.1f}" for r in seed_rates)
                         + f" | {seed_mean(f):.2f} | {delta} |")
        table[name] = {"overrides": overrides, "pooled": pooled, "rates": rates, "mean": mean,
                       "seeds": finals, "vs_baseline": deltas}
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "table.json").write_text(json.dumps(table, indent=1))
    print("\n".join(lines))
    plot(state, out, by_steps=args.steps is not None)


def plot(state: dict, out: Path, by_steps: bool = False) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(no matplotlib: no plot; pip install matplotlib)")
        return
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    colours = {}
    for run in sorted(state["runs"].values(), key=lambda r: (r["config"], r["seed"])):
        colour = colours.setdefault(run["config"], f"C{len(colours)}")
        scores = sorted(run["scores"].values(), key=lambda s: s["seconds"])
        for ax, key in zip(axes.flat, ORDER):
            points = [(s["step"] if by_steps else s["seconds"] / 60,
                       100 * s["sets"][key][0] / s["sets"][key][1])
                      for s in scores if key in s["sets"]]
            if points:
                ax.plot(*zip(*points), "o-", color=colour, alpha=0.8, ms=3,
                        label=run["config"] if run["seed"] == min(
                            r["seed"] for r in state["runs"].values()
                            if r["config"] == run["config"]) else None)
    for ax, key in zip(axes.flat, ORDER):
        ax.set_title(key)
        ax.set_ylabel("mistakes (%)")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("training steps" if by_steps else "wall minutes")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    path = out / ("mistakes_vs_steps.png" if by_steps else "mistakes_vs_minutes.png")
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
    parser.add_argument("--sims", type=int, default=600)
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
