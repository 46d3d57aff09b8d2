// The progress page: trainees from GET /trainees, one trainee's sessions from
// GET /trainees/{id}/progress, drawn with the vendored uPlot. No build step.
// ?trainee=ID in the address picks the trainee shown (so a link can be shared). The token, where
// the API wants one, is api.js's (/progress#token=..., or the form it shows on a 401).

import { request } from "./api.js";

const { subskills: SUBSKILLS, score_thresholds: THRESHOLDS } = await request("GET", "/conventions.json");
const css = getComputedStyle(document.documentElement);
const colour = (name, fallback) => css.getPropertyValue(`--${name}`).trim() || fallback;
const COLOURS = {
  hover: colour("hover", "#1f77b4"), turn: colour("turn", "#9467bd"), strafe: colour("strafe", "#ff7f0e"),
  ascend_descend: colour("ascend_descend", "#2ca02c"), slow_stop: colour("slow_stop", "#8c564b"),
};
const charts = {};

function status(text, kind) {
  const badge = document.getElementById("status");
  badge.textContent = text;
  badge.className = `badge ${kind}`;
}

function cell(row, text, numeric) {
  const td = row.insertCell();
  td.textContent = text;
  if (numeric) td.className = "num";
  return td;
}

const fixed = (value, digits) => (value === null || value === undefined ? "–" : value.toFixed(digits));

async function showTrainees(selected) {
  const { trainees } = await request("GET", "/trainees");
  const body = document.querySelector("#trainees tbody");
  body.replaceChildren();
  document.getElementById("no-trainees").hidden = trainees.length > 0;
  for (const t of trainees) {
    const row = body.insertRow();
    const button = document.createElement("button");
    button.textContent = t.name || "(unnamed)";
    button.dataset.id = t.id;
    button.setAttribute("aria-pressed", String(t.id === selected));
    button.addEventListener("click", () => choose(t.id));
    row.insertCell().append(button);
    cell(row, String(t.sessions), true);
  }
  return trainees;
}

function thresholdLines(u) {
  const { ctx } = u;
  ctx.save();
  ctx.strokeStyle = "#888";
  ctx.setLineDash([6, 4]);
  for (const t of THRESHOLDS) {
    const y = u.valToPos(t, "y", true);
    ctx.beginPath();
    ctx.moveTo(u.bbox.left, y);
    ctx.lineTo(u.bbox.left + u.bbox.width, y);
    ctx.stroke();
  }
  ctx.restore();
}

function draw(id, options, data) {
  const element = document.getElementById(id);
  charts[id]?.destroy();
  const width = Math.max(element.clientWidth, 320);
  charts[id] = new uPlot({ width, height: 240, ...options }, data, element);
}

const sessionAxis = { label: "session", values: (u, ticks) => ticks.map((t) => (Number.isInteger(t) ? `#${t}` : "")) };

function drawCharts(sessions) {
  const x = sessions.map((_, i) => i + 1);
  const score = (k) => sessions.map((s) => s.subskills[k]?.mean_score ?? null);
  draw("scores", {
    scales: { x: { time: false }, y: { range: [0, 1] } },
    axes: [sessionAxis, { label: "mean score" }],
    series: [{ label: "session" }, ...SUBSKILLS.map((k) => ({ label: k, stroke: COLOURS[k], width: 2,
      points: { show: true, size: 7 } }))],
    hooks: { draw: [thresholdLines] },
  }, [x, ...SUBSKILLS.map(score)]);
  draw("assist", {
    scales: { x: { time: false }, y: { range: [0, 1] }, m: { range: (u, lo, hi) => [0, Math.max(hi ?? 1, 0.1) * 1.1] } },
    axes: [sessionAxis, { label: "mean assistance (1 - alpha)" }, { scale: "m", side: 1, label: "position RMSE, m",
      grid: { show: false } }],
    series: [{ label: "session" },
      { label: "assistance", stroke: colour("assistance", "#c0392b"), width: 2, points: { show: true, size: 7 } },
      { label: "RMSE, m", scale: "m", stroke: colour("ink", "#1b1f24"), width: 2, dash: [8, 4],
        points: { show: true, size: 7 } }],
  }, [x, sessions.map((s) => s.mean_assistance), sessions.map((s) => s.tracking_rmse_m)]);
}

function fillSessions(sessions) {
  const body = document.querySelector("#sessions tbody");
  body.replaceChildren();
  sessions.forEach((s, i) => {
    const row = body.insertRow();
    cell(row, String(i + 1), true);
    cell(row, s.started.slice(0, 16).replace("T", " "));
    cell(row, s.task);
    cell(row, `${Math.round(100 * s.task_fraction)}%`, true);
    cell(row, s.duration_s.toFixed(0), true);
    const parts = row.insertCell();
    for (const k of SUBSKILLS) {
      const part = s.subskills[k];
      if (!part) continue;
      const swatch = document.createElement("span");
      swatch.className = `swatch ${k}`;
      parts.append(swatch, `${k} ${fixed(part.mean_score, 2)} (${part.seconds.toFixed(0)} s)  `);
    }
    cell(row, fixed(s.mean_assistance, 2), true);
    cell(row, fixed(s.tracking_rmse_m, 2), true);
    cell(row, s.end_reason);
  });
}

async function choose(id) {
  history.replaceState(null, "", `?trainee=${id}`);
  for (const b of document.querySelectorAll("#trainees button")) {
    b.setAttribute("aria-pressed", String(Number(b.dataset.id) === id));
  }
  try {
    const { trainee, sessions } = await request("GET", `/trainees/${id}/progress`);
    document.getElementById("who").textContent = `– ${trainee.name || "(unnamed)"}, ${sessions.length} sessions`;
    drawCharts(sessions);
    fillSessions(sessions);
    status(`${trainee.name || "(unnamed)"}`, "ok");
  } catch (error) {
    status(error.message, "bad");
  }
}

async function main() {
  try {
    const wanted = Number(new URLSearchParams(location.search).get("trainee")) || null;
    const trainees = await showTrainees(wanted);
    status(`${trainees.length} trainees`, "ok");
    const first = wanted ?? trainees[0]?.id;
    if (first !== undefined) await choose(first);
  } catch (error) {
    status(error.message, "bad");
  }
}

main();
