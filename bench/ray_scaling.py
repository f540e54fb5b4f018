"""The Ray backend's overhead and its per-role costs, on this machine.

Runs `zeroplay train GAME` for --minutes twice, side by side in one run: the local two-process
mode (run.backend=process: self-play on one core, the learner on the other) and the Ray backend
with one actor (run.backend=ray, ray.actors=1: the actor on one core, the learner on the other),
with the same config. Ray is started once before its run (the start-up is timed and reported
apart: it is paid once per run, not per position).

From the Ray run it then measures what each role costs (actor positions/s, learner samples/s,
bytes per published weights version and per shipped position, versions per second) and
projects 8, 64 and 512 actors: the positions/s the learner can consume at the config's
samples_per_position, the weight-broadcast bytes/s, the buffer's insert rate and the object
store's size, and which saturates first.

Usage: python bench/ray_scaling.py [--game tictactoe] [--minutes 3] [--set key=value ...]
Without Ray installed it runs the local mode alone and names the Ray run as skipped.
The last line is one JSON object (local_positions_per_s, ray_positions_per_s, ..., skipped).
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from selfplay.checkpoint import latest_checkpoint  # noqa: E402
from selfplay.config import apply_overrides, load_config  # noqa: E402
from selfplay.replay.buffer import ReplayBuffer  # noqa: E402
from selfplay.training.trainer import BUFFER_FILE, train  # noqa: E402

from bench.extras import runnable  # noqa: E402

ACTOR_COUNTS = (8, 64, 512)


def run(game: str, config, minutes: float, run_dir: Path) -> dict:
    summary = train(game, config, run_dir, minutes=minutes, progress=False)
    print(summary.line(), flush=True)
    metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    ray_lines = [m for m in metrics if "ray/positions_per_s" in m]
    return {"positions_per_s": summary.positions_per_second,
            "learner_samples_per_s": summary.learner_samples_per_second,
            "steps": summary.steps, "seconds": summary.seconds, "positions": summary.positions,
            "last_ray_metrics": ray_lines[-1] if ray_lines else None}


def weights_bytes(run_dir: Path) -> int:
    """Bytes of one published weights version (the state dict as ray.put pickles it)."""
    state = torch.load(latest_checkpoint(run_dir), weights_only=True)["model_state"]
    return len(pickle.dumps({k: v.cpu() for k, v in state.items()}, protocol=5))


def project(actor_rate: float, learner_positions: float, versions_per_s: float,
            weights: int, position_bytes: float, moves_per_call: int,
            games_per_actor: int) -> list[dict]:
    """The scaling table: demand against what the learner, the broadcast and the store take."""
    rows = []
    calls_per_s = actor_rate / max(games_per_actor * moves_per_call, 1)  # calls/s per actor
    for n in ACTOR_COUNTS:
        produced = n * actor_rate
        consumed = min(produced, learner_positions)
        # every call that finds a newer version fetches it once: at most one per call
        fetches = n * min(versions_per_s, calls_per_s)
        chunk = games_per_actor * moves_per_call * position_bytes
        store = 3 * weights + n * chunk
        rows.append({"actors": n, "positions_per_s_offered": produced,
                     "positions_per_s_learner_can_take": learner_positions,
                     "buffer_inserts_per_s": consumed,
                     "broadcast_bytes_per_s": fetches * weights,
                     "object_store_bytes": store,
                     "saturates": "learner" if produced > learner_positions else "none"})
    return rows


def ray_figures(args, base, local: dict, ray_dir: Path) -> dict:
    """The Ray run beside the local one, its per-role costs and the scaling projection."""
    import ray

    out: dict = {}
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    out["ray_init_seconds"] = time.perf_counter() - start
    on_ray = run(args.game, apply_overrides(base, ["run.backend=ray", "ray.actors=1"]),
                 args.minutes, ray_dir)
    ray.shutdown()
    out["ray_positions_per_s"] = on_ray["positions_per_s"]
    out["ray_over_local"] = on_ray["positions_per_s"] / max(local["positions_per_s"], 1e-9)
    out["ray_learner_samples_per_s"] = on_ray["learner_samples_per_s"]
    metrics = on_ray["last_ray_metrics"] or {}
    actor_rate = metrics.get("ray/actor0_positions_per_s", on_ray["positions_per_s"])
    weights = weights_bytes(ray_dir)
    buffer = ReplayBuffer.load(ray_dir / BUFFER_FILE)
    position_bytes = buffer.nbytes / buffer.capacity
    versions_per_s = on_ray["steps"] / on_ray["seconds"]
    learner_positions = on_ray["learner_samples_per_s"] / base.learner.samples_per_position
    out.update({
        "actor_positions_per_s": actor_rate,
        "weights_bytes": weights,
        "bytes_per_position": position_bytes,
        "versions_per_s": versions_per_s,
        "learner_positions_per_s_at_spp": learner_positions,
        "object_store_bytes": metrics.get("ray/object_store_bytes"),
        "weight_lag_max": metrics.get("ray/weight_lag_max"),
        "scaling": project(actor_rate, learner_positions, versions_per_s, weights,
                           position_bytes, base.ray.moves_per_call,
                           base.selfplay.num_parallel_games),
    })
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--game", default="tictactoe")
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args()
    torch.set_num_threads(1)
    base = load_config(args.game, None, [*args.set, "run.arena_games=0"])
    _, skipped = runnable(["ray"], {"ray": "ray"})
    out: dict = {"game": args.game, "minutes": args.minutes, "skipped": skipped}
    with tempfile.TemporaryDirectory() as tmp:
        local = run(args.game, apply_overrides(base, ["run.backend=process"]), args.minutes,
                    Path(tmp) / "local")
        out["local_positions_per_s"] = local["positions_per_s"]
        out["local_learner_samples_per_s"] = local["learner_samples_per_s"]
        if not skipped:
            out.update(ray_figures(args, base, local, Path(tmp) / "ray"))
    if skipped:
        print(json.dumps(out))
        return
    print("| actors | offered positions/s | learner takes | buffer inserts/s | broadcast MB/s "
          "| object store MB | saturates |")
    print("|---|---|---|---|---|---|---|")
    for row in out["scaling"]:
        print(f"| {row['actors']} | {row['positions_per_s_offered']:,.0f} | "
              f"{row['positions_per_s_learner_can_take']:,.0f} | "
              f"{row['buffer_inserts_per_s']:,.0f} | {row['broadcast_bytes_per_s'] / 1e6:,.1f} | "
              f"{row['object_store_bytes'] / 1e6:,.0f} | {row['saturates']} |")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
