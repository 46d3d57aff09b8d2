// The paper's Fig. 4, live: score and assistance over the last minute, on a background coloured
// by the predicted sub-skill, the score's 0.3 / 0.7 thresholds dashed. Two uPlot charts, one
// cursor. The sub-skill colours are the stylesheet's (--hover, --turn, ...).

const SECONDS = 60;
const BAND_ALPHA = 0.28;

function rgba(hex, alpha) {
  const n = parseInt(hex.trim().slice(1), 16);
  return `rgba(${n >> 16}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}

function cssVar(name) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

export class Timeline {
  // container: an element for the two charts; conventions: /conventions.json.
  constructor(container, conventions) {
    this.subskills = conventions.subskills;
    this.thresholds = conventions.score_thresholds;
    this.bands = this.subskills.map((s) => rgba(cssVar(`--${s}`), BAND_ALPHA));
    this.t = []; this.score = []; this.assistance = []; this.z = [];
    this.pending = false;
    const sync = uPlot.sync("timeline");
    this.charts = [  // Fig. 4a and 4b; the time axis is named under the lower one
      this.chart(container, sync, "score", this.score, { thresholds: true, height: 110 }),
      this.chart(container, sync, "assistance", this.assistance,
        { paths: uPlot.paths.stepped({ align: 1 }), xLabel: "seconds ago", height: 130 }),
    ];
    new ResizeObserver(() => this.charts.forEach((c) => c.setSize({ width: container.clientWidth, height: c.height })))
      .observe(container);
  }

  chart(container, sync, name, values, { thresholds = false, paths, xLabel, height }) {
    const ago = Array.from({ length: SECONDS / 10 + 1 }, (_, i) => SECONDS - 10 * i);
    const opts = {
      width: container.clientWidth, height,
      legend: { show: false },
      cursor: { sync: { key: sync.key }, y: false },
      scales: { x: { time: false, range: (u, min, max) => [max - SECONDS, max] }, y: { auto: false, range: [0, 1] } },
      axes: [
        { label: xLabel, size: 28, labelSize: 16, splits: () => ago.map((s) => this.latest() - s),
          values: (u, splits) => splits.map((t) => String(Math.round(this.latest() - t))) },
        { label: name, size: 46, labelSize: 16, splits: () => [0, 0.5, 1] },
      ],
      series: [{}, { label: name, stroke: cssVar(`--${name}`), width: 2, ...(paths ? { paths } : {}) }],
      hooks: { drawClear: [(u) => this.paint(u, thresholds)] },
    };
    const element = document.createElement("div");
    element.setAttribute("role", "img");
    element.setAttribute("aria-label", `${name} over the last ${SECONDS} s, background coloured by predicted sub-skill`);
    container.append(element);
    const chart = new uPlot(opts, [this.t, values], element);
    sync.sub(chart);
    return chart;
  }

  // The sub-skill bands behind the series, then the thresholds.
  paint(u, thresholds) {
    const { ctx } = u, { left, top, width, height } = u.bbox, { t, z } = this;
    ctx.save();
    for (let start = 0, i = 1; i <= t.length; i++) {
      if (i < t.length && z[i] === z[start]) continue;
      if (z[start] !== null) {
        const x0 = Math.max(left, u.valToPos(t[start], "x", true));
        const x1 = Math.min(left + width, u.valToPos(t[Math.min(i, t.length - 1)], "x", true));
        ctx.fillStyle = this.bands[z[start]];
        ctx.fillRect(x0, top, x1 - x0, height);
      }
      start = i;
    }
    if (thresholds) {
      ctx.strokeStyle = cssVar("--muted");
      ctx.setLineDash([6, 4]);
      ctx.lineWidth = 1;
      for (const s of this.thresholds) {
        const y = Math.round(u.valToPos(s, "y", true)) + 0.5;
        ctx.beginPath(); ctx.moveTo(left, y); ctx.lineTo(left + width, y); ctx.stroke();
      }
    }
    ctx.restore();
  }

  // One /stream message; redrawn once per animation frame.
  push(message) {
    if (message.t === null) return;
    if (this.t.length && message.t < this.t[this.t.length - 1]) this.clear();  // the co-pilot restarted
    this.t.push(message.t);
    this.score.push(message.score);
    this.assistance.push(message.assistance);
    const z = this.subskills.indexOf(message.subskill);
    this.z.push(z < 0 ? null : z);
    const old = this.t.findIndex((t) => t >= message.t - SECONDS);
    if (old > 0) [this.t, this.score, this.assistance, this.z].forEach((a) => a.splice(0, old));
    if (!this.pending) {
      this.pending = true;
      requestAnimationFrame(() => {
        this.pending = false;
        this.charts[0].setData([this.t, this.score]);
        this.charts[1].setData([this.t, this.assistance]);
      });
    }
  }

  latest() {
    return this.t.length ? this.t[this.t.length - 1] : 0;
  }

  clear() {
    [this.t, this.score, this.assistance, this.z].forEach((a) => a.splice(0));
  }
}
