"""What every connection of ``zeroplay serve`` shares: the catalog, the loaded searchers, the
scheduler that admits searches and the threads that play episodes; and the checks of a page's
input, which every request goes through (as the CLI checks its arguments)."""

from __future__ import annotations

import collections
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from selfplay.commands.analyze import parse_moves
from selfplay.serve.catalog import BOARD_GAMES, MCTS, Catalog
from selfplay.serve.scheduling import Scheduler
from selfplay.serve.searching import SearchJob

WARM_UP_SIMULATIONS = 64
SEARCH_THREADS = 2  # episodes' moves running at once over all connections (the rest wait)
MAX_LOADED_AGENTS = 12  # searchers kept loaded (a long run offers many checkpoints)


class BadRequest(ValueError):
    """Input from the page that the server refuses (4xx with one line)."""


@dataclass
class Agent:
    """A loaded searcher for one game, which every page's search copies (selfplay/serve/
    searching.py), with the lock that runs its network's forward passes one at a time."""

    searcher: object
    forward_lock: threading.Lock = field(default_factory=threading.Lock)


class Server:
    """The state shared by all connections: the catalog and the loaded agents.

    Args:
      catalog: what may be opened.
      device: where checkpoints' networks run.
      leaves_per_step: as ``zeroplay analyze --leaves-per-step``.
      max_searches: searches running at once over all connections (default: one per core);
        the others wait for a slot, engine moves first (selfplay/serve/scheduling.py).
    """

    def __init__(self, catalog: Catalog, *, device: str = "cpu", leaves_per_step: int = 1,
                 max_searches: int | None = None):
        self.catalog = catalog
        self.device = device
        self.leaves_per_step = leaves_per_step
        self.scheduler = Scheduler(max_searches)
        self.executor = ThreadPoolExecutor(SEARCH_THREADS, thread_name_prefix="zeroplay-search")
        self._agents: collections.OrderedDict[tuple[str, str], Agent] = collections.OrderedDict()
        self._loading = threading.Lock()

    def agent(self, agent_id, game) -> Agent:
        """The searcher ``agent_id`` names, for ``game`` (loaded once; what ``zeroplay analyze``
        builds from the same options)."""
        from selfplay.arena.players import make_searcher

        if not isinstance(agent_id, str):
            raise BadRequest(f"agent: expected an agent id, got {agent_id!r}")
        key = (agent_id, game.name)
        with self._loading:
            if key not in self._agents:
                path = None if agent_id == MCTS else str(self.catalog.checkpoint(agent_id).path)
                self._agents[key] = Agent(make_searcher(
                    game, 1, checkpoint=path, device=self.device,
                    leaves_per_step=self.leaves_per_step))
                while len(self._agents) > MAX_LOADED_AGENTS:  # a running search keeps its own
                    self._agents.popitem(last=False)
            self._agents.move_to_end(key)
            return self._agents[key]

    def warm_up(self) -> None:
        """A short search per board game with pure MCTS, and with each checkpoint named on the
        command line for its game, so that the first move a page asks for pays for no
        compilation (numba kernels, an inference backend) and no loading."""
        pairs = [(MCTS, name) for name in BOARD_GAMES]
        pairs += [(c.id, c.game) for c in self.catalog.checkpoints()
                  if c.named and c.game in BOARD_GAMES]
        for agent_id, name in pairs:
            game = self.catalog.game(name)
            agent = self.agent(agent_id, game)
            SearchJob(game, agent.searcher, [], WARM_UP_SIMULATIONS, 0, agent.forward_lock).run()

    def close(self) -> None:
        self.executor.shutdown(wait=False, cancel_futures=True)


# --- validation ------------------------------------------------------------------------------

def check_integer(value, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadRequest(f"{what}: expected an integer in {low}..{high}, got {value!r}")
    if not low <= value <= high:
        raise BadRequest(f"{what}: expected an integer in {low}..{high}, got {value}")
    return value


def check_moves(value) -> list[int]:
    """Action ids as a list, or as text the way ``zeroplay analyze`` reads a line."""
    if isinstance(value, str):
        return parse_moves(value)
    if isinstance(value, list) and all(isinstance(m, int) and not isinstance(m, bool)
                                       for m in value):
        return list(value)
    raise BadRequest(f"actions: expected a list of action ids or a line of them, got "
                     f"{str(value)[:60]!r}")
