// The live page: WS /stream (/skills at 20 Hz) drives every panel; /health, polled once a
// second, gives link health and fallbacks; the mode buttons PUT /mode.

import { request, stream } from "./api.js";
import { $, clock, known, named, percent } from "./format.js";
import { Timeline } from "./timeline.js";

const fixed = (x, digits = 2) => (known(x) ? x.toFixed(digits) : "-");

function element(tag, className, text) {
  const e = document.createElement(tag);
  if (className) e.className = className;
  if (known(text)) e.textContent = text;
  return e;
}

function swatched(subskill) {
  const span = element("span");
  span.append(element("span", `swatch ${subskill}`), named(subskill));
  return span;
}

const conventions = await request("GET", "/conventions.json");
const { subskills, score_thresholds: thresholds, modes, tick_s: tick } = conventions;

// Score bars: name, a 0..1 track with the thresholds drawn across it, the value.
const bars = {};
for (const subskill of subskills) {
  const name = element("span", "name");
  name.append(swatched(subskill));
  const track = element("div", "track");
  track.setAttribute("role", "meter");
  track.setAttribute("aria-label", `${named(subskill)} score`);
  track.setAttribute("aria-valuemin", "0");
  track.setAttribute("aria-valuemax", "1");
  const fill = element("div", `fill ${subskill}`);
  track.append(fill);
  for (const s of thresholds) {
    const line = element("div", "threshold");
    line.style.left = `${100 * s}%`;
    line.title = `threshold ${s}`;
    track.append(line);
  }
  const value = element("span", "value num", "-");
  $("scores").append(name, track, value);
  bars[subskill] = { name, track, fill, value };
}

// Mode buttons: the stream says which mode is on; a click asks the co-pilot for another.
for (const mode of modes) {
  const button = element("button", null, mode);
  button.type = "button";
  button.dataset.mode = mode;
  button.setAttribute("aria-pressed", "false");
  button.addEventListener("click", async () => {
    $("mode-error").textContent = "";
    try {
      showMode((await request("PUT", "/mode", { mode })).mode);
    } catch (error) {
      $("mode-error").textContent = error.message;
    }
  });
  $("modes").append(button);
}

// The instructor's go: the armed session's task starts now (POST /session/start).
$("go").addEventListener("click", async () => {
  $("go-error").textContent = "";
  try {
    await request("POST", "/session/start");
  } catch (error) {
    $("go-error").textContent = error.message;
  }
});

function showMode(mode) {
  $("mode").textContent = mode;
  for (const button of $("modes").children) button.setAttribute("aria-pressed", String(button.dataset.mode === mode));
}

// Timeline legend: the sub-skill colours, the two lines, the thresholds.
for (const subskill of subskills) $("legend").append(swatched(subskill));
for (const [kind, label] of [["score", "score"], ["assistance", "assistance (1 - alpha)"]]) {
  const item = element("span");
  item.append(element("span", `line ${kind}`), label);
  $("legend").append(item);
}
const dashed = element("span");
dashed.append(element("span", "dashed"), `thresholds ${thresholds.join(" / ")}`);
$("legend").append(dashed);

const timeline = new Timeline($("timeline"), conventions);

function render(m) {
  $("subskill").textContent = m.subskill ? named(m.subskill) : "none yet";
  $("subskill-swatch").className = `swatch ${m.subskill ?? ""}`;
  $("confidence").textContent = percent(m.confidence);
  $("confidence-bar").style.width = `${100 * (m.confidence ?? 0)}%`;
  $("note").textContent = m.note ?? "";
  for (const subskill of subskills) {
    const bar = bars[subskill], score = m.scores[subskill];
    bar.fill.style.width = `${100 * (score ?? 0)}%`;
    bar.value.textContent = fixed(score);
    bar.track.setAttribute("aria-valuenow", String(score ?? 0));
    bar.name.classList.toggle("current", subskill === m.subskill);
  }
  $("authority").textContent = percent(m.alpha);
  $("assistance").textContent = percent(m.assistance);
  $("authority-bar").style.width = `${100 * m.alpha}%`;
  $("score").textContent = fixed(m.score);
  $("mpc").textContent = m.mpc_status ?? "-";
  $("fallback").textContent = m.fallback ?? "none";
  $("flies").textContent = m.input ? `${m.input === "sticks" ? "sticks" : "attitude targets"} in ${m.vehicle_mode ?? "?"}` : "-";
  showMode(m.mode);
  const session = m.session;
  $("task").textContent = session ? session.task : "no session";
  $("trainee").textContent = session ? session.trainee || "-" : "-";
  $("session-state").textContent = session ? session.state + (session.end_reason ? ` (${session.end_reason})` : "")
    + (known(session.countdown_s) ? ` ${Math.ceil(session.countdown_s)} s` : "") : "-";
  $("go").disabled = !session || ["active", "ended"].includes(session.state);
  $("elapsed").textContent = session && known(session.t) ? `${clock(session.t)} of ${clock(session.length * tick)}` : "-";
  timeline.push(m);
}

function connection(state) {
  $("connection").textContent = state;
  $("connection").className = `badge ${state === "live" ? "ok" : "bad"}`;
  $("live").classList.toggle("stale", state !== "live");
}

// /health once a second: frames per second per link, fallbacks by reason and in the last second.
let previous = null;

function row(cells) {
  const tr = element("tr");
  cells.forEach(([text, numeric]) => tr.append(element("td", numeric ? "num" : null, text)));
  return tr;
}

function rate(now, before, seconds) {
  return known(before) && seconds > 0 ? ((now - before) / seconds).toFixed(0) : "-";
}

async function pollHealth() {
  try {
    const health = await request("GET", "/health");
    const now = performance.now(), seconds = previous ? (now - previous.time) / 1000 : 0;
    const ok = health.status === "ok";
    $("health").textContent = ok ? "ok" : health.status.replace("_", " ");
    $("health").className = `badge ${ok ? "ok" : "bad"}`;
    $("telemetry-age").textContent = known(health.telemetry_age_s) ? `${Math.round(1000 * health.telemetry_age_s)} ms` : "none";
    $("links").replaceChildren(...Object.entries(health.links).map(([name, link]) => {
      const before = previous?.health.links[name];
      const tr = row([[name], [rate(link.frames_in, before?.frames_in, seconds), true],
        [rate(link.frames_out, before?.frames_out, seconds), true], [String(link.drops), true],
        [String(link.parse_errors), true]]);
      tr.title = link.url ?? "";
      return tr;
    }));
    const reasons = Object.entries(health.fallbacks);
    $("fallbacks").replaceChildren(...(reasons.length ? reasons.map(([reason, count]) =>
      row([[reason], [String(count), true], [previous ? String(count - (previous.health.fallbacks[reason] ?? 0)) : "-", true]]))
      : [row([["none"], ["0", true], ["0", true]])]));
    previous = { time: now, health };
  } catch (error) {
    $("health").textContent = "unavailable";
    $("health").className = "badge bad";
  } finally {
    setTimeout(pollHealth, 1000);
  }
}

stream(render, connection);
pollHealth();
