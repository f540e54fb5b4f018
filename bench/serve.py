"""The web page's latency figures: the first engine move of a connect4 game at 400 simulations
with the default 5x64 net (fresh weights), from the click to the engine's disc on the page, and
the analysis updates per second while a search runs; and with --load, the engine move beside
open-ended analyses of other pages.

The browser tests measure the first two in Debian's headless Chromium and print them
(tests/selfplay/test_serve_browser.py); this script runs those two tests --repeats times, each
time in a fresh server and browser, and reads the printed figures. The tests assert nothing
about the figures, since timed assertions do not belong in the test run; the targets are
checked here.

The load case (--load) starts one ``zeroplay serve`` (pure MCTS, --max-sims LOAD_MAX_SIMS so
that no analysis reaches its cap while the case runs), opens N WebSocket
connections that each analyse the empty connect4 board until stopped, then asks a further
connection for engine moves at 400 simulations (--repeats of them, a second apart) while the
analyses run, for N = 0, 2, 8. It prints the move's latency (from the request to the
``engine_move`` message) and the analyses' simulations per second, all N together, while the
moves ran; the target is every move within max(2 s, 3x the median move at N = 0) at N = 8.

Usage: python bench/serve.py [--repeats 3] [--load [--analyses 0 2 8]]
The last line is one JSON object: every run's figures and their medians.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import statistics
import subprocess
import sys
import threading
import time
import urllib.request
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


# --- the load case ----------------------------------------------------------------------------

MOVE_SIMULATIONS = 400
LOAD_MAX_SIMS = 1_000_000


class Analysis:
    """One connection analysing the empty connect4 board until stopped; a thread keeps its
    latest simulation count."""

    def __init__(self, url: str, seed: int):
        from websockets.sync.client import connect

        self.socket = connect(url).__enter__()
        self.simulations = 0
        self.first = threading.Event()
        self.socket.send(json.dumps({"type": "analyse", "id": 1, "game": "connect4",
                                     "actions": [], "agent": "mcts", "sims": None,
                                     "seed": seed}))
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        try:
            for text in self.socket:
                message = json.loads(text)
                if "simulations" in message:
                    self.simulations = message["simulations"]
                self.first.set()
        except Exception:  # the connection closed under the reader
            self.first.set()

    def close(self) -> None:
        self.socket.send(json.dumps({"type": "stop"}))
        self.socket.close()


def engine_move(socket, request_id: int, timeout: float) -> float | None:
    """Seconds from an engine-move request to its ``engine_move`` message (None: timed out)."""
    start = time.monotonic()
    socket.send(json.dumps({"type": "engine_move", "id": request_id, "game": "connect4",
                            "actions": [3], "agent": "mcts", "sims": MOVE_SIMULATIONS,
                            "seed": request_id}))
    while time.monotonic() - start < timeout:
        try:
            message = json.loads(socket.recv(timeout=timeout - (time.monotonic() - start)))
        except TimeoutError:
            break
        if message.get("type") == "engine_move" and message.get("id") == request_id:
            return time.monotonic() - start
    return None


def load_case(url: str, analyses: int, repeats: int, timeout: float) -> dict:
    from websockets.sync.client import connect

    pages = [Analysis(url, seed) for seed in range(analyses)]
    for page in pages:  # each has started (or says it waits); none need be running
        page.first.wait(10)
    time.sleep(1.0)
    latencies = []
    with connect(url) as mover:
        before = sum(page.simulations for page in pages)
        start = time.monotonic()
        for repeat in range(repeats):
            if repeat:
                time.sleep(1.0)  # the analyses run again between moves
            latencies.append(engine_move(mover, 100 + repeat, timeout))
            if latencies[-1] is None:
                break
        seconds = time.monotonic() - start
        after = sum(page.simulations for page in pages)
    for page in pages:
        page.close()
    done = [s for s in latencies if s is not None]
    return {"analyses": analyses, "move_s": latencies,
            "move_max_s": max(done) if len(done) == len(latencies) else None,
            "analysis_sims_per_s": round((after - before) / seconds, 1)}


def run_load(counts: list[int], repeats: int, timeout: float) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "selfplay.cli", "serve", "--port", str(port),
                               "--max-sims", str(LOAD_MAX_SIMS)],
                              cwd=ROOT, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/api/catalog", timeout=1)
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise SystemExit("zeroplay serve did not start")
                time.sleep(0.2)
        cases = []
        for count in counts:
            cases.append(load_case(f"ws://127.0.0.1:{port}/ws", count, repeats, timeout))
            case = cases[-1]
            shown = ", ".join("timed out" if s is None else f"{s:.3f}" for s in case["move_s"])
            print(f"N = {count}: engine move at {MOVE_SIMULATIONS} simulations {shown} s; "
                  f"analyses {case['analysis_sims_per_s']:.0f} sims/s", flush=True)
    finally:
        server.terminate()
        server.wait(30)
    alone = next((statistics.median(c["move_s"]) for c in cases if c["analyses"] == 0), None)
    busiest = max(cases, key=lambda c: c["analyses"])
    if alone is not None and busiest["analyses"] > 0:
        bound = max(2.0, 3 * alone)
        took = busiest["move_max_s"]
        met = took is not None and took <= bound
        print(f"N = {busiest['analyses']}: slowest move "
              f"{'timed out' if took is None else f'{took:.3f} s'} (target <= {bound:.2f} s: "
              f"{'met' if met else 'missed'})")
    print(json.dumps({"cases": cases}))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--load", action="store_true",
                        help="the engine move beside N open analyses of other connections")
    parser.add_argument("--analyses", type=int, nargs="+", default=[0, 2, 8], metavar="N")
    parser.add_argument("--move-timeout", type=float, default=300.0,
                        help="seconds to wait for one engine move before calling it missed")
    args = parser.parse_args()
    if args.load:
        run_load(args.analyses, args.repeats, args.move_timeout)
        return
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
