// A two-axis grid study as a heatmap (SVG): one cell per grid point reaching halfway to
// its neighbours (in the axis's scale), coloured by a metric, failed points grey; the
// feasible region outlined; the frontier's crossings joined line by line. A cell opens its
// point's job on a click or Enter.

import { rampColor } from "/ui/net-view.js";

const SVG = "http://www.w3.org/2000/svg";
const node = (tag, attrs = {}, text) => {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
};
const rgb = (c) => `rgb(${c.map((v) => Math.round(v * 255)).join(",")})`;

/** The scale's transform: log axes are spaced in log. */
const forward = (scale) => (scale === "log" ? Math.log : (v) => v);

/** Sorted distinct numbers. */
const distinct = (values) => [...new Set(values)].sort((a, b) => a - b);

/** Cell edges halfway between neighbours (in the transformed scale), a half step past the ends. */
function edges(values) {
  if (values.length === 1) return [values[0] - 0.5, values[0] + 0.5];
  const mid = values.slice(1).map((v, i) => (v + values[i]) / 2);
  return [values[0] - (mid[0] - values[0]), ...mid, values.at(-1) + (values.at(-1) - mid.at(-1))];
}

/**
 * Draws the heatmap of `metric` over the two axes of `layout` into `container`; `feasible(row)`
 * tells a feasible point, `onOpen(row)` opens one. Returns what it drew (cells, outline
 * segments, frontier points), or null when the study is not a numeric two-axis grid.
 */
export function heatmap(container, { rows, layout, frontier, metric, feasible, onOpen, fmt }) {
  const [ax, ay] = layout.axes;
  if (!layout.grid || layout.axes.length !== 2) return null;
  const grid = rows.filter((r) => r.kind === "grid" && typeof r[ax.path] === "number" && typeof r[ay.path] === "number");
  if (grid.length === 0) return null;
  const fx = forward(ax.scale);
  const fy = forward(ay.scale);
  const xs = distinct(grid.map((r) => r[ax.path]));
  const ys = distinct(grid.map((r) => r[ay.path]));
  const ex = edges(xs.map(fx));
  const ey = edges(ys.map(fy));
  const W = 640;
  const H = 420;
  const m = { left: 78, right: 110, top: 16, bottom: 56 };
  const px = (t) => m.left + ((t - ex[0]) / (ex.at(-1) - ex[0])) * (W - m.left - m.right);
  const py = (t) => H - m.bottom - ((t - ey[0]) / (ey.at(-1) - ey[0])) * (H - m.top - m.bottom);
  const values = grid.map((r) => r[metric]).filter((v) => typeof v === "number" && Number.isFinite(v));
  const lo = Math.min(...values);
  const hi = Math.max(...values);
  const svg = node("svg", { viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: "img", "aria-label": `Heatmap of ${metric}` });
  const at = new Map();
  for (const r of grid) at.set(`${xs.indexOf(r[ax.path])},${ys.indexOf(r[ay.path])}`, r);
  let cells = 0;
  for (const [key, r] of at) {
    const [i, j] = key.split(",").map(Number);
    const v = r[metric];
    const fill = r.status !== "succeeded" || typeof v !== "number" ? "#c9c9c9" : rgb(rampColor(hi > lo ? (v - lo) / (hi - lo) : 0.5));
    const rect = node("rect", {
      class: "cell",
      x: px(ex[i]),
      y: py(ey[j + 1]),
      width: px(ex[i + 1]) - px(ex[i]),
      height: py(ey[j]) - py(ey[j + 1]),
      fill,
      tabindex: "0",
      "data-index": r.index,
    });
    rect.append(node("title", {}, `${ax.path} = ${fmt(r[ax.path])}, ${ay.path} = ${fmt(r[ay.path])}: ${metric} = ${typeof v === "number" ? fmt(v) : r.error || r.status}`));
    rect.addEventListener("click", () => onOpen(r));
    rect.addEventListener("keydown", (e) => {
      if (e.key === "Enter") onOpen(r);
    });
    svg.append(rect);
    cells += 1;
  }
  // The feasible region's outline: each cell side between a feasible cell and a cell that
  // is not (or the map's edge).
  const ok = (i, j) => {
    const r = at.get(`${i},${j}`);
    return Boolean(r && feasible(r));
  };
  let outline = 0;
  const side = (x1, y1, x2, y2) => {
    svg.append(node("line", { class: "feasible-edge", x1, y1, x2, y2, stroke: "#111", "stroke-width": 2.5 }));
    outline += 1;
  };
  for (let i = 0; i < xs.length; i++) {
    for (let j = 0; j < ys.length; j++) {
      if (!ok(i, j)) continue;
      if (!ok(i - 1, j)) side(px(ex[i]), py(ey[j]), px(ex[i]), py(ey[j + 1]));
      if (!ok(i + 1, j)) side(px(ex[i + 1]), py(ey[j]), px(ex[i + 1]), py(ey[j + 1]));
      if (!ok(i, j - 1)) side(px(ex[i]), py(ey[j]), px(ex[i + 1]), py(ey[j]));
      if (!ok(i, j + 1)) side(px(ex[i]), py(ey[j + 1]), px(ex[i + 1]), py(ey[j + 1]));
    }
  }
  // The frontier: the k-th crossing of each line, joined across the lines.
  let frontierPoints = 0;
  if (frontier && (frontier.axis === ax.path || frontier.axis === ay.path)) {
    const alongX = frontier.axis === ax.path;
    const chains = [];
    for (const line of frontier.lines) {
      const fixed = line.fixed[alongX ? 1 : 0];
      if (typeof fixed !== "number") continue;
      line.crossings.forEach((c, k) => {
        (chains[k] ||= []).push(alongX ? [fx(c.estimate), fy(fixed)] : [fx(fixed), fy(c.estimate)]);
      });
    }
    for (const chain of chains) {
      chain.sort((a, b) => (alongX ? a[1] - b[1] : a[0] - b[0]));
      const points = chain.map(([x, y]) => `${px(x)},${py(y)}`).join(" ");
      svg.append(node("polyline", { class: "frontier", points, fill: "none", stroke: "#d1495b", "stroke-width": 2.5, "stroke-dasharray": "7 4" }));
      for (const [x, y] of chain) svg.append(node("circle", { cx: px(x), cy: py(y), r: 3.5, fill: "#d1495b" }));
      frontierPoints += chain.length;
    }
  }
  // Axes: a tick at each value (thinned to about 8), the paths as labels.
  const ticks = (vals, f, horizontal) => {
    const every = Math.max(1, Math.ceil(vals.length / 8));
    vals.forEach((v, i) => {
      if (i % every) return;
      if (horizontal) svg.append(node("text", { x: px(f(v)), y: H - m.bottom + 16, "text-anchor": "middle" }, fmt(v)));
      else svg.append(node("text", { x: m.left - 6, y: py(f(v)) + 4, "text-anchor": "end" }, fmt(v)));
    });
  };
  ticks(xs, fx, true);
  ticks(ys, fy, false);
  svg.append(node("text", { x: (m.left + W - m.right) / 2, y: H - 12, "text-anchor": "middle" }, ax.path));
  svg.append(node("text", { x: 14, y: (m.top + H - m.bottom) / 2, "text-anchor": "middle", transform: `rotate(-90 14 ${(m.top + H - m.bottom) / 2})` }, ay.path));
  // The colour bar, outside the map.
  const bx = W - m.right + 24;
  const steps = 24;
  for (let k = 0; k < steps; k++) {
    const y0 = m.top + ((H - m.top - m.bottom) * k) / steps;
    svg.append(node("rect", { x: bx, y: y0, width: 14, height: (H - m.top - m.bottom) / steps + 0.5, fill: rgb(rampColor(1 - k / (steps - 1))) }));
  }
  svg.append(node("text", { x: bx + 18, y: m.top + 10 }, Number.isFinite(hi) ? fmt(hi) : "–"));
  svg.append(node("text", { x: bx + 18, y: H - m.bottom }, Number.isFinite(lo) ? fmt(lo) : "–"));
  container.replaceChildren(svg);
  return { cells, outline, frontierPoints };
}
