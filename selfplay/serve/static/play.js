// The Play view: a game against an engine.

import { describeResult, drawBoard } from "./board.js";
import { $, boardRequests, clearMessage, fetchPosition, keptPosition, latestPosition, page, persist,
         readSims, refreshAgents, refuse, zp } from "./page.js";
import { socket } from "./socket.js";

export const play = { position: null, thinking: false };

export async function showPlay() {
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

export function maybeEngineMove() {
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

export function playControls() {
  socket.beforeRequest = (message) => {
    if (message.type !== "engine_move" && play.thinking) {  // the engine move is given up
      play.thinking = false;
      renderPlay();
    }
  };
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
