// The Episodes view: a checkpoint plays an episode of a Gymnasium game, frame by frame.

import { $, clearMessage, fillSelect, readSims, refuse, zp } from "./page.js";
import { socket } from "./socket.js";

const episode = { frames: [], running: false };

export function episodeControls() {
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

export function refreshEpisodeAgents() {
  const game = $("episode-game").value;
  fillSelect($("episode-agent"), zp.catalog.agents.filter((a) => a.game === game).map((a) => [a.id, a.label]));
}
