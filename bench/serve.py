"""The web page's latency figures: the first engine move of a connect4 game at 400 simulations
with the default 5x64 net (fresh weights), from the click to the engine's disc on the page, and
the analysis updates per second while a search runs.

The browser tests measure both in Debian's headless Chromium and print them
(tests/selfplay/test_serve_browser.py); this script runs those two tests --repeats times, each
time in a fresh server and browser, and reads the printed figures. The tests assert nothing
about the figures, since timed assertions do not belong in the test run; the targets are
checked here.

Usage: python bench/serve.py [--repeats 3]
The last line is one JSON object: every run's figures and their medians.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ["tests/selfplay/test_serve_browser.py::test_a_connect4_click_gets_a_legal_engine_move",
         "tests/selfplay/test_serve_browser.py::test_analysis_updates_while_a_search_runs"]
TARGETS = {"engine_move_s": ("<", 1.0), "page_clock_s": None, "updates_per_s": (">=", 5.0)}
PATTERNS = {
    "engine_move_s": r"first engine move at 400 simulations \(default net\): ([0-9.]+) s measured",
    "page_clock_s": r"measured by the test from the click, ([0-9.]+) s by the page",
    "updates_per_s": r"analysis updates in the browser: ([0-9.]+) per second",
}


def one_run() -> dict:
    answer = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider",
                             *TESTS], capture_output=True, text=True, cwd=ROOT)
    if answer.returncode != 0:
        raise SystemExit(f"the browser tests failed (exit {answer.returncode}):\n"
                         f"{answer.stdout[-4000:]}{answer.stderr[-2000:]}")
    figures = {}
    for name, pattern in PATTERNS.items():
        found = re.search(pattern, answer.stdout)
        if found is None:
            raise SystemExit(f"no '{name}' figure in the tests' output:\n{answer.stdout[-4000:]}")
        figures[name] = float(found.group(1))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    runs = []
    for repeat in range(args.repeats):
        runs.append(one_run())
        print(f"run {repeat + 1}: " + ", ".join(f"{k} {v:.3f}" for k, v in runs[-1].items()),
              flush=True)
    medians = {name: statistics.median(run[name] for run in runs) for name in PATTERNS}
    for name, median in medians.items():
        values = [run[name] for run in runs]
        target = TARGETS[name]
        verdict = ""
        if target is not None:
            sign, bound = target
            met = median < bound if sign == "<" else median >= bound
            verdict = f" (target {sign} {bound:g}: {'met' if met else 'missed'})"
        print(f"{name}: median {median:.3f}, range {min(values):.3f}-{max(values):.3f}{verdict}")
    print(json.dumps({"runs": runs, "medians": medians}))


if __name__ == "__main__":
    main()
