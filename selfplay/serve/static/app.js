// zeroplay serve: the page. Plain ES modules, no build step. The server knows the rules; the page
// draws what /api/position describes and asks the WebSocket for searches. This module loads the
// catalog into the menus, switches views and starts the socket; each view is a module of its own.

import { analyseControls, showAnalyse } from "./analyse.js";
import { episodeControls, refreshEpisodeAgents } from "./episodes.js";
import { $, api, fillSelect, page, persist, refreshAgents, zp } from "./page.js";
import { maybeEngineMove, play, playControls, showPlay } from "./play.js";
import { replayControls, showReplay } from "./replay.js";
import { setConnection, socket } from "./socket.js";
import { pollTraining, trainingControls } from "./training.js";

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
  socket.onOpen = onReconnect;
  socket.connect();
}

main();
