"""What a training run shows the person watching it: the progress bar with notes above it, the
wall seconds of each phase of the loop, and the summary it ends with."""

from __future__ import annotations

import collections
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

RECENT_EPISODES = 100  # single-player runs report the mean return of the last this many episodes


@dataclass(frozen=True)
class TrainSummary:
    """What a run did, for the summary line and for programs."""

    game: str
    steps: int
    network_version: int
    games: int
    positions: int
    seconds: float
    positions_per_second: float
    learner_samples_per_second: float
    last_loss: float | None
    checkpoint: str
    elo: float | None  # the last checkpoint's rating against the earlier ones (run's first = 0)
    phase_seconds: dict = field(default_factory=dict)  # wall seconds per phase of the loop
    notes: tuple[str, ...] = ()  # what the run chose to skip, and why (e.g. the final arena)
    mean_return: float | None = None  # single-player games: mean return of the last self-play episodes
    buffer_positions: int = 0  # positions held by the replay buffer at the end
    buffer_bytes: int = 0  # memory of the replay buffer's arrays (allocated whole at the start)

    def line(self) -> str:
        loss = "n/a" if self.last_loss is None else f"{self.last_loss:.3f}"
        elo = "" if self.elo is None else f", elo {self.elo:+.0f}"
        if self.mean_return is not None:
            elo += f", self-play return {self.mean_return:.1f}"
        phases = ", ".join(f"{name} {seconds:.0f} s" for name, seconds in self.phase_seconds.items())
        notes = "".join(f"; {note}" for note in self.notes)
        return (f"trained {self.game}: {self.steps} steps (network v{self.network_version}), "
                f"{self.games} games, {self.positions} positions in {self.seconds / 60:.1f} min "
                f"({self.positions_per_second:.0f} positions/s, learner "
                f"{self.learner_samples_per_second:.0f} samples/s), loss {loss}{elo}; "
                f"time: {phases}; buffer {self.buffer_positions} positions "
                f"({self.buffer_bytes / 2**20:.0f} MiB){notes}; checkpoint {self.checkpoint}")


class SelfPlayTally:
    """What self-play has given the run: games and positions of this invocation, positions of
    the earlier runs it resumes, and the returns of the last episodes (single-player games)."""

    def __init__(self):
        self.games = 0
        self.positions = 0
        self.positions_before = 0  # self-play positions (frames) of the earlier runs
        self.recent_returns: collections.deque = collections.deque(maxlen=RECENT_EPISODES)

    def add(self, trajectory, num_players: int) -> None:
        self.positions += len(trajectory)
        if trajectory.continues:  # a segment: its episode is counted when it ends
            return
        self.games += 1
        if num_players == 1:
            self.recent_returns.append(float(trajectory.returns[0]))

    @property
    def total_positions(self) -> int:
        """Positions of the whole run, the earlier runs it resumes included."""
        return self.positions_before + self.positions

    @property
    def game_length(self) -> float | None:
        """Positions per game so far, or None before the first game."""
        return self.positions / self.games if self.games else None

    @property
    def mean_return(self) -> float | None:
        """Mean return of the last RECENT_EPISODES self-play episodes (single-player games)."""
        return float(np.mean(self.recent_returns)) if self.recent_returns else None


class Progress:
    """A tqdm bar on stderr while the run goes, when asked for, and notes above it."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar = None  # opened by open(), once the run knows its budget

    def open(self, total_seconds: float | None, total_steps: int | None) -> None:
        """Starts the bar: in steps for a step budget, else in seconds."""
        if not self.enabled:
            return
        from tqdm import tqdm

        if total_steps is not None:
            self.bar = tqdm(total=total_steps, unit="step", dynamic_ncols=True)
        else:
            self.bar = tqdm(total=round(total_seconds or 0), unit="s", dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f}s {postfix}")

    def note(self, text: str) -> None:
        """A message for the person watching (stderr, above the progress bar)."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def show(self, done: float, postfix: dict) -> None:
        if self.bar is not None:
            self.bar.n = min(done, self.bar.total)
            self.bar.set_postfix(postfix, refresh=False)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class PhaseClock:
    """Wall seconds spent in each phase of the loop, for the summary line."""

    def __init__(self, names: tuple[str, ...]):
        self.seconds = {name: 0.0 for name in names}

    @contextmanager
    def __call__(self, name: str):
        start = time.monotonic()
        try:
            yield
        finally:
            self.seconds[name] += time.monotonic() - start


def step_scalars(*, selfplay: SelfPlayTally, buffer, learner, source, last_metrics: dict,
                 seconds: float, elapsed_before: float) -> list[dict]:
    """The groups of scalars a run logs at a logging step (metrics.jsonl and TensorBoard):
    single-player returns, the buffer, then the losses with the rates and self-play's metrics."""
    groups = []
    if selfplay.recent_returns:
        groups.append({"selfplay/episode_return": selfplay.mean_return,
                       "selfplay/frames": selfplay.total_positions,
                       "run/minutes": (elapsed_before + seconds) / 60})
    groups.append({"buffer/positions": len(buffer), "buffer/bytes": buffer.nbytes})
    groups.append({
        **{f"loss/{k}": v for k, v in last_metrics.items()},
        "selfplay/positions_per_s": selfplay.positions / seconds,
        "selfplay/games": selfplay.games,
        "learner/samples_per_s": learner.samples_per_second,
        "selfplay/resign_false_positive_rate": source.resign_stats.false_positive_rate,
        **source.metrics(),
    })
    return groups


def progress_postfix(*, selfplay: SelfPlayTally, buffer_positions: int, learning: bool,
                     seconds: float, step: int, last_metrics: dict) -> dict:
    """What the progress bar shows after its count: the buffer while it fills, then rates."""
    if not learning:
        return {"games": selfplay.games, "buffer": buffer_positions}
    return {"games": selfplay.games, "pos/s": f"{selfplay.positions / seconds:.0f}",
            "step": step, "loss": f"{last_metrics.get('loss', float('nan')):.3f}"}

