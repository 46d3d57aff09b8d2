// The trainee's page: WS /stream (/skills at 20 Hz, the vehicle's telemetry in it) moves the chase
// view and the co-pilot's panel; a session's path comes once from GET /tasks/{task}/path, and the
// session's tick k says where on it the trainee should be now.

import { request, stream } from "./api.js";
import { ChaseView } from "./chase.js";
import { $, clock, known, named, percent } from "./format.js";

const { tick_s: tick } = await request("GET", "/conventions.json");
const css = (name) => getComputedStyle(document.documentElement).getPropertyValue(`--${name}`).trim();
const colours = Object.fromEntries(["path", "ahead", "target", "body", "nose", "rotor"].map((n) => [n, css(n)]));

let view = null;
try {
  view = new ChaseView($("view"), colours);
} catch (error) {
  $("no-webgl").hidden = false;
  $("no-webgl").textContent = `No 3D view: this browser gives the page no WebGL (${error.message})`;
}

// The path of the session's task, fetched once per task.
let path = null, wanted = null;

async function follow(task) {
  if (task === wanted) return;
  wanted = task;
  path = null;
  view?.setPath(null);
  if (task === null) return;
  try {
    const answer = await request("GET", `/tasks/${encodeURIComponent(task)}/path`);
    if (wanted === task) {
      path = answer;
      view?.setPath(answer);
    }
  } catch (error) {
    if (wanted === task) wanted = null;  // asked again with the next message
  }
}

// The path's tick the trainee should be at: k while the task runs, its start before; none once it ended.
function targetTick(session) {
  if (!session || !path || session.state === "ended") return null;
  return Math.min(session.k ?? 0, path.position.length - 1);
}

const HEADLINES = {
  armed: (s) => `Task ${s.task} is armed: fly to its start, the marker, and hold there`,
  ready: (s) => `At the start of task ${s.task}: it begins as you fly off along the path`,
  ended: (s) => `Task ${s.task} ended${s.end_reason ? `: ${s.end_reason}` : ""}`,
};

function headline(m) {
  const s = m.session;
  if (!s) return "No task armed: the co-pilot watches but does not help. Your instructor arms one.";
  if (s.state === "active") return "";
  return HEADLINES[s.state]?.(s) ?? m.note ?? `Task ${s.task}: ${s.state}`;
}

const distance = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

function render(m) {
  $("subskill").textContent = m.subskill ? named(m.subskill) : "none yet";
  $("subskill-swatch").className = `swatch ${m.subskill ?? ""}`;
  $("subskill-swatch").hidden = !m.subskill;
  $("assistance").textContent = percent(m.assistance);
  $("assistance-bar").style.width = `${100 * m.assistance}%`;

  const session = m.session, vehicle = m.vehicle;
  follow(session ? session.task : null);
  $("task").textContent = session ? `task ${session.task}` : "no task";
  $("elapsed").textContent = session && known(session.t) ? `${clock(session.t)} of ${clock(session.length * tick)}`
    : session ? session.state : "-";
  const text = headline(m);
  $("banner").textContent = text;
  $("banner").hidden = !text;

  const k = targetTick(session), target = k === null ? null : path.position[k];
  $("altitude").textContent = vehicle ? `${(-vehicle.position[2]).toFixed(1)} m` : "-";
  $("offset").textContent = vehicle && target ? `${distance(vehicle.position, target).toFixed(1)} m` : "-";
  view?.update(vehicle, k);
  $("view").dataset.vehicle = JSON.stringify(vehicle ? vehicle.position : null);
  $("view").dataset.target = JSON.stringify(target);
}

function connection(state) {
  $("connection").textContent = state;
  $("connection").className = `badge ${state === "live" ? "ok" : "bad"}`;
  $("fly").classList.toggle("stale", state !== "live");
}

stream(render, connection);
