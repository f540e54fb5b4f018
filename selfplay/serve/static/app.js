// zeroplay serve: the page. Plain ES module, no build step. The server knows the rules; the page
// draws what /api/position describes and asks the WebSocket for searches.

const $ = (id) => document.getElementById(id);
const STORE = "zeroplay.page.v1";

// What the page keeps across reloads and server restarts (localStorage).
const saved = JSON.parse(localStorage.getItem(STORE) || "{}");
const page = {
  view: saved.view || "play",
  play: { game: "connect4", agent: "mcts", sims: 400, side: 0, actions: [], ...(saved.play || {}) },
  analyse: { game: "connect4", agent: "mcts", sims: "", seed: 0, actions: [], ...(saved.analyse || {}) },
  replayRun: saved.replayRun || null,
  trainingRun: saved.trainingRun || null,
  trainingX: saved.trainingX || "step",
};
function persist() {
  localStorage.setItem(STORE, JSON.stringify({
    view: page.view, play: page.play, analyse: page.analyse, replayRun: page.replayRun,
    trainingRun: page.trainingRun, trainingX: page.trainingX,
  }));
}

// For the browser tests and the curious: what the page has seen.
const zp = (window.zp = {
  catalog: null, positions: {}, analyses: [], updateTimes: [], engineMoves: [], charts: {},
  connects: 0, lastError: null,
});

// --- HTTP ------------------------------------------------------------------------------

async function api(path) {
  const response = await fetch(path, { cache: "no-store" });
  const body = await response.json().catch(() => ({ error: `HTTP ${response.status}` }));
  if (!response.ok) throw new Error(body.error || `HTTP ${response.status}`);
  return body;
}

async function fetchPosition(game, actions) {
  return api(`/api/position?game=${encodeURIComponent(game)}&actions=${actions.join(",")}`);
}

// --- WebSocket with reconnection -------------------------------------------------------

const socket = {
  ws: null, nextId: 1, handlers: new Map(), pending: null, retry: 250,
  connect() {
    const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`;
    const ws = new WebSocket(url);
    this.ws = ws;
    setConnection("connecting");
    ws.onopen = () => {
      this.retry = 250;
      zp.connects += 1;
      onReconnect();
    };
    ws.onmessage = (event) => {
      const message = JSON.parse(event.data);
      const handler = this.handlers.get(message.id);
      if (handler) handler(message);
    };
    ws.onclose = () => {
      if (this.ws !== ws) return;
      setConnection("closed");
      setTimeout(() => this.connect(), this.retry);
      this.retry = Math.min(this.retry * 2, 2000);
    };
  },
  // One request at a time per page (the server runs one search per connection).
  request(message, handler) {
    const id = this.nextId++;
    if (message.type !== "engine_move" && play.thinking) {  // the engine move is given up
      play.thinking = false;
      renderPlay();
    }
    this.handlers.clear();
    this.handlers.set(id, handler);
    this.pending = { ...message, id };
    this.sendPending();
    return id;
  },
  sendPending() {
    if (this.pending && this.ws && this.ws.readyState === WebSocket.OPEN) {
      this.ws.send(JSON.stringify(this.pending));
    }
  },
  done(id) {
    if (this.pending && this.pending.id === id) this.pending = null;
  },
  stop() {
    this.pending = null;
    this.handlers.clear();
    if (this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify({ type: "stop" }));
  },
};

function setConnection(state) {
  const el = $("connection");
  el.dataset.state = state;
  el.textContent = { open: "connected", closed: "reconnecting…", connecting: "connecting…" }[state];
}

async function onReconnect() {
  // The server may have restarted: reload what it serves and redraw the kept positions; a
  // request that was under way is sent again.
  // "connected" is shown once the catalog has filled the menus: a choice made before that
  // would name an option that does not exist yet.
  try {
    await loadCatalog();
    await Promise.all([showPlay(), showAnalyse()]);
  } catch (error) {
    zp.lastError = String(error);
  }
  if (socket.ws && socket.ws.readyState === WebSocket.OPEN) setConnection("open");
  socket.sendPending();
}

// --- boards ----------------------------------------------------------------------------

function boardClass(game) {
  return { connect4: "", tictactoe: "tictactoe", othello: "square", gomoku: "wood small" }[game] || "";
}

// Draws `position` into `el`; `onAction(action, cellElement)` gets clicks; `shares` [A] overlays
// the heat map (visit shares by action).
function drawBoard(el, position, onAction, shares) {
  el.className = `board ${boardClass(position.game)}`;
  el.style.gridTemplateColumns = `repeat(${position.cols}, auto)`;
  el.dataset.game = position.game;
  el.dataset.moves = position.actions.length;
  const last = position.actions.length ? position.actions[position.actions.length - 1] : null;
  const lastCell = last === null ? null : position.action_cells[last];
  const fragment = document.createDocumentFragment();
  const shareAt = new Map();
  if (shares) {
    shares.forEach((share, action) => {
      const cell = position.action_cells[action];
      if (cell !== null && cell !== undefined && share > 0) shareAt.set(cell, share);
    });
  }
  for (let i = 0; i < position.rows * position.cols; i++) {
    const cell = document.createElement("div");
    const row = Math.floor(i / position.cols), col = i % position.cols;
    cell.className = "cell" + (position.cells[i] === 1 ? " p1" : position.cells[i] === 2 ? " p2" : "");
    if (position.game !== "connect4" && i === lastCell) cell.classList.add("last");
    cell.dataset.cell = i;
    cell.dataset.row = row;
    cell.dataset.col = col;
    if (shareAt.has(i)) {
      const share = shareAt.get(i);
      const heat = document.createElement("div");
      heat.className = "heat";
      heat.style.setProperty("--share", Math.min(0.15 + 0.85 * share, 1).toFixed(3));
      const label = document.createElement("span");
      label.className = "share";
      label.textContent = `${(100 * share).toFixed(share >= 0.1 ? 0 : 1)}%`;
      cell.dataset.share = share;
      cell.append(heat, label);
    }
    cell.addEventListener("click", () => {
      const action = position.column_moves ? col : i;
      onAction(action, cell);
    });
    fragment.append(cell);
  }
  el.replaceChildren(fragment);
}

function refuse(messageEl, cellEl, text) {
  messageEl.textContent = text;
  messageEl.dataset.kind = "refused";
  if (cellEl) {
    cellEl.classList.remove("refused");
    void cellEl.offsetWidth;
    cellEl.classList.add("refused");
  }
}

function clearMessage(messageEl) {
  messageEl.textContent = "";
  delete messageEl.dataset.kind;
}

function fillSelect(select, options, value) {
  select.replaceChildren(...options.map(([v, label]) => new Option(label, v)));
  if (options.some(([v]) => v === value)) select.value = value;
  return select.value;
}

function agentsFor(game) {
  return zp.catalog.agents.filter((a) => a.game === null || a.game === game).map((a) => [a.id, a.label]);
}

function gameInfo(name) {
  return zp.catalog.games.find((g) => g.name === name);
}

function readSims(input, fallback) {
  const text = input.value.trim();
  if (text === "") return fallback;
  const value = Number(text);
  return Number.isInteger(value) ? value : text;  // the server refuses what is not an integer
}

const SIDE_NAMES = ["first player", "second player"];

function describeResult(position, humanSide) {
  if (!position.terminal) return `${SIDE_NAMES[position.to_play]} to move`;
  const r = position.returns;
  if (r[0] === r[1]) return "game over: draw";
  const winner = r[0] > r[1] ? 0 : 1;
  if (humanSide === undefined) return `game over: ${SIDE_NAMES[winner]} wins`;
  return winner === humanSide ? "game over: you win" : "game over: the engine wins";
}

// --- Play ------------------------------------------------------------------------------

const play = { position: null, thinking: false };

// Requests for a board's position can overlap (a reconnect's redraw, a game changed quickly)
// and their answers arrive in any order: a board draws only the answer to its latest request.
const boardRequests = { play: 0, analyse: 0, replay: 0 };

async function latestPosition(board, fetching) {
  const ticket = ++boardRequests[board];
  const position = await fetching;
  return ticket === boardRequests[board] ? position : null;
}

// The kept position of a view (`page.play`, `page.analyse`); the initial one where the server
// no longer accepts it.
async function keptPosition(state) {
  try {
    return await fetchPosition(state.game, state.actions);
  } catch (error) {
    state.actions = [];
    return fetchPosition(state.game, []);
  }
}

async function showPlay() {
  const position = await latestPosition("play", keptPosition(page.play));
  if (!position) return;
  play.position = position;
  renderPlay();
  maybeEngineMove();
}

function renderPlay(shares) {
  const position = play.position;
  zp.positions.play = position;
  drawBoard($("play-board"), position, playClick, shares);
  $("play-status").textContent = describeResult(position, page.play.side);
  $("play-pass").hidden = !(position.pass_action !== null && position.legal.includes(position.pass_action));
  $("play-thinking").hidden = !play.thinking;
}

function humanToMove() {
  const p = play.position;
  return p && !p.terminal && p.to_play === page.play.side;
}

async function playClick(action, cellEl) {
  const clicked = performance.now();
  const message = $("play-message");
  if (play.thinking) return refuse(message, cellEl, "wait: the engine is thinking");
  if (play.position.terminal) return refuse(message, cellEl, "the game is over: start a new game");
  if (!humanToMove()) return refuse(message, cellEl, "not your turn");
  let position;
  try {
    position = await latestPosition("play", fetchPosition(page.play.game, [...page.play.actions, action]));
  } catch (error) {
    return refuse(message, cellEl, `refused: ${error.message}`);
  }
  if (!position) return;
  play.position = position;
  clearMessage(message);
  zp.clickedAt = clicked;
  page.play.actions = play.position.actions;
  persist();
  renderPlay();
  maybeEngineMove();
}

function maybeEngineMove() {
  const p = play.position;
  if (!p || p.terminal || p.to_play === page.play.side || play.thinking) return;
  play.thinking = true;
  renderPlay();
  const requested = performance.now();
  const request = {
    type: "engine_move", game: page.play.game, actions: p.actions, agent: page.play.agent,
    sims: readSims($("play-sims"), 400), seed: p.actions.length,
  };
  socket.request(request, (message) => {
    if (message.type === "engine_move") {
      socket.done(message.id);
      play.thinking = false;
      boardRequests.play += 1;  // a position fetched before the engine's move is out of date
      play.position = message.position;
      page.play.actions = message.position.actions;
      persist();
      renderPlay();
      const drawn = performance.now();
      zp.engineMoves.push({ action: message.action, ms: drawn - requested,
                            sinceClick: zp.clickedAt ? drawn - zp.clickedAt : null });
    } else if (message.type === "analysis" && message.done) {
      const total = message.visits.reduce((a, b) => a + b, 0);
      $("play-engine").textContent = `engine: best ${message.best_action}, value ${message.value.toFixed(2)} ` +
        `for the engine, ${total} simulations at ${Math.round(message.sims_per_s)}/s`;
    } else if (message.type === "error") {
      socket.done(message.id);
      play.thinking = false;
      renderPlay();
      refuse($("play-message"), null, `engine: ${message.error}`);
    }
  });
}

function playControls() {
  $("play-game").addEventListener("change", (e) => {
    stopEngine();
    page.play.game = e.target.value;
    page.play.actions = [];
    refreshAgents();
    persist();
    showPlay();
  });
  $("play-agent").addEventListener("change", (e) => { page.play.agent = e.target.value; persist(); });
  $("play-sims").addEventListener("change", (e) => { page.play.sims = e.target.value; persist(); });
  $("play-side").addEventListener("change", (e) => {
    page.play.side = Number(e.target.value);
    newGame();
  });
  $("play-new").addEventListener("click", newGame);
  $("play-undo").addEventListener("click", takeBack);
  $("play-pass").addEventListener("click", () => playClick(play.position.pass_action, null));
  $("play-sims").value = page.play.sims;
  $("play-side").value = String(page.play.side);
}

// Back to the last earlier position where it is your move (or the start).
async function takeBack() {
  stopEngine();
  let actions = [...page.play.actions];
  let position = null;
  while (actions.length) {
    actions = actions.slice(0, -1);
    position = await fetchPosition(page.play.game, actions);
    if (position.to_play === page.play.side) break;
  }
  page.play.actions = actions;
  persist();
  clearMessage($("play-message"));
  $("play-engine").textContent = "";
  showPlay();
}

function stopEngine() {
  if (play.thinking) socket.stop();
  play.thinking = false;
}

function newGame() {
  stopEngine();
  page.play.actions = [];
  persist();
  clearMessage($("play-message"));
  $("play-engine").textContent = "";
  showPlay();
}

// --- Analyse ---------------------------------------------------------------------------

const analyse = { position: null, running: false, last: null };

async function showAnalyse() {
  const position = await latestPosition("analyse", keptPosition(page.analyse));
  if (!position) return;
  analyse.position = position;
  $("analyse-moves").value = analyse.position.actions.join(" ");
  renderAnalyse(null);
  if (analyse.running) startAnalysis();
}

function renderAnalyse(message) {
  const position = analyse.position;
  zp.positions.analyse = position;
  let shares = null;
  if (message && message.visits) {
    const total = message.visits.reduce((a, b) => a + b, 0);
    if (total > 0) shares = message.visits.map((v) => v / total);
  }
  drawBoard($("analyse-board"), position, analyseClick, shares);
  $("analyse-pass").hidden = !(position.pass_action !== null && position.legal.includes(position.pass_action));
  $("analyse-to-play").textContent = position.terminal ? describeResult(position) : SIDE_NAMES[position.to_play];
  if (!message) {
    $("analyse-value").textContent = "";
    $("analyse-value-fill").style.width = "50%";
    $("analyse-pv").textContent = "";
    return;
  }
  const value = message.value;
  $("analyse-value").textContent = `${value >= 0 ? "+" : ""}${value.toFixed(3)}`;
  $("analyse-value-fill").style.width = `${(50 * (Math.max(-1, Math.min(1, value)) + 1)).toFixed(1)}%`;
  $("analyse-pv").textContent = message.pv.join(" ");
  $("analyse-sims-done").textContent = message.simulations;
  $("analyse-rate").textContent = Math.round(message.sims_per_s);
}

function updatesPerSecond() {
  const now = performance.now();
  zp.updateTimes = zp.updateTimes.filter((t) => now - t < 1000);
  return zp.updateTimes.length;
}

function startAnalysis() {
  const position = analyse.position;
  if (position.terminal) {
    analyse.running = false;
    return refuse($("analyse-message"), null, "the game is over in this position; nothing to analyse");
  }
  analyse.running = true;
  clearMessage($("analyse-message"));
  $("analyse-state").textContent = "searching…";
  const sims = readSims($("analyse-sims"), null);
  const seed = readSims($("analyse-seed"), 0);
  const request = { type: "analyse", game: page.analyse.game, actions: position.actions,
                    agent: page.analyse.agent, sims, seed };
  const started = performance.now();
  socket.request(request, (message) => {
    if (message.type === "analysis") {
      zp.updateTimes.push(performance.now());
      zp.analyses.push({ ...message, request, at: performance.now() - started });
      if (zp.analyses.length > 2000) zp.analyses.splice(0, 1000);
      $("analyse-updates").textContent = updatesPerSecond();
      analyse.last = message;
      renderAnalyse(message);
      if (message.done) {
        socket.done(message.id);
        analyse.running = false;
        $("analyse-state").textContent = `done: best move ${message.best_action}`;
      }
    } else if (message.type === "stopped") {
      socket.done(message.id);
      analyse.running = false;
      $("analyse-state").textContent = "stopped";
    } else if (message.type === "error") {
      socket.done(message.id);
      analyse.running = false;
      $("analyse-state").textContent = "";
      refuse($("analyse-message"), null, message.error);
    }
  });
}

async function setAnalysePosition(actions, cellEl) {
  let position;
  try {
    position = await latestPosition("analyse", fetchPosition(page.analyse.game, actions));
  } catch (error) {
    return refuse($("analyse-message"), cellEl, `refused: ${error.message}`);
  }
  if (!position) return;
  analyse.position = position;
  clearMessage($("analyse-message"));
  page.analyse.actions = analyse.position.actions;
  persist();
  $("analyse-moves").value = analyse.position.actions.join(" ");
  renderAnalyse(null);
  if (analyse.running) startAnalysis();
}

function analyseClick(action, cellEl) {
  setAnalysePosition([...page.analyse.actions, action], cellEl);
}

function analyseControls() {
  $("analyse-game").addEventListener("change", (e) => {
    socket.stop();
    analyse.running = false;
    page.analyse.game = e.target.value;
    page.analyse.actions = [];
    refreshAgents();
    persist();
    showAnalyse();
  });
  $("analyse-agent").addEventListener("change", (e) => { page.analyse.agent = e.target.value; persist(); });
  $("analyse-start").addEventListener("click", startAnalysis);
  $("analyse-stop").addEventListener("click", () => {
    socket.stop();
    analyse.running = false;
    $("analyse-state").textContent = "stopped";
  });
  $("analyse-set").addEventListener("click", () => {
    const text = $("analyse-moves").value.trim();
    const tokens = text ? text.split(/[\s,]+/) : [];
    if (!tokens.every((t) => /^\d+$/.test(t))) {
      return refuse($("analyse-message"), null, "moves: expected action ids separated by spaces or commas");
    }
    setAnalysePosition(tokens.map(Number), null);
  });
  $("analyse-undo").addEventListener("click", () => setAnalysePosition(page.analyse.actions.slice(0, -1), null));
  $("analyse-clear").addEventListener("click", () => setAnalysePosition([], null));
  $("analyse-pass").addEventListener("click", () => analyseClick(analyse.position.pass_action, null));
  $("analyse-sims").value = page.analyse.sims;
  $("analyse-seed").value = page.analyse.seed;
  $("analyse-sims").addEventListener("change", (e) => { page.analyse.sims = e.target.value; persist(); });
  $("analyse-seed").addEventListener("change", (e) => { page.analyse.seed = e.target.value; persist(); });
}

// --- Replay ----------------------------------------------------------------------------

const replay = { games: [], selected: null, positions: new Map() };

async function showReplay() {
  const run = page.replayRun;
  const body = $("replay-games");
  if (!run) {
    $("replay-message").textContent = "no run directory is served (zeroplay serve --run-dir DIR)";
    body.replaceChildren();
    return;
  }
  let data;
  try {
    data = await api(`/api/runs/${encodeURIComponent(run)}/games`);
  } catch (error) {
    if (page.replayRun === run) $("replay-message").textContent = error.message;
    return;
  }
  if (page.replayRun !== run) return;  // another run was chosen meanwhile: its answer draws
  clearMessage($("replay-message"));
  replay.games = data.games.filter((g) => gameInfo(g.game) && gameInfo(g.game).board).reverse();
  if (!replay.games.length) $("replay-message").textContent = "this run has kept no games yet";
  body.replaceChildren(...replay.games.map((g, i) => {
    const row = document.createElement("tr");
    const result = g.returns ? (g.returns[0] > g.returns[1] ? "1-0" : g.returns[0] < g.returns[1] ? "0-1" : "½-½") : "";
    for (const text of [g.kind, g.step, g.players.join(" vs "), result, g.actions.length]) {
      const cell = document.createElement("td");
      cell.textContent = text;
      row.append(cell);
    }
    row.addEventListener("click", () => selectReplay(i));
    return row;
  }));
  if (replay.games.length) selectReplay(0);
}

function selectReplay(index) {
  replay.selected = replay.games[index];
  [...$("replay-games").children].forEach((row, i) => row.classList.toggle("selected", i === index));
  const g = replay.selected;
  $("replay-title").textContent = `${g.game}, ${g.kind} at step ${g.step}: ${g.players.join(" (first) vs ")} (second)`;
  const slider = $("replay-slider");
  slider.max = g.actions.length;
  slider.value = g.actions.length;
  showReplayPly();
}

async function showReplayPly() {
  const g = replay.selected;
  if (!g) return;
  const ply = Number($("replay-slider").value);
  const actions = g.actions.slice(0, ply);
  const key = `${g.game}:${actions.join(",")}`;
  const fetching = replay.positions.has(key) ? Promise.resolve(replay.positions.get(key))
    : fetchPosition(g.game, actions).then((p) => { replay.positions.set(key, p); return p; });
  const position = await latestPosition("replay", fetching);
  if (!position) return;  // moved on meanwhile (another ply or game): the latest request draws
  drawBoard($("replay-board"), position, () => {}, null);
  $("replay-ply").textContent = `move ${ply} of ${g.actions.length}` + (ply === g.actions.length ? ` (${describeResult(position)})` : "");
}

function replayControls() {
  $("replay-run").addEventListener("change", (e) => { page.replayRun = e.target.value; persist(); showReplay(); });
  $("replay-refresh").addEventListener("click", showReplay);
  $("replay-slider").addEventListener("input", showReplayPly);
  $("replay-prev").addEventListener("click", () => { $("replay-slider").stepDown(); showReplayPly(); });
  $("replay-next").addEventListener("click", () => { $("replay-slider").stepUp(); showReplayPly(); });
}

// --- Training --------------------------------------------------------------------------

const training = (zp.training = { run: null, offset: 0, records: [], drawn: false, timer: null,
                                 polling: null, again: false });
const CHARTS = {
  elo: (r) => ({
    "Elo": r["arena/elo"], "95% lower": r["arena/elo_lower"], "95% upper": r["arena/elo_upper"],
  }),
  loss: (r) => Object.fromEntries(Object.entries(r).filter(([k]) => k.startsWith("loss/")).map(([k, v]) => [k.slice(5), v])),
  speed: (r) => ({
    "self-play positions/s": r["selfplay/positions_per_s"], "learner samples/s": r["learner/samples_per_s"],
    "Ray positions/s": r["ray/positions_per_s"],
  }),
  pons: (r) => Object.fromEntries(Object.entries(r).filter(([k]) => k.includes("mistake_rate"))),
};
const COLOURS = ["#d62828", "#2856d6", "#2a9d8f", "#f4a261", "#6a4c93", "#8d99ae", "#e76f51", "#264653"];

function makeChart(name) {
  const canvas = $(`chart-${name}`);
  return new Chart(canvas, {
    type: "scatter",
    data: { datasets: [] },
    options: {
      animation: false, responsive: true, showLine: true,
      scales: { x: { type: "linear", title: { display: true, text: "step" } }, y: { type: "linear" } },
      plugins: { legend: { position: "bottom" } },
      elements: { point: { radius: 2 }, line: { borderWidth: 1.5 } },
    },
  });
}

function xOf(record, first) {
  if (page.trainingX === "minutes") {
    if (typeof record.time !== "number") return null;
    return (record.time - first) / 60;
  }
  return record.step;
}

function redrawCharts() {
  const first = training.records.find((r) => typeof r.time === "number");
  const t0 = first ? first.time : 0;
  for (const [name, pick] of Object.entries(CHARTS)) {
    const series = new Map();
    for (const record of training.records) {
      const x = xOf(record, t0);
      if (x === null || x === undefined) continue;
      for (const [label, y] of Object.entries(pick(record))) {
        if (typeof y !== "number" || !Number.isFinite(y)) continue;
        if (!series.has(label)) series.set(label, []);
        series.get(label).push({ x, y });
      }
    }
    const chart = zp.charts[name];
    chart.data.datasets = [...series.entries()].map(([label, data], i) => {
      const band = name === "elo" && label !== "Elo";
      return { label, data, borderColor: band ? "#9db4e0" : COLOURS[i % COLOURS.length],
               backgroundColor: band ? "rgba(157,180,224,0.25)" : COLOURS[i % COLOURS.length],
               borderDash: band ? [4, 3] : [], fill: label === "95% upper" ? "-1" : false,
               pointRadius: band ? 0 : 2 };
    });
    chart.options.scales.x.title.text = page.trainingX === "minutes" ? "wall time (minutes)" : "step";
    chart.update();
  }
  $("training-pons-none").hidden = zp.charts.pons.data.datasets.length > 0;
  $("training-status").textContent = `${training.records.length} records`;
}

// One poll at a time: two in flight (the view's tab and the timer's tick together, on a busy
// machine) would both read from the same offset and append the same records twice. A poll asked
// for meanwhile runs once the current one ends, so a change of run is never lost.
function pollTraining() {
  if (training.polling) {
    training.again = true;
    return training.polling;
  }
  training.polling = (async () => {
    do {
      training.again = false;
      await pollTrainingOnce();
    } while (training.again);
  })().finally(() => { training.polling = null; });
  return training.polling;
}

async function pollTrainingOnce() {
  const run = page.trainingRun;
  if (!run) {
    $("training-status").textContent = "no run directory is served (zeroplay serve --run-dir DIR)";
    return;
  }
  if (training.run !== run) {
    training.run = run;
    training.offset = 0;
    training.records = [];
    training.drawn = false;  // a run with no records yet still clears the last one's charts
  }
  try {
    const data = await api(`/api/runs/${encodeURIComponent(run)}/metrics?offset=${training.offset}`);
    if (data.reset) training.records = [];  // the file was replaced: start over
    training.offset = data.offset;
    if (data.records.length || data.reset || !training.drawn) {
      training.records.push(...data.records);
      training.drawn = true;
      redrawCharts();
    }
  } catch (error) {
    $("training-status").textContent = error.message;
  }
}

function trainingControls() {
  for (const name of Object.keys(CHARTS)) zp.charts[name] = makeChart(name);
  $("training-run").addEventListener("change", (e) => { page.trainingRun = e.target.value; persist(); pollTraining(); });
  $("training-x").value = page.trainingX;
  $("training-x").addEventListener("change", (e) => { page.trainingX = e.target.value; persist(); redrawCharts(); });
  training.timer = setInterval(() => { if (page.view === "training") pollTraining(); }, 2000);
}

// --- Episodes (Gymnasium games) --------------------------------------------------------

const episode = { frames: [], running: false };

function episodeControls() {
  $("episode-game").addEventListener("change", refreshEpisodeAgents);
  $("episode-start").addEventListener("click", () => {
    episode.frames = [];
    clearMessage($("episode-message"));
    const request = { type: "episode", game: $("episode-game").value, agent: $("episode-agent").value,
                      sims: readSims($("episode-sims"), 16), seed: readSims($("episode-seed"), 0) };
    socket.request(request, (message) => {
      if (message.type === "frame") {
        episode.frames.push(message);
        const slider = $("episode-slider");
        const following = Number(slider.value) >= episode.frames.length - 2;
        slider.max = episode.frames.length - 1;
        if (following) slider.value = episode.frames.length - 1;
        showFrame();
        if (message.done) socket.done(message.id);
      } else if (message.type === "error") {
        socket.done(message.id);
        refuse($("episode-message"), null, message.error);
      }
    });
  });
  $("episode-stop").addEventListener("click", () => socket.stop());
  $("episode-slider").addEventListener("input", showFrame);
}

function showFrame() {
  const frame = episode.frames[Number($("episode-slider").value)];
  if (!frame) return;
  $("episode-frame").src = frame.image;
  $("episode-info").textContent = `step ${frame.index}, return ${frame.return.toFixed(1)}${frame.done ? " (episode over)" : ""}`;
}

function refreshEpisodeAgents() {
  const game = $("episode-game").value;
  fillSelect($("episode-agent"), zp.catalog.agents.filter((a) => a.game === game).map((a) => [a.id, a.label]));
}

// --- the whole page --------------------------------------------------------------------

async function loadCatalog() {
  zp.catalog = await api("/api/catalog");
  const boards = zp.catalog.games.filter((g) => g.board).map((g) => [g.name, g.name]);
  page.play.game = fillSelect($("play-game"), boards, page.play.game);
  page.analyse.game = fillSelect($("analyse-game"), boards, page.analyse.game);
  refreshAgents();
  const runs = zp.catalog.runs.map((r) => [r.id, r.label]);
  page.replayRun = fillSelect($("replay-run"), runs, page.replayRun) || null;
  page.trainingRun = fillSelect($("training-run"), runs, page.trainingRun) || null;
  const episodes = zp.catalog.games.filter((g) => !g.board).map((g) => [g.name, g.name]);
  fillSelect($("episode-game"), episodes, $("episode-game").value);
  refreshEpisodeAgents();
  persist();
}

function refreshAgents() {
  page.play.agent = fillSelect($("play-agent"), agentsFor(page.play.game), page.play.agent);
  page.analyse.agent = fillSelect($("analyse-agent"), agentsFor(page.analyse.game), page.analyse.agent);
}

function showView(view) {
  page.view = view;
  persist();
  document.querySelectorAll(".view").forEach((el) => el.classList.toggle("active", el.id === `view-${view}`));
  document.querySelectorAll("#tabs button").forEach((el) => el.classList.toggle("active", el.dataset.view === view));
  if (view === "play" && play.position) maybeEngineMove();  // one given up meanwhile
  if (view === "replay") showReplay();
  if (view === "training") pollTraining();
}

async function main() {
  document.querySelectorAll("#tabs button").forEach((el) => el.addEventListener("click", () => showView(el.dataset.view)));
  playControls();
  analyseControls();
  replayControls();
  trainingControls();
  episodeControls();
  showView(page.view);
  socket.connect();
}

main();
