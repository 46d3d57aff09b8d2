// How the dashboard's pages write what the co-pilot says: sub-skill names, shares, clocks.

export const $ = (id) => document.getElementById(id);
export const known = (x) => x !== null && x !== undefined;
export const percent = (x) => (known(x) ? `${Math.round(100 * x)}%` : "-");
const NAMES = { ascend_descend: "ascend/descend", slow_stop: "slow stop" };
export const named = (subskill) => NAMES[subskill] ?? subskill;

// Seconds as m:ss.
export function clock(seconds) {
  const s = Math.max(0, Math.floor(seconds));
  return `${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}`;
}
