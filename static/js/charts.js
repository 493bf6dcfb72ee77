// The monitor's pictures as SVG markup, from what monitor.js worked out: the funnel's bars and
// success over the rounds of a block. Strings only (admin.js puts them in the page); colours
// come from admin.css classes, so the page needs no inline style.

import { escape } from "./pages.js";

const percent = (x) => `${Math.round(100 * x)}%`;

// One bar per funnel step, in stacked parts: went further, still here, abandoned, withdrawn.
export function funnelChart(rows) {
  const body = rows.map((r) => {
    let x = 0;
    const rects = ["further", "finished", "active", "abandoned", "withdrawn"].map((part) => {
      const w = 100 * r.share[part];
      const rect = w > 0 ? `<rect class="part-${part}" x="${x.toFixed(2)}" width="${w.toFixed(2)}"
        height="10"><title>${escape(r[part])} ${part === "further" ? "went on" : part}</title></rect>` : "";
      x += w;
      return rect;
    }).join("");
    const stopped = [
      r.active && `${r.active} here now`,
      r.abandoned && `${r.abandoned} abandoned`,
      r.withdrawn && `${r.withdrawn} withdrawn`,
      r.skipped && `${r.skipped} skipped it (nobody came)`,
    ].filter(Boolean).join(" · ");
    return `<tr data-step="${escape(r.step)}"><th>${escape(r.label)}</th>
      <td class="count" data-test="reached">${escape(r.reached)}</td>
      <td class="bar"><svg viewBox="0 0 100 10" preserveAspectRatio="none" role="img"
        aria-label="${escape(r.reached)} reached ${escape(r.label)}">${rects}</svg></td>
      <td class="stopped muted">${escape(stopped)}</td></tr>`;
  }).join("");
  return `<table class="funnel">${body}</table>`;
}

const W = 380; // one panel
const H = 230;
const M = { left: 58, right: 12, top: 26, bottom: 36 };

function panel(title, lines, rounds, offset, unit = "round") {
  const x = (round) => offset + M.left + ((round - 1) / Math.max(1, rounds - 1)) * (W - M.left - M.right);
  const y = (rate) => M.top + (1 - rate) * (H - M.top - M.bottom);
  const grid = [0, 0.25, 0.5, 0.75, 1].map((g) => `<line class="grid" x1="${offset + M.left}"
      x2="${offset + W - M.right}" y1="${y(g)}" y2="${y(g)}"/>
    <text class="tick" x="${offset + M.left - 6}" y="${y(g) + 4}" text-anchor="end">${percent(g)}</text>`).join("");
  const ticks = [...new Set([1, Math.round((rounds + 1) / 2), rounds])].map((r) =>
    `<text class="tick" x="${x(r)}" y="${H - M.bottom + 16}" text-anchor="middle">${r}</text>`).join("");
  const drawn = lines.map((line) => {
    if (!line.points.length) return "";
    const path = line.points.map((p) => `${x(p.middle).toFixed(1)},${y(p.rate).toFixed(1)}`).join(" ");
    const dots = line.points.map((p) => `<circle class="series-${escape(line.opponent)}"
        cx="${x(p.middle).toFixed(1)}" cy="${y(p.rate).toFixed(1)}" r="3"><title>${escape(line.label)},
        ${unit}s ${p.first === p.last ? p.first : `${p.first}–${p.last}`}: ${p.successes} of ${p.rounds}
        (${percent(p.rate)})</title></circle>`).join("");
    return `<polyline class="series-${escape(line.opponent)}" points="${path}"/>${dots}`;
  }).join("");
  return `<g data-condition="${escape(title)}">
    <text class="panel-title" x="${offset + M.left}" y="16">${escape(title[0].toUpperCase() + title.slice(1))}</text>
    ${grid}${ticks}
    <text class="axis" x="${offset + (M.left + W - M.right) / 2}" y="${H - 4}" text-anchor="middle">${unit === "trial" ? "Trial" : "Round"} within block</text>
    ${drawn}</g>`;
}

// Two panels (collaboration, competition), a line per opponent: the pooled success rate over the
// rounds of a block, in stretches (monitor.successSeries).
export function successChart(s) {
  const conditions = Object.keys(s.series);
  const empty = conditions.every((c) => s.series[c].every((l) => !l.points.length));
  const legend = (s.series[conditions[0]] ?? []).map((l) => `<span><svg width="22" height="10"
      aria-hidden="true"><line class="series-${escape(l.opponent)}" x1="1" x2="21" y1="5" y2="5"/></svg>
      ${escape(l.label)}</span>`).join("");
  const unit = s.unit ?? "round";
  const stretch = s.width > 1 ? `, in stretches of ${s.width} ${unit}s` : "";
  return `<svg class="success-chart" viewBox="0 0 ${W * 2} ${H}" role="img" data-unit="${escape(unit)}"
      aria-label="Success rate per opponent over the ${unit}s of a block">
    ${conditions.map((c, i) => panel(c, s.series[c], s.rounds, i * W, unit)).join("")}
    ${empty ? conditions.map((c, i) => `<text class="empty" x="${i * W + (M.left + W - M.right) / 2}"
      y="${(M.top + H - M.bottom) / 2 - 8}" text-anchor="middle">No ${unit}s yet</text>`).join("") : ""}
    <text class="axis" transform="translate(12,${H / 2}) rotate(-90)" text-anchor="middle">Success</text>
  </svg>
  <p class="chart-legend">${legend} <span class="muted">Pooled over participants${stretch}.</span></p>`;
}
