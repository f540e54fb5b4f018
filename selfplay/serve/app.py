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

A search that has to wait for one of the server's search slots first gets ``{"type": "queued",
"id", "ahead", "message"}`` (selfplay/serve/scheduling.py: engine moves go first, analyses take
turns).
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles

from selfplay.serve.boards import describe
from selfplay.serve.catalog import (BOARD_GAMES, GAMES_FILE, MCTS, METRICS_FILE, NotFound,
                                    read_jsonl)
from selfplay.serve.server import BadRequest, Server, check_moves
from selfplay.serve.session import websocket

__all__ = ["Server", "create_app"]

STATIC = Path(__file__).with_name("static")
MAX_KEPT_GAMES = 500  # the newest kept games listed per run

log = logging.getLogger("zeroplay.serve")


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
    return JSONResponse(describe(game, check_moves(request.query_params.get("actions", ""))))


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
