// The Training view: a run's metrics as charts (Chart.js, loaded before the modules), polled.

import { $, api, page, persist, zp } from "./page.js";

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
export function pollTraining() {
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

export function trainingControls() {
  for (const name of Object.keys(CHARTS)) zp.charts[name] = makeChart(name);
  $("training-run").addEventListener("change", (e) => { page.trainingRun = e.target.value; persist(); pollTraining(); });
  $("training-x").value = page.trainingX;
  $("training-x").addEventListener("change", (e) => { page.trainingX = e.target.value; persist(); redrawCharts(); });
  training.timer = setInterval(() => { if (page.view === "training") pollTraining(); }, 2000);
}
