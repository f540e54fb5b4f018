"""``zeroplay serve`` in a real browser: Debian's headless Chromium driven by Selenium (the driver
at /usr/bin/chromedriver, nothing downloaded). One server process for the module.

Screenshots of each view go to $ZEROPLAY_SCREENSHOTS (``ZEROPLAY_SCREENSHOTS=docs`` refreshes
the README's), else to a temporary directory."""

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.selfplay import serve_fixtures

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
if not (Path(CHROMIUM).exists() and Path(CHROMEDRIVER).exists()):
    if os.environ.get("ZEROPLAY_REQUIRE_BROWSER"):
        raise RuntimeError(f"{CHROMIUM} and {CHROMEDRIVER} are needed: apt-get install -y "
                           f"chromium chromium-driver")
    pytest.skip("no Chromium here: apt-get install -y chromium chromium-driver",
                allow_module_level=True)

os.environ["SE_OFFLINE"] = "true"  # Selenium Manager must never try to download anything
from selenium import webdriver  # noqa: E402
from selenium.common.exceptions import StaleElementReferenceException  # noqa: E402
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

# The engine move's latency and the analysis updates a second are timings: the two tests
# below print them and bench/serve.py, which runs those tests, checks them against their
# targets; timed assertions on a shared machine fail without anything being wrong.
ROOT = Path(__file__).resolve().parents[2]
_SCRIPT = Path(sys.executable).with_name("zeroplay")
ZEROPLAY = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "selfplay.cli"]


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``zeroplay serve`` in a subprocess, restartable on the same port."""

    def __init__(self, args: list[str], log: Path):
        self.args = args
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = log
        self.process = None

    def start(self) -> None:
        self.process = subprocess.Popen(
            [*ZEROPLAY, "serve", "--port", str(self.port), *self.args],
            stdout=subprocess.DEVNULL, stderr=open(self.log, "a"), cwd=ROOT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert self.process.poll() is None, self.log.read_text()
            try:
                urllib.request.urlopen(self.url + "/api/catalog", timeout=1).read()
                return
            except OSError:
                time.sleep(0.2)
        raise AssertionError(f"zeroplay serve did not start: {self.log.read_text()}")

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    run = serve_fixtures.run_dir(root / "tictactoe-run")
    # the connect4 default config's net (5 blocks x 64 channels), freshly initialised
    default_c4 = serve_fixtures.checkpoint(root / "connect4-default.pt", "connect4")
    cartpole = serve_fixtures.checkpoint(root / "cartpole-muzero.pt", "gym:CartPole-v1",
                                         ["network.hidden=16"], algorithm="muzero")
    server = ServerProcess(["--run-dir", str(run), "--checkpoint", str(default_c4),
                            "--checkpoint", str(cartpole), "--max-sims", "200000"],
                           root / "serve.log")
    server.start()
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for argument in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                     "--disable-gpu", "--window-size=1280,900", "--disable-extensions"):
        options.add_argument(argument)
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=options)
    shots = Path(os.environ.get("ZEROPLAY_SCREENSHOTS") or root / "shots")
    shots.mkdir(parents=True, exist_ok=True)
    try:
        driver.get(server.url)
        yield driver, server, run, root, shots
    finally:
        driver.quit()
        server.stop()


def _wait(driver, condition, timeout=15, message=""):
    return WebDriverWait(driver, timeout, poll_frequency=0.01).until(
        lambda d: condition(d), message)


def _js(driver, script, *args):
    return driver.execute_script(script, *args)


def _view(driver, name):
    driver.find_element(By.CSS_SELECTOR, f'#tabs button[data-view="{name}"]').click()
    _wait(driver, lambda d: d.find_element(By.ID, f"view-{name}").is_displayed())
    _wait(driver, lambda d: d.find_element(By.ID, "connection").get_attribute("data-state")
          == "open")


def _select(driver, element_id, value):
    _js(driver, "const s = document.getElementById(arguments[0]); s.value = arguments[1];"
                "s.dispatchEvent(new Event('change'));", element_id, value)


def _set(driver, element_id, value):
    element = driver.find_element(By.ID, element_id)
    element.clear()
    element.send_keys(str(value))
    _js(driver, "document.getElementById(arguments[0]).dispatchEvent(new Event('change'))",
        element_id)


def _moves(driver, board_id):
    return int(driver.find_element(By.ID, board_id).get_attribute("data-moves"))


def _cell(driver, board_id, cell):
    return driver.find_element(By.CSS_SELECTOR, f'#{board_id} .cell[data-cell="{cell}"]')


def _click(driver, board_id, cell):
    """Clicks a cell; a board redrawn between finding the cell and clicking it is retried."""
    for _ in range(20):
        try:
            return _cell(driver, board_id, cell).click()
        except StaleElementReferenceException:
            time.sleep(0.05)
    raise AssertionError(f"cell {cell} of {board_id} kept being redrawn")


def _new_play_game(driver, game, agent, sims):
    _view(driver, "play")
    _select(driver, "play-game", game)
    _select(driver, "play-agent", agent)
    _set(driver, "play-sims", sims)
    _select(driver, "play-side", "0")
    driver.find_element(By.ID, "play-new").click()
    # The first game of a kind loads its agent (a checkpoint: torch, OpenVINO's compile, numba's
    # kernels on a cold cache): on a busy CI machine that once took over 15 s. The engine's
    # move is what the timing tests measure, from the click after this.
    _wait(driver, lambda d: _moves(d, "play-board") == 0
          and _js(d, "return zp.positions.play.game") == game, timeout=60)


def test_a_connect4_click_gets_a_legal_engine_move(setup):
    driver, server, *_, shots = setup
    _new_play_game(driver, "connect4", "ckpt0", 400)  # the default net, 400 simulations
    timings = []
    for column in (3, 2):
        before = _js(driver, "return zp.engineMoves.length")
        started = time.monotonic()
        _click(driver, "play-board", column)
        _wait(driver, lambda d: _js(d, "return zp.engineMoves.length") > before, timeout=30)
        timings.append(time.monotonic() - started)
        position = _js(driver, "return zp.positions.play")
        move = _js(driver, "return zp.engineMoves[zp.engineMoves.length - 1]")
        assert position["actions"][-2] == column
        assert position["actions"][-1] == move["action"] and 0 <= move["action"] < 7
        discs = driver.find_elements(By.CSS_SELECTOR, "#play-board .cell.p1, #play-board .cell.p2")
        assert len(discs) == len(position["actions"])
        assert driver.find_element(By.ID, "play-thinking").get_attribute("hidden")
    page_ms = [m["sinceClick"] for m in _js(driver, "return zp.engineMoves")[-2:]]
    print(f"\nfirst engine move at 400 simulations (default net): {timings[0]:.3f} s measured "
          f"by the test from the click, {page_ms[0] / 1000:.3f} s by the page; the second "
          f"{timings[1]:.3f} s")
    driver.save_screenshot(str(shots / "serve-play.png"))


def test_an_illegal_click_is_refused_visibly(setup):
    driver, *_ = setup
    _new_play_game(driver, "tictactoe", "mcts", 50)
    _click(driver, "play-board", 4)
    _wait(driver, lambda d: _moves(d, "play-board") == 2)
    taken = _js(driver, "return zp.positions.play.actions[1]")
    _click(driver, "play-board", taken)  # the engine's cell
    message = driver.find_element(By.ID, "play-message")
    _wait(driver, lambda d: "illegal here" in message.text)
    assert message.text.startswith("refused: move 3 ") and message.get_attribute("data-kind") == "refused"
    assert "refused" in _cell(driver, "play-board", taken).get_attribute("class")
    assert _moves(driver, "play-board") == 2  # nothing played


def _analyse(driver, moves, sims, seed, agent="mcts"):
    _view(driver, "analyse")
    _select(driver, "analyse-game", "connect4")
    _select(driver, "analyse-agent", agent)
    _set(driver, "analyse-moves", moves)
    driver.find_element(By.ID, "analyse-set").click()
    _wait(driver, lambda d: _js(d, "return zp.positions.analyse.actions.join(' ')") == moves)
    _set(driver, "analyse-sims", sims)
    _set(driver, "analyse-seed", seed)
    driver.find_element(By.ID, "analyse-start").click()


def test_the_heat_map_sums_to_one_and_matches_zeroplay_analyze(setup):
    driver, server, *_, shots = setup
    moves, sims, seed = "3 3 2", 2000, 7
    _analyse(driver, moves, sims, seed)
    _wait(driver, lambda d: "done" in d.find_element(By.ID, "analyse-state").text, timeout=60)
    final = _js(driver, "return zp.analyses[zp.analyses.length - 1]")
    shares = {int(c.get_attribute("data-cell")): float(c.get_attribute("data-share"))
              for c in driver.find_elements(By.CSS_SELECTOR, "#analyse-board .cell[data-share]")}
    assert abs(sum(shares.values()) - 1.0) < 1e-9
    answer = subprocess.run([*ZEROPLAY, "analyze", "connect4", "--sims", str(sims), "--seed",
                             str(seed)], input=moves + "\n", capture_output=True, text=True,
                            check=True, cwd=ROOT)
    expected = json.loads(answer.stdout.splitlines()[0])
    assert final["visits"] == expected["visits"] and final["value"] == expected["value"]
    position = _js(driver, "return zp.positions.analyse")
    total = sum(expected["visits"])
    for action, visits in enumerate(expected["visits"]):
        cell = position["action_cells"][action]
        assert shares.get(cell, 0.0) == pytest.approx(visits / total, abs=1e-12)
    assert driver.find_element(By.ID, "analyse-pv").text.split()[0] == str(expected["best_action"])


def test_analysis_updates_while_a_search_runs(setup):
    driver, server, *_, shots = setup
    _analyse(driver, "3", "", 0)  # until stopped
    _wait(driver, lambda d: _js(d, "return zp.analyses.length && "
                                   "!zp.analyses[zp.analyses.length - 1].done"))
    count = _js(driver, "return zp.analyses.length")
    time.sleep(3.0)
    updates = (_js(driver, "return zp.analyses.length") - count) / 3.0
    value_width = driver.find_element(By.ID, "analyse-value-fill").get_attribute("style")
    driver.save_screenshot(str(shots / "serve-analyse.png"))
    driver.find_element(By.ID, "analyse-stop").click()
    _wait(driver, lambda d: d.find_element(By.ID, "analyse-state").text == "stopped")
    last = _js(driver, "return zp.analyses[zp.analyses.length - 1]")
    print(f"\nanalysis updates in the browser: {updates:.1f} per second "
          f"({last['sims_per_s']:.0f} simulations/s)")
    assert "width" in value_width and len(last["pv"]) >= 2


def _receive_until_stopped(ws) -> list[dict]:
    messages = []
    while not messages or messages[-1]["type"] != "stopped":
        messages.append(json.loads(ws.recv(timeout=60)))
    return messages


def test_an_engine_move_arrives_while_two_other_pages_analyse(setup):
    """Two other connections analyse connect4 until stopped (pure MCTS) while the page asks for
    an engine move at 400 simulations: the move arrives while both still run (how fast is a
    timing: bench/serve.py --load measures it beside 0, 2 and 8 analyses)."""
    from websockets.sync.client import connect

    driver, server, *_ = setup
    _new_play_game(driver, "connect4", "mcts", 400)
    url = server.url.replace("http://", "ws://") + "/ws"
    with connect(url) as first, connect(url) as second:
        for ws in (first, second):
            ws.send(json.dumps({"type": "analyse", "id": 1, "game": "connect4", "actions": [],
                                "agent": "mcts", "sims": None, "seed": 0}))
            assert json.loads(ws.recv(timeout=60))["type"] in ("analysis", "queued")
        before = _js(driver, "return zp.engineMoves.length")
        _click(driver, "play-board", 3)
        _wait(driver, lambda d: _js(d, "return zp.engineMoves.length") > before, timeout=120)
        position = _js(driver, "return zp.positions.play")
        assert position["actions"][0] == 3 and 0 <= position["actions"][1] < 7
        # the analyses were still running: each ends only now, at its page's stop
        for ws in (first, second):
            ws.send(json.dumps({"type": "stop"}))
            messages = _receive_until_stopped(ws)
            assert not any(m.get("done") for m in messages)


def test_the_training_view_draws_the_runs_points_and_follows_the_run(setup):
    driver, server, run, *_ = setup
    # two polls asked for at once (the tab and the timer's tick, on a busy machine) must not
    # append the run's records twice: a CI run once drew every point doubled
    _js(driver, "const b = document.querySelector('#tabs button[data-view=\"training\"]');"
                "b.click(); b.click();")
    _view(driver, "training")
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    _wait(driver, lambda d: _js(d, "return zp.training.records.length > 0 && "
                                   "zp.training.polling === null"))
    assert _js(driver, "return zp.training.records.length") == len(records)

    def points(name, label):
        return _js(driver, "const d = zp.charts[arguments[0]].data.datasets.find("
                           "s => s.label === arguments[1]); return d ? d.data : null;",
                   name, label)

    elo = [{"x": r["step"], "y": r["arena/elo"]} for r in records if "arena/elo" in r]
    _wait(driver, lambda d: points("elo", "Elo") == elo)
    lower = [r["arena/elo_lower"] for r in records if "arena/elo_lower" in r]
    assert [p["y"] for p in points("elo", "95% lower")] == lower
    loss = [r["step"] for r in records if "loss/policy_loss" in r]
    assert [p["x"] for p in points("loss", "policy_loss")] == loss
    speed = [r["selfplay/positions_per_s"] for r in records if "selfplay/positions_per_s" in r]
    assert [p["y"] for p in points("speed", "self-play positions/s")] == speed
    driver.save_screenshot(str(setup[4] / "serve-training.png"))
    assert driver.find_element(By.ID, "training-pons-none").is_displayed()  # none logged
    # the run goes on: new lines are drawn without a reload (Pons rates too, once logged)
    with open(run / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 20, "time": records[-1]["time"] + 30,
                            "arena/elo": 42.0, "arena/elo_lower": 10.0,
                            "arena/elo_upper": 74.0,
                            "eval/pons_L3_R1_mistake_rate": 0.25}) + "\n")
    _wait(driver, lambda d: points("elo", "Elo")[-1] == {"x": 20, "y": 42.0}, timeout=10)
    assert points("pons", "eval/pons_L3_R1_mistake_rate") == [{"x": 20, "y": 0.25}]
    assert not driver.find_element(By.ID, "training-pons-none").is_displayed()
    _select(driver, "training-x", "minutes")
    minutes = points("elo", "Elo")[-1]["x"]
    assert minutes == pytest.approx((records[-1]["time"] + 30 - records[0]["time"]) / 60)


def test_the_replay_view_steps_through_a_kept_arena_game(setup):
    driver, server, run, root, shots = setup
    _view(driver, "replay")
    _wait(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#replay-games tr"))
    kept = [json.loads(line) for line in (run / "games.jsonl").read_text().splitlines()]
    rows = driver.find_elements(By.CSS_SELECTOR, "#replay-games tr")
    assert len(rows) == len(kept)
    arena = next(i for i, g in enumerate(reversed(kept)) if g["kind"] == "arena")
    rows[arena].click()
    game = list(reversed(kept))[arena]
    _wait(driver, lambda d: _moves(d, "replay-board") == len(game["actions"]))
    slider = driver.find_element(By.ID, "replay-slider")
    assert int(slider.get_attribute("max")) == len(game["actions"])
    for ply in (0, 3):
        _js(driver, "const s = document.getElementById('replay-slider'); s.value = arguments[0];"
                    "s.dispatchEvent(new Event('input'));", ply)
        _wait(driver, lambda d: _moves(d, "replay-board") == ply)
        stones = driver.find_elements(By.CSS_SELECTOR, "#replay-board .cell.p1, #replay-board .cell.p2")
        assert sorted(int(s.get_attribute("data-cell")) for s in stones) == sorted(game["actions"][:ply])
    driver.save_screenshot(str(shots / "serve-replay.png"))


def test_an_episode_plays_frame_by_frame(setup):
    driver, server, run, root, shots = setup
    _view(driver, "episodes")
    _select(driver, "episode-game", "gym:CartPole-v1")
    _set(driver, "episode-sims", 4)
    driver.find_element(By.ID, "episode-start").click()
    _wait(driver, lambda d: int(_js(d, "return document.getElementById('episode-slider').max"))
          >= 5, timeout=30)
    driver.find_element(By.ID, "episode-stop").click()
    image = driver.find_element(By.ID, "episode-frame")
    assert image.get_attribute("src").startswith("data:image/png;base64,")
    assert _js(driver, "return arguments[0].naturalWidth", image) == 600
    driver.save_screenshot(str(shots / "serve-episodes.png"))


def test_a_path_outside_the_served_run_directories_is_refused(setup):
    driver, server, run, root, _ = setup
    (root / "outside.jsonl").write_text('{"secret": 1}\n')
    answers = _js(driver, """
        const urls = arguments[0];
        return Promise.all(urls.map(async (url) => {
            const r = await fetch(url);
            return [r.status, await r.text()];
        }));""", ["/api/runs/run0/..%2F..%2Foutside.jsonl", f"/api/runs/{root}/metrics",
                  "/api/runs/run1/metrics", "/static/..%2F..%2Ftrain.py"])
    for status, text in answers:
        assert status == 404 and "secret" not in text and "Traceback" not in text
        assert len(json.loads(text)["error"].splitlines()) == 1
    driver.get(server.url + "/api/runs/run9/metrics")
    assert "unknown run 'run9'" in driver.find_element(By.TAG_NAME, "body").text
    driver.get(server.url)
    _wait(driver, lambda d: d.find_element(By.ID, "connection").get_attribute("data-state")
          == "open")


def test_after_a_server_restart_the_page_reconnects_and_keeps_its_position(setup):
    driver, server, *_ = setup
    _new_play_game(driver, "tictactoe", "mcts", 50)
    _click(driver, "play-board", 0)
    _wait(driver, lambda d: _moves(d, "play-board") == 2)
    actions = _js(driver, "return zp.positions.play.actions")
    connects = _js(driver, "return zp.connects")
    server.stop()
    _wait(driver, lambda d: d.find_element(By.ID, "connection").get_attribute("data-state")
          != "open")
    server.start()
    _wait(driver, lambda d: _js(d, "return zp.connects") > connects, timeout=30)
    _wait(driver, lambda d: d.find_element(By.ID, "connection").text == "connected")
    assert _js(driver, "return zp.positions.play.actions") == actions
    assert _moves(driver, "play-board") == 2
    # and it plays on with the new server
    free = next(c for c in range(9) if c not in actions)
    _click(driver, "play-board", free)
    _wait(driver, lambda d: _moves(d, "play-board") >= 4 or
          _js(d, "return zp.positions.play.terminal"))


def test_a_late_answer_for_an_earlier_game_does_not_replace_the_board(setup):
    driver, *_ = setup
    _new_play_game(driver, "connect4", "mcts", 50)
    # The page's answers for tic-tac-toe positions are held back 1.5 s: switching to
    # tic-tac-toe and straight back to connect4 gets connect4's answer first.
    _js(driver, """
        window.zpFetch = window.fetch;
        window.fetch = (url, options) => String(url).includes('game=tictactoe')
          ? new Promise((resolve) => setTimeout(() => resolve(window.zpFetch(url, options)), 1500))
          : window.zpFetch(url, options);""")
    try:
        _select(driver, "play-game", "tictactoe")
        _select(driver, "play-game", "connect4")
        _wait(driver, lambda d: _js(d, "return zp.positions.play.game") == "connect4")
        time.sleep(2.0)  # the held-back tic-tac-toe answer has arrived by now
        assert _js(driver, "return zp.positions.play.game") == "connect4"
        assert driver.find_element(By.ID, "play-board").get_attribute("data-game") == "connect4"
        assert driver.find_element(By.ID, "play-game").get_attribute("value") == "connect4"
    finally:
        _js(driver, "window.fetch = window.zpFetch")


def test_connected_shows_once_the_menus_are_filled(setup):
    driver, server, *_ = setup
    # The catalog's answer is held back 1.5 s on the next page load: "connected" must wait for
    # it, since a choice made before the menus are filled names an option that is not there.
    script = driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": """
        const zpFetch = window.fetch;
        window.fetch = (url, options) => String(url).includes('/api/catalog')
          ? new Promise((resolve) => setTimeout(() => resolve(zpFetch(url, options)), 1500))
          : zpFetch(url, options);"""})
    try:
        driver.get(server.url)
        _wait(driver, lambda d: d.find_element(By.ID, "connection").get_attribute("data-state")
              == "open")
        options = _js(driver, "return [...document.getElementById('play-game').options]"
                              ".map((o) => o.value)")
        assert "connect4" in options and "tictactoe" in options
    finally:
        driver.execute_cdp_cmd("Page.removeScriptToEvaluateOnNewDocument",
                               {"identifier": script["identifier"]})
        driver.get(server.url)
