"""``zeroplay serve``: a local web page to play against the engine, watch its analysis, replay a
run's games and follow its training curves."""

from __future__ import annotations

import socket
import sys

from selfplay.serve.app import Server, create_app
from selfplay.serve.catalog import Catalog

__all__ = ["Catalog", "Server", "create_app", "serve"]

MAX_MESSAGE_BYTES = 1 << 20  # a WebSocket message from the page
LOOPBACK = ("127.0.0.1", "localhost", "::1")
LOOPBACK_NAMES = ["127.0.0.1", "localhost", "[::1]"]  # Host headers a loopback server answers


def serve(*, run_dirs: list[str], checkpoints: list[str], host: str = "127.0.0.1",
          port: int = 8000, device: str = "cpu", leaves_per_step: int = 1,
          max_simulations: int = 100_000, warm_up: bool = True) -> int:
    """Serves the page until interrupted. Bad run directories, checkpoints or a port in use
    raise ValueError (one line) before anything is served."""
    import uvicorn

    catalog = Catalog(run_dirs, checkpoints, max_simulations=max_simulations)
    server = Server(catalog, device=device, leaves_per_step=leaves_per_step)
    listener = _bind(host, port)
    if warm_up:
        server.warm_up()
    loopback = host in LOOPBACK
    app = create_app(server, allowed_hosts=[*LOOPBACK_NAMES, host] if loopback else None)
    config = uvicorn.Config(app, log_level="warning", ws="websockets-sansio",
                            ws_max_size=MAX_MESSAGE_BYTES, lifespan="on")
    shown = f"[{host}]" if ":" in host else host
    print(f"zeroplay serve: http://{shown}:{listener.getsockname()[1]}/ "
          f"({len(catalog.runs)} run directories, {len(checkpoints)} checkpoints)",
          file=sys.stderr, flush=True)
    uvicorn.Server(config).run(sockets=[listener])
    return 0


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    listener = socket.socket(family, socket.SOCK_STREAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        listener.bind((host, port))
    except OSError as error:
        listener.close()
        raise ValueError(f"cannot listen on {host}:{port}: {error.strerror}") from None
    listener.listen(128)
    listener.set_inheritable(True)
    return listener
