// What every view of the page shares: the state kept across reloads, what the browser tests read
// (window.zp), the HTTP API, the kept positions, messages and menus.

export const $ = (id) => document.getElementById(id);
const STORE = "zeroplay.page.v1";

// What the page keeps across reloads and server restarts (localStorage).
const saved = JSON.parse(localStorage.getItem(STORE) || "{}");
export const page = {
  view: saved.view || "play",
  play: { game: "connect4", agent: "mcts", sims: 400, side: 0, actions: [], ...(saved.play || {}) },
  analyse: { game: "connect4", agent: "mcts", sims: "", seed: 0, actions: [], ...(saved.analyse || {}) },
  replayRun: saved.replayRun || null,
  trainingRun: saved.trainingRun || null,
  trainingX: saved.trainingX || "step",
};
export function persist() {
  localStorage.setItem(STORE, JSON.stringify({
    view: page.view, play: page.play, analyse: page.analyse, replayRun: page.replayRun,
    trainingRun: page.trainingRun, trainingX: page.trainingX,
  }));
}

// For the browser tests and the curious: what the page has seen.
export const zp = (window.zp = {
  catalog: null, positions: {}, analyses: [], updateTimes: [], engineMoves: [], charts: {},
  connects: 0, lastError: null,
});

export async function api(path) {
  const response = await fetch(path, { cache: "no-store" });
  const body = await response.json().catch(() => ({ error: `HTTP ${response.status}` }));
  if (!response.ok) throw new Error(body.error || `HTTP ${response.status}`);
  return body;
}

export async function fetchPosition(game, actions) {
  return api(`/api/position?game=${encodeURIComponent(game)}&actions=${actions.join(",")}`);
}

export function refuse(messageEl, cellEl, text) {
  messageEl.textContent = text;
  messageEl.dataset.kind = "refused";
  if (cellEl) {
    cellEl.classList.remove("refused");
    void cellEl.offsetWidth;
    cellEl.classList.add("refused");
  }
}

export function clearMessage(messageEl) {
  messageEl.textContent = "";
  delete messageEl.dataset.kind;
}

export function fillSelect(select, options, value) {
  select.replaceChildren(...options.map(([v, label]) => new Option(label, v)));
  if (options.some(([v]) => v === value)) select.value = value;
  return select.value;
}

function agentsFor(game) {
  return zp.catalog.agents.filter((a) => a.game === null || a.game === game).map((a) => [a.id, a.label]);
}

export function gameInfo(name) {
  return zp.catalog.games.find((g) => g.name === name);
}

export function readSims(input, fallback) {
  const text = input.value.trim();
  if (text === "") return fallback;
  const value = Number(text);
  return Number.isInteger(value) ? value : text;  // the server refuses what is not an integer
}

// Requests for a board's position can overlap (a reconnect's redraw, a game changed quickly)
// and their answers arrive in any order: a board draws only the answer to its latest request.
export const boardRequests = { play: 0, analyse: 0, replay: 0 };

export async function latestPosition(board, fetching) {
  const ticket = ++boardRequests[board];
  const position = await fetching;
  return ticket === boardRequests[board] ? position : null;
}

// The kept position of a view (`page.play`, `page.analyse`); the initial one where the server
// no longer accepts it.
export async function keptPosition(state) {
  try {
    return await fetchPosition(state.game, state.actions);
  } catch (error) {
    state.actions = [];
    return fetchPosition(state.game, []);
  }
}

export function refreshAgents() {
  page.play.agent = fillSelect($("play-agent"), agentsFor(page.play.game), page.play.agent);
  page.analyse.agent = fillSelect($("analyse-agent"), agentsFor(page.analyse.game), page.analyse.agent);
}
