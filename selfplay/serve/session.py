"""One WebSocket per page of ``zeroplay serve``: its requests (analyse, engine move, episode,
stop), one running at a time, answered with JSON messages (the protocol is in app.py's
docstring)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
from urllib.parse import urlsplit

import numpy as np
from starlette.websockets import WebSocket, WebSocketDisconnect

import games
from selfplay.serve.boards import describe, png_data_url
from selfplay.serve.catalog import BOARD_GAMES, MCTS
from selfplay.serve.searching import SearchJob, SearchStopped
from selfplay.serve.server import BadRequest, Server, check_integer, check_moves

UPDATE_SECONDS = 0.1  # analysis messages while a search runs: ten a second
MAX_SEED = 2**63 - 1
MAX_EPISODE_STEPS = 1000  # frames of one watched episode

log = logging.getLogger("zeroplay.serve")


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
            check_integer(sims, "sims", 1, cap)
        seed = check_integer(message.get("seed", 0), "seed", 0, MAX_SEED)
        return game, sims, seed

    async def _search(self, message: dict) -> None:
        game, sims, seed = self._request(message, board=True)
        moves = check_moves(message.get("actions", []))
        describe(game, moves)  # a bad position is refused before any search
        # loading a checkpoint takes a while: off the event loop, which serves other pages
        agent = await asyncio.to_thread(self.server.agent, message.get("agent", MCTS), game)
        request_id, kind = message.get("id"), message["type"]
        job = SearchJob(game, agent.searcher, moves, sims, seed, agent.forward_lock,
                        urgent=kind == "engine_move", scheduler=self.server.scheduler)
        self.stop_event = job.stop_event
        future = _in_own_thread(job.run)
        queued = False
        try:
            while not future.done():
                await asyncio.wait([future], timeout=UPDATE_SECONDS)
                if not queued and job.waiting() and not future.done():
                    queued = True
                    await self.send(_queued(request_id, job.ticket.ahead))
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


def _queued(request_id, ahead: int) -> dict:
    """The page's one line while its request waits for one of the server's search slots."""
    return {"type": "queued", "id": request_id, "ahead": ahead,
            "message": f"waiting for a free search slot ({ahead} "
                       f"search{'es' if ahead != 1 else ''} ahead)"}


def _in_own_thread(function) -> asyncio.Future:
    """``function()`` in a thread of its own, as a future of the running loop: a search may
    wait for its turn for as long as it lasts, so searches never wait for a pool's thread."""
    loop = asyncio.get_running_loop()
    future = loop.create_future()

    def settle(setter, value):
        if not future.done():
            setter(value)

    def hand_over(setter, value):
        with contextlib.suppress(RuntimeError):  # the loop has closed: the server is stopping
            loop.call_soon_threadsafe(settle, setter, value)

    def target():
        try:
            result = function()
        except BaseException as error:  # handed to the awaiting coroutine
            hand_over(future.set_exception, error)
        else:
            hand_over(future.set_result, result)

    threading.Thread(target=target, name="zeroplay-search", daemon=True).start()
    return future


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
