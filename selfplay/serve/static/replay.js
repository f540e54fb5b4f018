// The Replay view: the games a run kept, move by move.

import { describeResult, drawBoard } from "./board.js";
import { $, api, clearMessage, fetchPosition, gameInfo, latestPosition, page, persist } from "./page.js";

const replay = { games: [], selected: null, positions: new Map() };

export async function showReplay() {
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

export function replayControls() {
  $("replay-run").addEventListener("change", (e) => { page.replayRun = e.target.value; persist(); showReplay(); });
  $("replay-refresh").addEventListener("click", showReplay);
  $("replay-slider").addEventListener("input", showReplayPly);
  $("replay-prev").addEventListener("click", () => { $("replay-slider").stepDown(); showReplayPly(); });
  $("replay-next").addEventListener("click", () => { $("replay-slider").stepUp(); showReplayPly(); });
}
