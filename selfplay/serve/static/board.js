// Drawing a board from what /api/position describes, and saying who is to move or who won.

function boardClass(game) {
  return { connect4: "", tictactoe: "tictactoe", othello: "square", gomoku: "wood small" }[game] || "";
}

// Draws `position` into `el`; `onAction(action, cellElement)` gets clicks; `shares` [A] overlays
// the heat map (visit shares by action).
export function drawBoard(el, position, onAction, shares) {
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

export const SIDE_NAMES = ["first player", "second player"];

export function describeResult(position, humanSide) {
  if (!position.terminal) return `${SIDE_NAMES[position.to_play]} to move`;
  const r = position.returns;
  if (r[0] === r[1]) return "game over: draw";
  const winner = r[0] > r[1] ? 0 : 1;
  if (humanSide === undefined) return `game over: ${SIDE_NAMES[winner]} wins`;
  return winner === humanSide ? "game over: you win" : "game over: the engine wins";
}
