"""The MinAtar table: each game's final checkpoint, learned model against the real emulator, beside
the MinAtar paper's baselines at 5M frames; and a plot of self-play return against frames.

Reads the reports ``bench/single_player.py`` prints as its last line (a log file whose last JSON
line is one, or the JSON itself), one per game and algorithm, e.g. for the issue's hour each:

    python bench/single_player.py minatar:breakout --algo muzero --minutes 60 > mz_breakout.log
    python bench/single_player.py minatar:breakout --algo alphazero --minutes 60 > az_breakout.log
    python bench/minatar_table.py mz_*.log az_*.log --plot minatar.png --json table.json

A markdown table goes to stdout: per game the mean return over the evaluation episodes (+- their
standard deviation) with the search that played them (the report's first ``--search``; the
others beside it), and the frames each run used, the paper's DQN and AC(lambda) scores, and
whether the learned model reaches DQN's. Runs the reports lack leave their cells empty.

Usage: python bench/minatar_table.py REPORT [REPORT ...] [--plot PNG] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

GAMES = ("breakout", "asterix", "freeway", "seaquest", "space_invaders")
# Young & Tian, "MinAtar" (2019), at 5M frames, read from the paper's curves (issue 38's figures).
DQN_5M = {"breakout": 10.0, "asterix": 17.0, "freeway": 50.0, "seaquest": 20.0,
          "space_invaders": 43.0}
AC_LAMBDA_5M = {"breakout": 17.5, "asterix": 19.0, "freeway": 47.5, "seaquest": 16.0,
                "space_invaders": 185.0}
ALGOS = ("muzero", "alphazero")  # learned model, real emulator
TRAINED = re.compile(r"trained minatar:\S+: .*?, (\d+) positions in ")  # the run's summary line


def read_report(path: Path) -> dict:
    """The last JSON object line of ``path`` (a bench/single_player.py log or its report).

    Raises:
        ValueError: no line of the file is a report of a ``minatar:`` game.
    """
    lines = path.read_text(encoding="utf-8").splitlines()
    for line in reversed(lines):
        line = line.strip()
        if not line.startswith("{"):
            continue
        try:
            report = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(report, dict) and str(report.get("game", "")).startswith("minatar:"):
            # The training summary's positions: the frames of a run none of whose episodes
            # ended (so no curve), as AlphaZero's Freeway hour: 64 games of 2,500 moves.
            for summary in lines:
                found = TRAINED.match(summary.strip())
                if found:
                    report.setdefault("positions", int(found.group(1)))
            return report
    raise ValueError(f"{path}: expected a bench/single_player.py report of a minatar: game "
                     "(its last JSON line), found none")


def final_frames(report: dict) -> int | None:
    """The environment frames of the run: the last point of its curve, else the positions its
    training summary gives (one per frame in a single-player game), else None."""
    curve = report.get("curve") or []
    if curve:
        return int(curve[-1]["frames"])
    return report.get("positions")


def table(reports: list[dict]) -> tuple[list[dict], str]:
    """One row per game (in the paper's order) from the reports, and the markdown table.

    Raises:
        ValueError: two reports for the same game and algorithm, or an algorithm not in ALGOS.
    """
    cells: dict[tuple[str, str], dict] = {}
    for report in reports:
        game, algo = report["game"].split(":", 1)[1], report.get("algo", "muzero")
        if algo not in ALGOS:
            raise ValueError(f"{report['game']}: expected algo in {ALGOS}, got {algo!r}")
        if (game, algo) in cells:
            raise ValueError(f"two reports for {report['game']} with {algo}; give one each")
        cells[game, algo] = report
    rows = []
    for game in GAMES:
        row = {"game": game, "dqn_5m": DQN_5M[game], "ac_lambda_5m": AC_LAMBDA_5M[game]}
        for algo in ALGOS:
            report = cells.get((game, algo))
            row[algo] = None if report is None else {
                "mean_return": report["mean_return"], "std_return": report["std_return"],
                "episodes": len(report.get("returns", [])), "frames": final_frames(report),
                # the player's search (reports before --search were PUCT's), then the others
                "search": report.get("search", "puct"),
                "other_searches": {search: {"mean_return": each["mean_return"],
                                            "std_return": each["std_return"]}
                                   for search, each in report.get("by_search", {}).items()
                                   if search != report.get("search", "puct")}}
        mean = row["muzero"]["mean_return"] if row["muzero"] else None
        row["muzero_at_or_above_dqn"] = None if mean is None else mean >= DQN_5M[game]
        rows.append(row)

    def score(cell):
        return "" if cell is None else f"{cell['mean_return']:.1f} +- {cell['std_return']:.1f}"

    def searches(cell):
        if cell is None:
            return "", ""
        others = "; ".join(f"{search} {score(each)}"
                           for search, each in cell["other_searches"].items())
        return cell["search"], others

    def frames(cell):
        return "" if cell is None or cell["frames"] is None else f"{cell['frames'] / 1e3:,.0f}k"

    lines = ["| game | MuZero (learned model) | its search | the same checkpoint, other searches "
             "| frames | AlphaZero (real emulator) | frames | DQN 5M | AC(lambda) 5M | "
             "MuZero >= DQN |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        verdict = {None: "", True: "yes", False: "no"}[row["muzero_at_or_above_dqn"]]
        search, others = searches(row["muzero"])
        lines.append(f"| {row['game']} | {score(row['muzero'])} | {search} | {others} | "
                     f"{frames(row['muzero'])} | "
                     f"{score(row['alphazero'])} | {frames(row['alphazero'])} | "
                     f"{row['dqn_5m']:g} | {row['ac_lambda_5m']:g} | {verdict} |")
    measured = [r for r in rows if r["muzero_at_or_above_dqn"] is not None]
    lines.append("")
    lines.append(f"MuZero at or above DQN's 5M-frame score: "
                 f"{sum(r['muzero_at_or_above_dqn'] for r in measured)} of {len(measured)} games "
                 f"measured (target: 3 of 5)")
    return rows, "\n".join(lines)


def plot(reports: list[dict], path: str) -> None:
    """Self-play return against frames, one panel per game, a line per algorithm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    figure, axes = plt.subplots(1, len(GAMES), figsize=(3.2 * len(GAMES), 3.0))
    for axis, game in zip(axes, GAMES):
        for report in reports:
            if report["game"] != f"minatar:{game}" or not report.get("curve"):
                continue
            curve, algo = report["curve"], report.get("algo", "muzero")
            # One colour per algorithm in every panel, whichever of them a panel has.
            axis.plot([r["frames"] for r in curve], [r["return"] for r in curve], label=algo,
                      color=f"C{ALGOS.index(algo) if algo in ALGOS else len(ALGOS)}")
        axis.axhline(DQN_5M[game], color="gray", linestyle="--", linewidth=0.8, label="DQN 5M")
        axis.set_title(game)
        axis.set_xlabel("frames (millions)")
        axis.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1e6:.1f}"))
    axes[0].set_ylabel("self-play return")
    for axis in axes:  # each panel names its lines (the real emulator's rows come game by game)
        axis.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=100)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path)
    parser.add_argument("--plot", default=None, help="PNG of return against frames per game")
    parser.add_argument("--json", default=None, help="write the rows as JSON here")
    args = parser.parse_args(argv)
    try:
        reports = [read_report(p) for p in args.reports]
        rows, markdown = table(reports)
    except (OSError, ValueError) as e:
        print(f"minatar_table: {e}", file=sys.stderr)
        return 2
    print(markdown)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    if args.plot:
        plot(reports, args.plot)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
