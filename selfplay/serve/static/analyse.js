// The Analyse view: a search of any position, its visit shares drawn on the board as it runs.

import { SIDE_NAMES, describeResult, drawBoard } from "./board.js";
import { $, clearMessage, fetchPosition, keptPosition, latestPosition, page, persist, readSims,
         refreshAgents, refuse, zp } from "./page.js";
import { socket } from "./socket.js";

const analyse = { position: null, running: false, last: null };

export async function showAnalyse() {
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

export function analyseControls() {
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
