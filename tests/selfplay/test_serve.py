"""``zeroplay serve`` without a browser: the HTTP API and the WebSocket through Starlette's test
client, the refusals (4xx with one line), the analysis against ``zeroplay analyze``, the stop,
the caps, the scheduling of several pages' searches, a Gymnasium episode's frames, and the verb's
one-line errors."""

import base64
import json
import socket
import threading

import numpy as np
import pytest
from starlette.testclient import TestClient

import games
from selfplay.cli import main
from selfplay.serve import Catalog, Server, create_app
from selfplay.serve.scheduling import Scheduler, SearchStopped
from tests.selfplay import serve_fixtures

SIMS = 300


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root = tmp_path_factory.mktemp("serve")
    run = serve_fixtures.run_dir(root / "run")
    c4 = serve_fixtures.checkpoint(root / "c4.pt", "connect4", serve_fixtures.TINY_NET)
    cartpole = serve_fixtures.checkpoint(root / "cartpole.pt", "gym:CartPole-v1",
                                         ["network.hidden=16"], algorithm="muzero")
    muzero = serve_fixtures.checkpoint(root / "ttt-muzero.pt", "tictactoe",
                                       ["network.hidden=16"], algorithm="muzero")
    catalog = Catalog([str(run)], [str(c4), str(cartpole), str(muzero)],
                      max_simulations=20_000)
    server = Server(catalog, leaves_per_step=16)
    with TestClient(create_app(server)) as client:
        yield client, root, run


def _error_line(response, status):
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and "\n" not in body["error"] and "Traceback" not in body["error"]
    return body["error"]


def test_catalog_lists_the_games_agents_and_runs(served):
    client, root, run = served
    catalog = client.get("/api/catalog").json()
    names = [g["name"] for g in catalog["games"]]
    assert names == ["tictactoe", "connect4", "gomoku", "othello", "gym:CartPole-v1"]
    agents = {a["id"]: a["game"] for a in catalog["agents"]}
    assert agents == {"mcts": None, "ckpt0": "connect4", "ckpt1": "gym:CartPole-v1",
                      "ckpt2": "tictactoe", "run0/ckpt_000012.pt": "tictactoe"}
    assert catalog["runs"] == [{"id": "run0", "label": "run"}]
    # no path of the disk is shown to the page
    assert str(root) not in json.dumps(catalog)


def test_position_describes_the_board_and_refuses_bad_moves(served):
    client, _, _ = served
    position = client.get("/api/position", params={"game": "connect4", "actions": "3,3,4"}).json()
    assert (position["rows"], position["cols"], position["to_play"]) == (6, 7, 1)
    cells = position["cells"]
    assert cells[5 * 7 + 3] == 1 and cells[4 * 7 + 3] == 2 and cells[5 * 7 + 4] == 1
    assert sum(c != 0 for c in cells) == 3
    assert position["action_cells"][3] == 3 * 7 + 3  # where the next disc in column 3 lands
    full = ",".join(["0"] * 6)
    assert "illegal here" in _error_line(client.get(
        "/api/position", params={"game": "connect4", "actions": full + ",0"}), 400)
    assert "expected an integer" in _error_line(client.get(
        "/api/position", params={"game": "tictactoe", "actions": "4,x"}), 400)
    assert "expected one of" in _error_line(client.get(
        "/api/position", params={"game": "chess"}), 400)
    othello = client.get("/api/position", params={"game": "othello"}).json()
    assert othello["pass_action"] == 64 and othello["action_cells"][64] is None


def test_paths_outside_the_served_run_directories_are_refused(served):
    client, root, run = served
    (root / "secret.jsonl").write_text('{"secret": 1}\n')
    for url in ("/api/runs/run1/metrics", "/api/runs/..%2Fsecret.jsonl/metrics",
                f"/api/runs/{root}/metrics", "/api/runs/run0/../../secret.jsonl",
                "/static/../app.py", "/static/%2e%2e/app.py", "/static/..%2Fapp.py"):
        response = client.get(url)
        assert response.status_code == 404, url
        assert "secret" not in response.text and "Traceback" not in response.text
    assert "unknown run 'run1'" in _error_line(client.get("/api/runs/run1/games"), 404)
    assert "byte offset" in _error_line(client.get("/api/runs/run0/metrics?offset=-1"), 400)


def test_metrics_are_read_incrementally_and_a_half_written_line_waits(served):
    client, _, run = served
    first = client.get("/api/runs/run0/metrics").json()
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert len(first["records"]) == len(lines) and first["records"][-1] == json.loads(lines[-1])
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"step": 13, "loss/policy_loss": 1.5}\n{"step": 14, "loss/pol')
    more = client.get(f"/api/runs/run0/metrics?offset={first['offset']}").json()
    assert more["records"] == [{"step": 13, "loss/policy_loss": 1.5}]
    with open(run / "metrics.jsonl", "a") as f:
        f.write('icy_loss": 1.25}\n')
    rest = client.get(f"/api/runs/run0/metrics?offset={more['offset']}").json()
    assert rest["records"] == [{"step": 14, "loss/policy_loss": 1.25}]
    assert not (first["reset"] or more["reset"] or rest["reset"])
    beyond = client.get(f"/api/runs/run0/metrics?offset={rest['offset'] + 1}").json()
    assert beyond["reset"] and len(beyond["records"]) == len(lines) + 2  # a replaced file
    kept = client.get("/api/runs/run0/games").json()["games"]
    assert {g["kind"] for g in kept} == {"arena", "selfplay"}


def _receive_until(ws, predicate, limit=10_000):
    messages = []
    for _ in range(limit):
        message = ws.receive_json()
        messages.append(message)
        if predicate(message):
            return messages
    raise AssertionError(f"no final message in {limit}")


def _analyze_cli(tmp_path, capsys, game, moves, *extra):
    positions = tmp_path / "positions.txt"
    positions.write_text(" ".join(map(str, moves)) + "\n")
    assert main(["analyze", game, "--positions", str(positions), *extra]) == 0
    return json.loads(capsys.readouterr().out.splitlines()[0])


@pytest.mark.parametrize("agent, game, moves, checkpoint", [
    ("mcts", "connect4", [3, 3, 2], None),
    ("ckpt0", "connect4", [3, 3, 2], "c4.pt"),  # AlphaZero: the known rules
    ("ckpt2", "tictactoe", [4, 0], "ttt-muzero.pt"),  # MuZero: the learned model
])
def test_a_fixed_search_answers_what_zeroplay_analyze_prints(served, agent, game, moves,
                                                             checkpoint, tmp_path, capsys):
    client, root, _ = served
    seed = 5
    with client.websocket_connect("/ws") as ws:
        ws.send_json({"type": "analyse", "id": 1, "game": game, "actions": moves,
                      "agent": agent, "sims": SIMS, "seed": seed})
        final = _receive_until(ws, lambda m: m.get("done"))[-1]
    extra = ["--sims", str(SIMS), "--seed", str(seed), "--leaves-per-step", "16"]  # the server's
    if checkpoint is not None:
        extra += ["--checkpoint", str(root / checkpoint)]
    expected = _analyze_cli(tmp_path, capsys, game, moves, *extra)
    for key in ("visits", "policy", "value", "best_action", "to_play", "actions"):
        assert final[key] == expected[key], key
    assert sum(final["visits"]) == SIMS == final["simulations"]
    assert final["pv"][0] == final["best_action"]


def test_a_search_until_stopped_keeps_updating_and_stops():
    """Updates keep coming while the search runs, and stop ends it short of the cap. (The rate,
    >= 5 a second, is a timing: the browser test measures it, and a unit test on a shared CI
    machine would be flaky: the first update also waits for the kernels' compilation.)"""
    cap = 400_000  # pure MCTS on connect4 takes tens of seconds to reach it
    with TestClient(create_app(Server(Catalog([], [], max_simulations=cap)))) as client, \
            client.websocket_connect("/ws") as ws:
        ws.send_json({"type": "analyse", "id": 1, "game": "connect4", "actions": [],
                      "agent": "mcts", "sims": None, "seed": 0})
        updates = [ws.receive_json() for _ in range(8)]
        assert all(m["type"] == "analysis" and not m["done"] for m in updates)
        ws.send_json({"type": "stop"})
        stopped = _receive_until(ws, lambda m: m["type"] == "stopped")[-1]
    simulations = [m["simulations"] for m in updates]
    assert simulations == sorted(simulations) and simulations[-1] > simulations[0]
    assert simulations[-1] <= stopped["simulations"] < cap  # it stopped short of the cap


def test_a_learned_model_search_stops_too(served):
    client, _, _ = served
    with client.websocket_connect("/ws") as ws:
        ws.send_json({"type": "analyse", "id": 1, "game": "tictactoe", "actions": [],
                      "agent": "ckpt2", "sims": None})
        # an update can come before the first simulation (the checkpoint's first forward pass
        # on busy cores): stop once the search is under way, so that what it did is > 0
        running = _receive_until(ws, lambda m: m["type"] != "analysis" or m["done"]
                                 or m["simulations"] > 0)[-1]
        ws.send_json({"type": "stop"})
        stopped = _receive_until(ws, lambda m: m["type"] == "stopped")[-1]
    assert running["type"] == "analysis" and not running["done"]
    assert 0 < stopped["simulations"] < 20_000


def test_other_sites_cannot_drive_a_loopback_server(served):
    client, _, _ = served
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as refused:
        with client.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
            ws.receive_json()
    assert refused.value.code == 1008
    guarded = TestClient(create_app(client.app.state.server, allowed_hosts=["testserver"]))
    assert guarded.get("/api/catalog").status_code == 200
    assert guarded.get("/api/catalog", headers={"host": "evil.example"}).status_code == 400


def test_a_new_request_stops_the_running_search_first(served):
    client, _, _ = served
    with client.websocket_connect("/ws") as ws:
        ws.send_json({"type": "analyse", "id": 1, "game": "othello", "actions": [],
                      "agent": "mcts", "sims": None})
        ws.receive_json()
        ws.send_json({"type": "engine_move", "id": 2, "game": "tictactoe", "actions": [4],
                      "agent": "mcts", "sims": 50})
        messages = _receive_until(ws, lambda m: m["type"] == "engine_move")
    ids = [m["id"] for m in messages]
    first_of_2 = ids.index(2)
    assert messages[first_of_2 - 1]["type"] == "stopped" and 1 not in ids[first_of_2:]
    move = messages[-1]
    assert move["action"] in range(9) and move["action"] != 4
    assert move["position"]["actions"] == [4, move["action"]]
    assert move["position"]["cells"][move["action"]] == 2


def _open_analysis(ws, game="connect4"):
    ws.send_json({"type": "analyse", "id": 1, "game": game, "actions": [], "agent": "mcts",
                  "sims": None, "seed": 0})


def _stop(ws) -> list[dict]:
    """Stops the connection's search; the messages up to its ``stopped``."""
    ws.send_json({"type": "stop"})
    return _receive_until(ws, lambda m: m["type"] == "stopped")


def test_an_engine_move_is_served_while_other_pages_analyse():
    """Two pages analyse until stopped on a server with one search slot; a third page's engine
    move comes back while both go on: the move goes first, and the analyses take turns."""
    cap = 400_000  # pure MCTS on connect4 takes tens of seconds to reach it
    server = Server(Catalog([], [], max_simulations=cap), max_searches=1)
    with TestClient(create_app(server)) as client, client.websocket_connect("/ws") as a, \
            client.websocket_connect("/ws") as b, client.websocket_connect("/ws") as mover:
        _open_analysis(a)
        _receive_until(a, lambda m: m["type"] == "analysis")
        _open_analysis(b)
        _receive_until(b, lambda m: m["type"] == "analysis")  # its turn came
        mover.send_json({"type": "engine_move", "id": 2, "game": "connect4", "actions": [3],
                         "agent": "mcts", "sims": 400})
        move = _receive_until(mover, lambda m: m["type"] == "engine_move")[-1]
        # the analyses were running all along: stopped by the pages only now, short of the cap
        for ws in (a, b):
            messages = _stop(ws)
            assert all(m["type"] in ("analysis", "queued") and not m.get("done")
                       for m in messages[:-1])
            assert 0 < messages[-1]["simulations"] < cap
    assert move["action"] in range(7) and move["position"]["actions"] == [3, move["action"]]


def test_a_request_that_must_wait_for_a_search_slot_is_told_so():
    cap = 400_000
    server = Server(Catalog([], [], max_simulations=cap), max_searches=1)
    with TestClient(create_app(server)) as client, client.websocket_connect("/ws") as a, \
            client.websocket_connect("/ws") as b:
        # an engine move holds the one slot (a move is never interrupted)
        a.send_json({"type": "engine_move", "id": 1, "game": "connect4", "actions": [],
                     "agent": "mcts", "sims": cap})
        _receive_until(a, lambda m: m["type"] == "analysis")
        _open_analysis(b)
        queued = b.receive_json()
        assert queued["type"] == "queued" and queued["id"] == 1 and queued["ahead"] == 1
        assert queued["message"] == "waiting for a free search slot (1 search ahead)"
        _stop(a)
        # the slot is free: b's analysis runs
        assert _receive_until(b, lambda m: m["type"] == "analysis")[-1]["simulations"] >= 0
        _stop(b)


def _in_thread(function) -> threading.Thread:
    thread = threading.Thread(target=function, daemon=True)
    thread.start()
    return thread


def test_the_scheduler_serves_moves_first_and_lets_analyses_take_turns():
    scheduler = Scheduler(1, slice_seconds=3600.0)
    analysis = scheduler.ticket(urgent=False, stop=threading.Event())
    analysis.acquire()
    # another analysis waits; the running one keeps its slot within its time slice
    other_stop = threading.Event()
    other = scheduler.ticket(urgent=False, stop=other_stop)
    other_thread = _in_thread(other.acquire)
    assert other.waited.wait(10)
    analysis.checkpoint()
    assert scheduler.running == 1 and scheduler.waiting == 1
    # a move goes before both: the running analysis gives its slot at its next step
    move = scheduler.ticket(urgent=True, stop=threading.Event())
    moved = threading.Event()
    _in_thread(lambda: (move.acquire(), moved.set()))
    assert move.waited.wait(10) and not moved.is_set()
    paused = _in_thread(analysis.checkpoint)
    assert moved.wait(10)
    move.checkpoint()  # a move is never interrupted
    assert paused.is_alive() and other_thread.is_alive() and scheduler.running == 1
    move.release()
    other_thread.join(10)  # the analysis that waited longer runs next,
    assert not other_thread.is_alive() and paused.is_alive()  # the paused one queued behind it
    other.release()
    paused.join(10)
    assert not paused.is_alive() and scheduler.running == 1
    # a stop ends a wait
    waiter_stop = threading.Event()
    waiter = scheduler.ticket(urgent=False, stop=waiter_stop)
    failures = []
    waiting = _in_thread(lambda: _expect_stopped(waiter, failures))
    assert waiter.waited.wait(10)
    waiter_stop.set()
    waiting.join(10)
    assert failures == ["stopped"] and scheduler.waiting == 0
    analysis.release()
    assert scheduler.running == 0


def _expect_stopped(ticket, failures: list) -> None:
    try:
        ticket.acquire()
    except SearchStopped:
        failures.append("stopped")


@pytest.mark.parametrize("request_, reason", [
    ({"game": "connect4", "sims": 0}, "sims: expected an integer in 1..20000, got 0"),
    ({"game": "connect4", "sims": 10**9}, "sims: expected an integer in 1..20000"),
    ({"game": "connect4", "sims": True}, "sims: expected an integer"),
    ({"game": "connect4", "sims": "100"}, "sims: expected an integer"),
    ({"game": "connect4", "sims": 10, "seed": -1}, "seed: expected an integer"),
    ({"game": "connect4", "sims": 10, "actions": [7]}, "expected an action id in 0..6"),
    ({"game": "connect4", "sims": 10, "actions": "3 x"}, "expected an integer action id"),
    ({"game": "connect4", "sims": 10, "actions": {"a": 1}}, "actions: expected a list"),
    ({"game": "connect4", "sims": 10, "agent": "../../etc/passwd"}, "unknown agent"),
    ({"game": "connect4", "sims": 10, "agent": "run0/ckpt_000012.pt"}, "tictactoe"),
    ({"game": "/etc/passwd", "sims": 10}, "game '/etc/passwd': expected one of"),
    ({"game": "gym:CartPole-v1", "sims": 10}, "no board to play on"),
    ({"game": "tictactoe", "sims": 10, "actions": [0, 3, 1, 4, 2]}, "the game is over"),
])
def test_bad_requests_get_one_line_and_the_connection_goes_on(served, request_, reason):
    client, _, _ = served
    with client.websocket_connect("/ws") as ws:
        ws.send_json({"type": "engine_move", "id": 7, "agent": "mcts", **request_})
        error = ws.receive_json()
        assert error["type"] == "error" and error["id"] == 7
        assert reason in error["error"] and "\n" not in error["error"]
        ws.send_text("{not json")
        assert ws.receive_json()["error"] == "expected a JSON object"
        ws.send_json({"type": "engine_move", "id": 8, "game": "tictactoe", "agent": "mcts",
                      "sims": 10})
        assert _receive_until(ws, lambda m: m["type"] == "engine_move")[-1]["id"] == 8


def _episode_frames(ws, count: int, seed: int) -> list[dict]:
    ws.send_json({"type": "episode", "id": 3, "game": "gym:CartPole-v1", "agent": "ckpt1",
                  "sims": 4, "seed": seed})
    return [ws.receive_json() for _ in range(count)]


def test_an_episode_of_a_gymnasium_game_comes_frame_by_frame(served):
    client, _, _ = served
    with client.websocket_connect("/ws") as ws:
        frames = _episode_frames(ws, 4, seed=1)
        ws.send_json({"type": "stop"})
        ws.send_json({"type": "episode", "id": 4, "game": "gym:CartPole-v1", "agent": "mcts",
                      "sims": 4})
        rest = _receive_until(ws, lambda m: m["type"] == "error")
    assert [f["index"] for f in frames] == [0, 1, 2, 3]
    png = base64.b64decode(frames[0]["image"].split(",", 1)[1])
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    assert (width, height) == (600, 400)  # CartPole's rgb_array
    assert frames[3]["return"] == 3.0  # one reward a step
    assert "expected a checkpoint agent" in rest[-1]["error"]


def test_an_episode_replays_the_frames_the_game_renders(served):
    """The frames are the game's own rendering of the episode the checkpoint plays."""
    from selfplay.arena.players import load_player
    from selfplay.serve.boards import png_data_url

    client, root, _ = served
    with client.websocket_connect("/ws") as ws:
        frames = _episode_frames(ws, 3, seed=2)
    game = games.make("gym:CartPole-v1", render_mode="rgb_array")
    player = load_player(str(root / "cartpole.pt"), game, 4, leaves_per_step=16)
    rng = np.random.default_rng(2)
    state = game.new_initial_state(seed=2)
    for frame in frames:
        assert frame["image"] == png_data_url(state.render())
        state.apply_action(int(player.choose([state], rng)[0]))


def _one_error_line(capfd) -> str:
    out, err = capfd.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("zeroplay serve: error: "), err
    return lines[0]


def test_the_verb_refuses_bad_run_dirs_checkpoints_and_ports(tmp_path, capfd):
    assert main(["serve", "--run-dir", str(tmp_path / "missing")]) == 2
    assert "no such directory" in _one_error_line(capfd)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["serve", "--checkpoint", str(bad)]) == 2
    assert "not a torch file" in _one_error_line(capfd)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["serve", "--port", str(port)]) == 2
        assert "cannot listen on 127.0.0.1" in _one_error_line(capfd)
    with pytest.raises(SystemExit):
        main(["serve", "--port", "70000"])
