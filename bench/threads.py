"""Inference verbs beside a busy core: `zeroplay analyze` of one connect4 position at 400
simulations with a 5x64 checkpoint, on a quiet machine and while a child process keeps one core
busy with a one-thread torch loop, with the CLI's default thread count (1) and with two threads
(torch's default on this machine before the CLI set it), side by side in one run.

The checkpoint is an untrained net of the connect4 default's shape: a forward pass costs the
same whatever the weights. Each figure is the median wall time of --repeats runs of the whole
command, start-up included.

Usage: python bench/threads.py [--repeats 5] [--sims 400]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import games  # noqa: E402
from selfplay.checkpoint import save_checkpoint  # noqa: E402
from selfplay.config import config_to_dict, load_config  # noqa: E402
from selfplay.model_io import build_network, network_spec  # noqa: E402

LOAD = ("import torch\ntorch.set_num_threads(1)\na = torch.randn(512, 512)\n"
        "while True:\n    a = torch.tanh(a @ a)\n")


def make_checkpoint(path: Path) -> Path:
    game = games.make("connect4")
    config = load_config("connect4")
    net = build_network(game, config, seed=0)
    return save_checkpoint(path, model_state=net.state_dict(), config=config_to_dict(config),
                           game="connect4", game_options={}, step=0, network_version=0,
                           network_spec=network_spec(net))


def analyze_seconds(checkpoint: Path, sims: int, threads: int) -> float:
    zeroplay = Path(sys.executable).with_name("zeroplay")
    command = [str(zeroplay)] if zeroplay.exists() else [sys.executable, "-m", "selfplay.cli"]
    start = time.monotonic()
    subprocess.run([*command, "analyze", "connect4", "--checkpoint", str(checkpoint), "--sims",
                    str(sims), "--threads", str(threads)], input="3 4 3\n", text=True,
                   capture_output=True, check=True, timeout=600)
    return time.monotonic() - start


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sims", type=int, default=400)
    args = parser.parse_args()
    checkpoint = make_checkpoint(Path(tempfile.mkdtemp(prefix="zeroplay-threads-")) / "c4.pt")
    analyze_seconds(checkpoint, args.sims, 1)  # warm the file cache and numba's cache
    times: dict[str, list[float]] = {}
    for _ in range(args.repeats):  # conditions interleaved, so drifts in load hit them alike
        for threads in (1, 2):
            times.setdefault(f"quiet, {threads} thread(s)", []).append(
                analyze_seconds(checkpoint, args.sims, threads))
            load = subprocess.Popen([sys.executable, "-c", LOAD])
            try:
                time.sleep(1.0)  # let the load start
                times.setdefault(f"one core busy, {threads} thread(s)", []).append(
                    analyze_seconds(checkpoint, args.sims, threads))
            finally:
                load.kill()
                load.wait()
    medians = {name: statistics.median(values) for name, values in times.items()}
    for name, value in medians.items():
        print(f"{name:<28} {value:6.2f} s  (runs: {', '.join(f'{v:.2f}' for v in times[name])})")
    for threads in (1, 2):
        ratio = medians[f"one core busy, {threads} thread(s)"] / medians[f"quiet, {threads} thread(s)"]
        print(f"busy / quiet with {threads} thread(s): {ratio:.2f}x (target <= 1.5x for the default, 1)")
    print(json.dumps({"sims": args.sims, "median_seconds": medians}))


if __name__ == "__main__":
    main()
