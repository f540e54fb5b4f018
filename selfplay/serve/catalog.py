"""What the server may open: the run directories and checkpoints named on its command line, by
ids the page uses. No path from the browser reaches the disk: an id is looked up here, and
anything not listed is refused. A run directory that vanishes while served (deleted, unmounted)
is answered as not found, one line, like an unknown id."""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path

import games
from selfplay.checkpoint import list_checkpoints, load_checkpoint
from selfplay.training.run_folder import GAMES_FILE, METRICS_FILE

BOARD_GAMES = ("tictactoe", "connect4", "gomoku", "othello")  # drawn by the page
MCTS = "mcts"  # the agent id of pure MCTS (random rollouts)
NAMED_PREFIX = "ckpt"  # ids of the --checkpoint files: ckpt0, ckpt1, ...; a run's: run0/ckpt_...
MAX_TREE_EDGES = 12_000_000  # per search: the tree's [N, A] arrays stay under ~350 MB


class NotFound(LookupError):
    """An id the server does not serve (answered 404 with one line)."""


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint the server may load: an id, a path from the command line, its game."""

    id: str
    path: Path
    game: str
    step: int
    label: str

    @property
    def named(self) -> bool:
        """Named by ``--checkpoint`` (rather than found in a served run directory)."""
        return self.id.startswith(NAMED_PREFIX)


class Catalog:
    """The served run directories and checkpoints, and the games they belong to.

    Args:
      run_dirs: run directories (each must exist).
      checkpoints: checkpoint files (each must load with ``weights_only=True``).
      max_simulations: the most simulations one search may run.
    """

    def __init__(self, run_dirs: list[str], checkpoints: list[str], *, max_simulations: int):
        self.runs: dict[str, Path] = {}
        for i, run_dir in enumerate(run_dirs):
            path = Path(run_dir)
            if not path.is_dir():
                raise ValueError(f"--run-dir {run_dir!r}: no such directory")
            self.runs[f"run{i}"] = path.resolve()
        self.max_simulations = max_simulations
        self._checkpoints: dict[str, Checkpoint] = {}
        self._lock = threading.Lock()
        for i, path in enumerate(checkpoints):
            id_ = f"{NAMED_PREFIX}{i}"
            self._checkpoints[id_] = self._describe(id_, Path(path), Path(path).name)

    @staticmethod
    def _describe(id_: str, path: Path, label: str) -> Checkpoint:
        checkpoint = load_checkpoint(path)  # a one-line CheckpointError (a ValueError) if bad
        return Checkpoint(id_, path.resolve(), checkpoint.game, int(checkpoint.step), label)

    # --- runs ----------------------------------------------------------------------------

    def run_dir(self, run_id: str) -> Path:
        try:
            path = self.runs[run_id]
        except KeyError:
            raise NotFound(f"unknown run {run_id!r}; this server serves "
                           f"{', '.join(self.runs) or 'no run directories'}") from None
        if not path.is_dir():
            raise NotFound(f"run {run_id!r}: its directory {str(path)!r} is gone")
        return path

    def run_file(self, run_id: str, name: str) -> Path:
        """A file of a served run by its fixed name (``metrics.jsonl``, ``games.jsonl``)."""
        if name not in (GAMES_FILE, METRICS_FILE):
            raise NotFound(f"no file {name!r} is served")
        return self.run_dir(run_id) / name

    # --- checkpoints ---------------------------------------------------------------------

    def checkpoints(self) -> list[Checkpoint]:
        """The named checkpoints, then each run's, newest first (a running run adds more)."""
        with self._lock:
            for run_id, run_dir in self.runs.items():
                try:
                    found = list_checkpoints(run_dir)
                except OSError:  # the directory vanished as it was listed: none to offer
                    found = []
                for step, path in found:
                    key = f"{run_id}/{path.name}"
                    if key not in self._checkpoints:
                        try:
                            self._checkpoints[key] = self._describe(
                                key, path, f"{run_dir.name}/{path.name}")
                        except ValueError:  # half-written or pruned meanwhile: not offered
                            continue
            live = {}
            for key, checkpoint in self._checkpoints.items():
                if checkpoint.path.exists():
                    live[key] = checkpoint
            self._checkpoints = live
            return sorted(live.values(), key=lambda c: (not c.named, -c.step))

    def checkpoint(self, agent_id: str) -> Checkpoint:
        for checkpoint in self.checkpoints():
            if checkpoint.id == agent_id:
                return checkpoint
        raise NotFound(f"unknown agent {agent_id!r}; expected {MCTS!r} or a served checkpoint")

    def games(self) -> list[str]:
        """The board games, then the other games of the served checkpoints."""
        others = sorted({c.game for c in self.checkpoints()} - set(BOARD_GAMES))
        return list(BOARD_GAMES) + others

    def game(self, name) -> "games.Game":
        if not isinstance(name, str) or name not in self.games():
            raise ValueError(f"game {name!r}: expected one of {', '.join(self.games())}")
        return _make_game(name)

    def simulation_cap(self, game) -> int:
        return max(1, min(self.max_simulations, MAX_TREE_EDGES // game.num_actions))


_GAMES: dict[str, object] = {}


def _make_game(name: str):
    if name not in _GAMES:
        _GAMES[name] = games.make(name)
    return _GAMES[name]


def read_jsonl(path: Path, offset: int = 0) -> tuple[list[dict], int, int]:
    """The complete JSON lines of ``path`` from byte ``offset`` on, where they were read from,
    and the offset after the last complete line (a line being written is left for the next
    read). A missing file is empty; one shorter than ``offset`` (replaced meanwhile) is read
    from its start.

    Raises:
      NotFound: the file cannot be read (its directory vanished, permissions), in one line.
    """
    try:
        with open(path, "rb") as f:
            if offset > os.fstat(f.fileno()).st_size:
                offset = 0
            f.seek(offset)
            data = f.read()
    except FileNotFoundError:
        if not path.parent.is_dir():
            raise NotFound(f"{path.name}: its run directory {str(path.parent)!r} is gone") from None
        return [], 0, 0
    except OSError as error:
        raise NotFound(f"cannot read {path.name} of {str(path.parent)!r} "
                       f"({error.strerror or error})") from None
    end = data.rfind(b"\n") + 1
    records = []
    for line in data[:end].splitlines():
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict):
            records.append(record)
    return records, offset, offset + end
