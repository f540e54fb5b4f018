"""The ASGI app of ``zeroplay serve``: one page (static modules, no build step), a small JSON API
and a WebSocket per page for searches.

HTTP (bad requests get a 4xx and ``{"error": "<one line>"}``, never a traceback):

- ``GET /api/catalog``: games, agents (``mcts`` and the served checkpoints), runs, caps;
- ``GET /api/position?game=G&actions=3,3``: the position as the page draws it;
- ``GET /api/runs/RUN/metrics?offset=BYTES``: new ``metrics.jsonl`` records since ``offset``;
- ``GET /api/runs/RUN/games``: the games kept in the run (arena and sampled self-play).

WebSocket ``/ws``, JSON messages; at most one search per connection (a new request stops the
running one):

- ``{"type": "analyse", "id", "game", "actions", "agent", "sims" (null: until stopped, up to
  the cap), "seed"}``: ``analysis`` messages about ten times a second, the last with ``done``;
- ``{"type": "engine_move", ...the same}``: ``analysis`` updates, then ``engine_move`` with the
  move and the new position;
- ``{"type": "episode", "id", "game", "agent", "sims", "seed"}``: a Gymnasium episode played by
  a checkpoint, one ``frame`` message per step (``rgb_array`` as a PNG);
- ``{"type": "stop"}``: stops the running search or episode.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

import games
from selfplay.commands.analyze import parse_moves
from selfplay.serve.boards import describe, png_data_url
from selfplay.serve.catalog import (BOARD_GAMES, GAMES_FILE, MCTS, METRICS_FILE, Catalog,
                                    NotFound, read_jsonl)
from selfplay.serve.searching import SearchJob, SearchStopped

STATIC = Path(__file__).with_name("static")
UPDATE_SECONDS = 0.1  # analysis messages while a search runs: ten a second
MAX_SEED = 2**63 - 1
MAX_EPISODE_STEPS = 1000  # frames of one watched episode
MAX_KEPT_GAMES = 500  # the newest kept games listed per run
WARM_UP_SIMULATIONS = 64
SEARCH_THREADS = 2
MAX_LOADED_AGENTS = 12  # searchers kept loaded (a long run offers many checkpoints)  # searches running at once over all connections (the rest wait)

log = logging.getLogger("zeroplay.serve")


class BadRequest(ValueError):
    """Input from the page that the server refuses (4xx with one line)."""


@dataclass
class Agent:
    """A loaded searcher for one game, with the lock that lets it serve one search at a time."""

    searcher: object
    lock: threading.Lock = field(default_factory=threading.Lock)


class Server:
    """The state shared by all connections: the catalog and the loaded agents.

    Args:
      catalog: what may be opened.
      device: where checkpoints' networks run.
      leaves_per_step: as ``zeroplay analyze --leaves-per-step``.
    """

    def __init__(self, catalog: Catalog, *, device: str = "cpu", leaves_per_step: int = 1):
        self.catalog = catalog
        self.device = device
        self.leaves_per_step = leaves_per_step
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
            SearchJob(game, agent.searcher, [], WARM_UP_SIMULATIONS, 0, agent.lock).run()

    def close(self) -> None:
        self.executor.shutdown(wait=False, cancel_futures=True)


# --- validation (as the CLI validates its arguments) ---------------------------------------

def _integer(value, what: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadRequest(f"{what}: expected an integer in {low}..{high}, got {value!r}")
    if not low <= value <= high:
        raise BadRequest(f"{what}: expected an integer in {low}..{high}, got {value}")
    return value


def _moves(value) -> list[int]:
    """Action ids as a list, or as text the way ``zeroplay analyze`` reads a line."""
    if isinstance(value, str):
        return parse_moves(value)
    if isinstance(value, list) and all(isinstance(m, int) and not isinstance(m, bool)
                                       for m in value):
        return list(value)
    raise BadRequest(f"actions: expected a list of action ids or a line of them, got "
                     f"{str(value)[:60]!r}")


# --- HTTP ----------------------------------------------------------------------------------

def _server(request: Request) -> Server:
    return request.app.state.server


async def index(request: Request):
    return FileResponse(STATIC / "index.html")


async def catalog_view(request: Request):
    server = _server(request)
    catalog = server.catalog
    board_games = []
    for name in catalog.games():
        game = catalog.game(name)
        board_games.append({"name": name, "num_actions": game.num_actions,
                            "players": game.num_players, "board": name in BOARD_GAMES,
                            "max_simulations": catalog.simulation_cap(game)})
    agents = [{"id": MCTS, "label": "pure MCTS (random rollouts)", "game": None}]
    agents += [{"id": c.id, "label": c.label, "game": c.game, "step": c.step}
               for c in catalog.checkpoints()]
    runs = [{"id": run_id, "label": path.name} for run_id, path in catalog.runs.items()]
    return JSONResponse({"games": board_games, "agents": agents, "runs": runs,
                         "leaves_per_step": server.leaves_per_step})


async def position(request: Request):
    catalog = _server(request).catalog
    game = catalog.game(request.query_params.get("game", ""))
    if game.name not in BOARD_GAMES:
        raise BadRequest(f"game {game.name!r} has no board to draw; watch it as an episode")
    return JSONResponse(describe(game, _moves(request.query_params.get("actions", ""))))


async def run_metrics(request: Request):
    catalog = _server(request).catalog
    path = catalog.run_file(request.path_params["run"], METRICS_FILE)
    offset = request.query_params.get("offset", "0")
    if not offset.isdigit():
        raise BadRequest(f"offset: expected a byte offset (an integer >= 0), got {offset!r}")
    records, start, end = read_jsonl(path, int(offset))
    # "reset": the file was replaced and is read from its start; the page starts over
    return JSONResponse({"records": records, "offset": end, "reset": start != int(offset)})


async def run_games(request: Request):
    catalog = _server(request).catalog
    records, _, _ = read_jsonl(catalog.run_file(request.path_params["run"], GAMES_FILE))
    return JSONResponse({"games": records[-MAX_KEPT_GAMES:]})


def _error(status: int, text: str) -> JSONResponse:
    return JSONResponse({"error": text.strip().splitlines()[0] if text.strip() else "error"},
                        status_code=status)


async def _http_error(request: Request, error: HTTPException):
    return _error(error.status_code, str(error.detail))


async def _not_found(request: Request, error: NotFound):
    return _error(404, str(error))


async def _bad_request(request: Request, error: ValueError):
    return _error(400, str(error))


async def _internal(request: Request, error: Exception):
    log.exception("internal error on %s", request.url.path)
    return _error(500, f"internal error ({type(error).__name__}); see the server's log")


# --- WebSocket -----------------------------------------------------------------------------

class Session:
    """One page's connection: its requests, one running at a time."""

    def __init__(self, server: Server, socket: WebSocket):
        self.server = server
        self.socket = socket
        self.task: asyncio.Task | None = None
        self.stop_event: threading.Event | None = None
        self.send_lock = asyncio.Lock()

    async def send(self, message: dict) -> None:
        async with self.send_lock:
            await self.socket.send_text(json.dumps(message))

    async def cancel(self) -> None:
        """Stops the running request and waits until its worker has let go."""
        if self.stop_event is not None:
            self.stop_event.set()
        if self.task is not None:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await self.task
        self.task = None
        self.stop_event = None

    async def handle(self, text: str) -> None:
        request_id = None
        try:
            try:
                message = json.loads(text)
            except ValueError:
                raise BadRequest("expected a JSON object") from None
            if not isinstance(message, dict):
                raise BadRequest("expected a JSON object")
            request_id = message.get("id")
            kind = message.get("type")
            if kind == "stop":
                await self.cancel()
                return
            if kind not in ("analyse", "engine_move", "episode"):
                raise BadRequest(f"type: expected analyse, engine_move, episode or stop, got "
                                 f"{kind!r}")
            await self.cancel()
            run = self._episode(message) if kind == "episode" else self._search(message)
            self.task = asyncio.create_task(self._guard(run, request_id))
        except (ValueError, LookupError) as error:
            await self.send({"type": "error", "id": request_id, "error": _one_line(error)})

    async def _guard(self, coroutine, request_id) -> None:
        try:
            await coroutine
        except (ValueError, LookupError) as error:
            await self.send({"type": "error", "id": request_id, "error": _one_line(error)})
        except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError):
            raise
        except Exception as error:  # never a traceback to the page
            log.exception("search failed")
            await self.send({"type": "error", "id": request_id,
                             "error": f"internal error ({type(error).__name__})"})

    def _request(self, message: dict, *, board: bool):
        catalog = self.server.catalog
        game = catalog.game(message.get("game"))
        if board != (game.name in BOARD_GAMES):
            raise BadRequest(f"game {game.name!r}: " + ("no board to play on; watch it as an "
                             "episode" if board else "a board game; play it on the board"))
        cap = catalog.simulation_cap(game)
        sims = message.get("sims")
        sims = cap if sims is None and message.get("type") == "analyse" else \
            _integer(sims, "sims", 1, cap)
        seed = _integer(message.get("seed", 0), "seed", 0, MAX_SEED)
        return game, sims, seed

    async def _search(self, message: dict) -> None:
        game, sims, seed = self._request(message, board=True)
        moves = _moves(message.get("actions", []))
        describe(game, moves)  # a bad position is refused before any search
        # loading a checkpoint takes a while: off the event loop, which serves other pages
        agent = await asyncio.to_thread(self.server.agent, message.get("agent", MCTS), game)
        request_id, kind = message.get("id"), message["type"]
        job = SearchJob(game, agent.searcher, moves, sims, seed, agent.lock)
        self.stop_event = job.stop_event
        loop = asyncio.get_running_loop()
        future = loop.run_in_executor(self.server.executor, job.run)
        try:
            while not future.done():
                await asyncio.wait([future], timeout=UPDATE_SECONDS)
                snapshot = job.snapshot()
                if snapshot is not None and not future.done():
                    await self.send({"type": "analysis", "id": request_id, "done": False,
                                     **snapshot.message()})
            result = future.result()
        finally:
            job.stop()  # a disconnect ends the search too
        if result is None:
            snapshot = job.snapshot()
            await self.send({"type": "stopped", "id": request_id,
                             **(snapshot.message() if snapshot is not None else {})})
            return
        if "error" in result:
            raise BadRequest(result["error"].split(": ", 1)[-1])
        final = {"type": "analysis", "id": request_id, "done": True, **job.snapshot().message(),
                 "visits": result["visits"], "policy": result["policy"],
                 "value": result["value"], "best_action": result["best_action"],
                 "actions": result["actions"], "to_play": result["to_play"]}
        await self.send(final)
        if kind == "engine_move":
            action = result["best_action"]
            await self.send({"type": "engine_move", "id": request_id, "action": action,
                             "position": describe(game, moves + [action])})

    async def _episode(self, message: dict) -> None:
        game, sims, seed = self._request(message, board=False)
        agent_id = message.get("agent")
        if agent_id == MCTS:
            raise BadRequest("episode: expected a checkpoint agent (a Gymnasium game's search "
                             "needs its network)")
        checkpoint = self.server.catalog.checkpoint(agent_id)
        render_game = _render_game(game.name)
        request_id = message.get("id")
        stop = threading.Event()
        self.stop_event = stop
        loop = asyncio.get_running_loop()

        def load():
            from selfplay.arena.players import load_player

            return load_player(str(checkpoint.path), render_game, sims, name=checkpoint.label,
                               device=self.server.device,
                               leaves_per_step=self.server.leaves_per_step)

        player = await loop.run_in_executor(self.server.executor, load)
        rng = np.random.default_rng(seed)
        state = render_game.new_initial_state(seed=seed)
        total = 0.0
        for step in range(MAX_EPISODE_STEPS + 1):
            frame = png_data_url(state.render())
            done = state.is_terminal() or step == MAX_EPISODE_STEPS
            await self.send({"type": "frame", "id": request_id, "index": step, "image": frame,
                             "return": total, "done": done})
            if done or stop.is_set():
                return

            def move():
                if stop.is_set():
                    raise SearchStopped
                return int(player.choose([state], rng)[0])

            try:
                action = await loop.run_in_executor(self.server.executor, move)
            except SearchStopped:
                return
            state.apply_action(action)
            total += float(state.rewards()[0])

    async def serve(self) -> None:
        try:
            while True:
                await self.handle(await self.socket.receive_text())
        except WebSocketDisconnect:
            pass
        finally:
            await self.cancel()


def _render_game(name: str):
    """The game made to render frames as ``rgb_array`` (``gym:`` envs take a render mode)."""
    return games.make(name, render_mode="rgb_array") if name.startswith("gym:") else \
        games.make(name)


def _one_line(error: BaseException) -> str:
    text = str(error).strip()
    if isinstance(error, KeyError) and text.startswith(("'", '"')):
        text = text[1:-1]
    return text.splitlines()[0] if text else type(error).__name__


async def websocket(socket: WebSocket):
    origin = socket.headers.get("origin")
    if origin is not None and urlsplit(origin).netloc != socket.headers.get("host"):
        await socket.close(code=1008, reason="cross-origin WebSocket refused")  # another site
        return
    await socket.accept()
    await Session(socket.app.state.server, socket).serve()


def create_app(server: Server, *, allowed_hosts: list[str] | None = None) -> Starlette:
    """The app serving ``server``'s catalog; ``allowed_hosts`` (Host headers, for a server on
    loopback) refuses requests for other names (DNS rebinding), None takes any."""
    routes = [
        Route("/", index),
        Route("/api/catalog", catalog_view),
        Route("/api/position", position),
        Route("/api/runs/{run}/metrics", run_metrics),
        Route("/api/runs/{run}/games", run_games),
        WebSocketRoute("/ws", websocket),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]

    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        server.close()

    app = Starlette(routes=routes, lifespan=lifespan, exception_handlers={
        HTTPException: _http_error, NotFound: _not_found, LookupError: _not_found,
        ValueError: _bad_request, Exception: _internal})
    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)
    app.state.server = server
    return app
