// Charts on Chart.js, with chartjs-plugin-zoom for zoom and pan: the
// orchard map (metres on both axes, equal scale), and time-series charts
// for tracking errors, commands and solver times.
//
// How every chart behaves, the same everywhere: a mouse drag pans; the
// wheel zooms only with Ctrl (or ⌘) held, and one finger scrolls the page,
// so that scrolling over a chart scrolls the page; two fingers pinch to
// zoom (the map keeps equal scales); a double-click or the "Reset zoom"
// button goes back to the full view. Charts of one figure share their
// x-range when linked (`linkX`). Tooltips and axes carry units. A replay
// or a hover sets a cursor (a vertical line at one time) on every chart of
// a page. Every canvas is named and has a text summary. Figures export as
// PNG at print resolution and as SVG, their legends below the plot.

import { Chart, registerables } from 'chart.js';
import zoomPlugin from 'chartjs-plugin-zoom';
import { h } from './dom.js';

/** Writes the number of plotted points to the canvas's `data-points`, so
 * that tests and screen readers can tell an empty chart from a drawn one. */
const pointCount = {
  id: 'arosPointCount',
  afterInit(chart) {
    // The chart behind a canvas, for the browser tests' checks of zoom,
    // cursor and drawn ranges.
    chart.canvas.arosChart = chart;
  },
  afterUpdate(chart) {
    const n = chart.data.datasets.reduce((a, d) => a + d.data.filter((p) => p && p.y != null).length, 0);
    chart.canvas.dataset.points = String(n);
    summarize(chart);
    // The largest step in x of the first series of a time chart: a live
    // chart that misses samples shows it as a gap [s].
    if (chart.config.type === 'line') {
      const d = chart.data.datasets[0]?.data || [];
      let gap = 0;
      for (let i = 1; i < d.length; i++) gap = Math.max(gap, d[i].x - d[i - 1].x);
      chart.canvas.dataset.maxGap = String(gap);
    }
  },
};

let described = 0;

/** Gives a chart's canvas an accessible name (an image named `name`) and a
 * text summary of what it draws, kept up to date from its data by
 * [`summarize`]; the summary is a visually hidden paragraph after the
 * canvas, which the canvas points to (`aria-describedby`). */
export function describe(canvas, name) {
  canvas.setAttribute('role', 'img');
  canvas.setAttribute('aria-label', name);
  const p = h('p', { id: `chart-summary-${++described}`, class: 'visually-hidden', dataset: { testid: 'chart-summary' } });
  canvas.setAttribute('aria-describedby', p.id);
  canvas.$summary = p;
  canvas.$name = name;
  if (canvas.isConnected) canvas.after(p);
  else queueMicrotask(() => canvas.after(p));
}

const range = (vals, unit) => {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of vals) {
    if (v == null || !Number.isFinite(v)) continue;
    lo = Math.min(lo, v);
    hi = Math.max(hi, v);
  }
  const u = unit ? ` ${unit}` : '';
  return Number.isFinite(lo) ? `${lo.toFixed(2)} to ${hi.toFixed(2)}${u}` : 'no data';
};

/** Writes the chart's text summary: per legend entry, the range of its
 * values (a map: of x and y; a time chart: of y, over the time drawn).
 * A live chart redraws 25 times a second; its summary is rewritten at most
 * once a second. */
function summarize(chart) {
  const p = chart.canvas.$summary;
  if (!p) return;
  const now = performance.now();
  if (chart.$summarized && now - chart.$summarized < 1000) return;
  chart.$summarized = now;
  const parts = legendEntries(chart).map((e) => {
    const pts = e.indices.flatMap((i) => chart.data.datasets[i].data).filter((q) => q && q.y != null);
    const unit = chart.data.datasets[e.indices[0]].unit;
    if (!pts.length) return `${e.label}: no data`;
    if (chart.config.type === 'scatter')
      return `${e.label}: ${pts.length} points, x ${range(
        pts.map((q) => q.x),
        unit,
      )}, y ${range(
        pts.map((q) => q.y),
        unit,
      )}`;
    return `${e.label}: ${range(
      pts.map((q) => q.y),
      unit,
    )} from t = ${range(
      pts.map((q) => q.x),
      's',
    )}`;
  });
  p.textContent = `${chart.canvas.$name}. ${parts.length ? parts.join('; ') : 'Nothing drawn yet'}.`;
}

/** A white page behind the chart, so that an exported PNG is not transparent. */
const whiteBackground = {
  id: 'arosWhite',
  beforeDraw(chart) {
    const { ctx, width, height } = chart;
    ctx.save();
    ctx.globalCompositeOperation = 'destination-over';
    ctx.fillStyle = '#fff';
    ctx.fillRect(0, 0, width, height);
    ctx.restore();
  },
};

/** The shared time cursor: a vertical line at `chart.$cursor` [s]. */
const cursorLine = {
  id: 'arosCursor',
  afterDatasetsDraw(chart) {
    const t = chart.$cursor;
    const x = chart.scales.x;
    if (t == null || !x || chart.config.type === 'scatter' || t < x.min || t > x.max) return;
    const px = x.getPixelForValue(t);
    const { top, bottom } = chart.chartArea;
    const ctx = chart.ctx;
    ctx.save();
    ctx.strokeStyle = '#111';
    ctx.lineWidth = 1;
    ctx.setLineDash([4, 3]);
    ctx.beginPath();
    ctx.moveTo(px, top);
    ctx.lineTo(px, bottom);
    ctx.stroke();
    ctx.restore();
  },
};

Chart.register(...registerables, zoomPlugin, pointCount, whiteBackground, cursorLine);
Chart.defaults.animation = false;
Chart.defaults.font.family = 'system-ui, sans-serif';
Chart.defaults.maintainAspectRatio = false;

/** One colour per controller, the same on every page (Tableau 10's first six). */
export const CONTROLLER_COLORS = {
  pd: '#1f77b4',
  clf: '#ff7f0e',
  smc: '#2ca02c',
  nmpc: '#d62728',
  tbnmpc: '#9467bd',
  mpsmc: '#8c564b',
};

/** The colour of a controller's `k`-th run (0-based) in one figure: the
 * controller's own hue, darker and lighter by turns for its further runs,
 * so that a colour always says which controller drew the line; `dash`
 * tells its runs apart without colour. */
export function runStyle(controller, k = 0) {
  const base = CONTROLLER_COLORS[controller] ?? `hsl(${[...String(controller)].reduce((a, c) => a * 31 + c.charCodeAt(0), 7) % 360} 55% 40%)`;
  const steps = [0, -0.35, 0.3, -0.55, 0.5];
  const f = steps[k % steps.length];
  const dashes = [[], [6, 3], [2, 2], [8, 3, 2, 3], [12, 4]];
  return { color: f === 0 ? base : mix(base, f < 0 ? '#000000' : '#ffffff', Math.abs(f)), dash: dashes[k % dashes.length] };
}

/** `a` moved a fraction `f` of the way to `b` (both #rrggbb; `a` may be hsl(), kept as is). */
function mix(a, b, f) {
  if (!/^#[0-9a-f]{6}$/i.test(a)) return a;
  const ch = (c, i) => parseInt(c.slice(1 + 2 * i, 3 + 2 * i), 16);
  const out = [0, 1, 2].map((i) => Math.round(ch(a, i) + (ch(b, i) - ch(a, i)) * f));
  return `#${out.map((v) => v.toString(16).padStart(2, '0')).join('')}`;
}

/** The legend of a chart, the same on screen and in an exported SVG: one
 * entry per `legendGroup` (a controller's runs collapse into one entry,
 * "PD (3 runs)"), the other datasets as themselves, none for a dataset
 * marked `hideInLegend`. Each entry lists the datasets it stands for. */
export function legendEntries(chart) {
  const out = [];
  const groups = new Map();
  chart.data.datasets.forEach((d, i) => {
    if (d.hideInLegend) return;
    const color = d.borderColor || d.backgroundColor || '#000';
    if (d.legendGroup) {
      const g = groups.get(d.legendGroup);
      if (g) {
        g.indices.push(i);
        return;
      }
      const e = { label: d.legendGroup, color: d.legendColor || color, dash: [], indices: [i] };
      groups.set(d.legendGroup, e);
      out.push(e);
    } else out.push({ label: d.label, color, dash: d.borderDash || [], indices: [i] });
  });
  for (const e of groups.values()) if (e.indices.length > 1) e.label = `${e.label} (${e.indices.length} runs)`;
  return out;
}

/** Chart.js legend options over [`legendEntries`]: a click shows or hides
 * every dataset of the entry. */
function legendOptions() {
  return {
    position: 'bottom',
    labels: {
      boxHeight: 10,
      generateLabels: (chart) =>
        legendEntries(chart).map((e) => ({
          text: e.label,
          fillStyle: e.color,
          strokeStyle: e.color,
          lineDash: e.dash,
          hidden: e.indices.every((i) => !chart.isDatasetVisible(i)),
          datasetIndex: e.indices[0],
          indices: e.indices,
        })),
    },
    onClick: (_, item, legend) => {
      const chart = legend.chart;
      const show = item.indices.every((i) => !chart.isDatasetVisible(i));
      item.indices.forEach((i) => chart.setDatasetVisibility(i, show));
      chart.update('none');
    },
  };
}

/** One colour per robot, by its id, the same on every page; none is a
 * segment colour. */
const ROBOT_COLORS = ['#e6194b', '#4363d8', '#3cb44b', '#f58231', '#911eb4', '#f032e6', '#469990', '#9a6324'];
export const robotColor = (id) => ROBOT_COLORS[((((Number(id) || 1) - 1) % ROBOT_COLORS.length) + ROBOT_COLORS.length) % ROBOT_COLORS.length];

/** The path's segments: neutral colours that no controller or robot uses. */
export const SEGMENTS = [
  { key: 'straight', label: 'straight', color: '#7f7f7f' },
  { key: 'small_t_turn', label: 'small T-turn', color: '#bcbd22' },
  { key: 'large_t_turn', label: 'large T-turn', color: '#17becf' },
];

/** Splits path points into one dataset per segment label; a gap (null)
 * separates runs so that lines do not jump across the map. */
export function segmentDatasets(points) {
  return SEGMENTS.map((s) => {
    const data = [];
    let prev = null;
    for (const p of points) {
      if (p.segment === s.key) {
        if (prev !== null && prev !== s.key) data.push({ x: p.x, y: null });
        data.push({ x: p.x, y: p.y });
      }
      prev = p.segment;
    }
    return {
      label: `path: ${s.label}`,
      data,
      showLine: true,
      spanGaps: false,
      borderColor: s.color,
      backgroundColor: s.color,
      pointRadius: 0,
      borderWidth: 2,
      unit: 'm',
      order: 5,
    };
  });
}

/** The orchard's trees and rows as map datasets, from its GeoJSON
 * (map-frame coordinates in each feature's `properties.map`). */
export function orchardDatasets(orchard) {
  const trees = orchard.features.filter((f) => f.properties.kind === 'tree').map((f) => ({ x: f.properties.map[0], y: f.properties.map[1] }));
  const rows = [];
  for (const f of orchard.features.filter((f) => f.properties.kind === 'row')) {
    const m = f.properties.map;
    rows.push({ x: m.x_start, y: m.y }, { x: m.x_end, y: m.y }, { x: m.x_end, y: null });
  }
  return {
    trees,
    datasets: [
      { label: 'tree rows', data: rows, showLine: true, spanGaps: false, borderColor: '#a4c49a', borderWidth: 6, pointRadius: 0, order: 9, unit: 'm' },
      { label: 'trees', data: trees, pointRadius: 4, backgroundColor: '#2e7d32', borderColor: '#1b5e20', order: 8, unit: 'm' },
    ],
  };
}

/** Chart.js triangles point up; a heading θ (counter-clockwise from +x,
 * REP-103) becomes a clockwise rotation of 90° − θ in degrees. */
export const headingRotation = (theta) => 90 - (theta * 180) / Math.PI;

/** Sets equal metres per pixel on both axes around the data's bounds. */
export function fitEqual(chart, bounds, pad = 2) {
  const area = chart.chartArea;
  if (!area || !bounds) return;
  let [x0, x1, y0, y1] = [bounds.x0 - pad, bounds.x1 + pad, bounds.y0 - pad, bounds.y1 + pad];
  const w = area.right - area.left;
  const h = area.bottom - area.top;
  const sx = (x1 - x0) / w;
  const sy = (y1 - y0) / h;
  if (sx > sy) {
    const c = (y0 + y1) / 2;
    const half = (sx * h) / 2;
    [y0, y1] = [c - half, c + half];
  } else {
    const c = (x0 + x1) / 2;
    const half = (sy * w) / 2;
    [x0, x1] = [c - half, c + half];
  }
  Object.assign(chart.options.scales.x, { min: x0, max: x1 });
  Object.assign(chart.options.scales.y, { min: y0, max: y1 });
  chart.$scale = (x1 - x0) / w;
  chart.update('none');
}

export function boundsOf(points) {
  const b = { x0: Infinity, x1: -Infinity, y0: Infinity, y1: -Infinity };
  for (const p of points) {
    if (p.x == null || p.y == null) continue;
    b.x0 = Math.min(b.x0, p.x);
    b.x1 = Math.max(b.x1, p.x);
    b.y0 = Math.min(b.y0, p.y);
    b.y1 = Math.max(b.y1, p.y);
  }
  return Number.isFinite(b.x0) ? b : null;
}

/** Zoom and pan: the wheel needs Ctrl (⌘ on a Mac), a mouse drag pans,
 * two fingers pinch to zoom. One finger is the page's: it scrolls, never
 * pans a chart (a page of charts could not be scrolled on a phone). */
function zoomOptions(mode) {
  return {
    pan: { enabled: true, mode, onPanStart: ({ event }) => event.pointerType !== 'touch', onPanComplete: ({ chart }) => chart.$onRange?.(chart) },
    zoom: {
      wheel: { enabled: true, modifierKey: 'ctrl' },
      pinch: { enabled: true },
      mode,
      onZoom: ({ chart }) => chart.$keepEqual?.(chart),
      onZoomComplete: ({ chart }) => chart.$onRange?.(chart),
    },
  };
}

/** The browser keeps one-finger scrolling over a chart (the zoom plugin's
 * Hammer.js claims every touch with `touch-action: none`); two-finger
 * gestures still reach the plugin's pinch. */
function touchScrolls(canvas) {
  canvas.style.touchAction = 'pan-x pan-y';
}

/** Metres per pixel of a chart's x and y axes. */
export function scaleOf(chart) {
  const { left, right, top, bottom } = chart.chartArea;
  return { x: (chart.scales.x.max - chart.scales.x.min) / (right - left), y: (chart.scales.y.max - chart.scales.y.min) / (bottom - top) };
}

/** Keeps a map at one metre per metre: a pinch whose fingers are not on a
 * diagonal zooms one axis only (the plugin's `pinchAxes`); the other axis
 * follows it about its centre. */
function keepEqual(chart) {
  const area = chart.chartArea;
  if (!area) return;
  const s = scaleOf(chart);
  if (!(s.x > 0 && s.y > 0) || Math.abs(s.x - s.y) <= 1e-9 * Math.max(s.x, s.y)) return;
  const last = chart.$scale ?? Math.sqrt(s.x * s.y);
  const target = Math.abs(s.x - last) >= Math.abs(s.y - last) ? s.x : s.y;
  const cx = (chart.scales.x.max + chart.scales.x.min) / 2;
  const cy = (chart.scales.y.max + chart.scales.y.min) / 2;
  const hw = (target * (area.right - area.left)) / 2;
  const hh = (target * (area.bottom - area.top)) / 2;
  Object.assign(chart.options.scales.x, { min: cx - hw, max: cx + hw });
  Object.assign(chart.options.scales.y, { min: cy - hh, max: cy + hh });
  chart.$scale = target;
  chart.update('none');
}

/** A value with its unit, for tooltips. */
const withUnit = (v, unit, digits = 3) => `${Number(v).toFixed(digits)}${unit ? ` ${unit}` : ''}`;

/** Back to the full view: the map refits, a time chart drops its limits. */
function resetView(chart) {
  if (chart.$reset) chart.$reset();
  else chart.resetZoom('none');
  chart.$onRange?.(chart);
}

function onDoubleClick(chart) {
  chart.canvas.addEventListener('dblclick', () => resetView(chart));
}

/** The orchard map: a scatter chart in the map frame, metres on the axes.
 * Its data is not sorted by x (rows, trees, trails), so Chart.js must
 * parse it (`parsing: false` makes Chart.js take every dataset as sorted
 * and draw only the index range it finds by bisection, which hid trees and
 * rows inside a zoomed view) and must not be told it is sorted
 * (`normalized: false`). */
export function mapChart(canvas, datasets, { onResize, name = 'Map' } = {}) {
  describe(canvas, name);
  const chart = new Chart(canvas, {
    type: 'scatter',
    data: { datasets },
    options: {
      parsing: true,
      normalized: false,
      onResize,
      scales: {
        x: { type: 'linear', title: { display: true, text: 'x [m] (map frame, east)' } },
        y: { type: 'linear', title: { display: true, text: 'y [m] (map frame, north)' } },
      },
      plugins: {
        legend: legendOptions(),
        zoom: zoomOptions('xy'),
        tooltip: { callbacks: { label: (c) => `${c.dataset.label}: x ${withUnit(c.parsed.x, 'm', 2)}, y ${withUnit(c.parsed.y, 'm', 2)}` } },
      },
    },
  });
  chart.$keepEqual = keepEqual;
  touchScrolls(canvas);
  onDoubleClick(chart);
  return chart;
}

/** A time-series chart: x is trial time [s]; `series` are {label, color,
 * data: [{x, y}], dash?, unit?, group?, groupColor?}; `unit` is the y unit
 * for the tooltip (a series may name its own); series of one `group` share
 * a legend entry. Data must be sorted by t. */
export function timeChart(canvas, { title, name, yLabel, unit, series }) {
  describe(canvas, name || `${title || yLabel} over time`);
  const chart = new Chart(canvas, {
    type: 'line',
    data: {
      datasets: series.map((s) => ({
        label: s.label,
        data: s.data,
        borderColor: s.color,
        backgroundColor: s.color,
        borderDash: s.dash || [],
        borderWidth: s.width || 1.5,
        pointRadius: 0,
        spanGaps: true,
        unit: s.unit ?? unit,
        legendGroup: s.group,
        legendColor: s.groupColor,
      })),
    },
    options: {
      parsing: false,
      normalized: true,
      interaction: { mode: 'nearest', intersect: false, axis: 'x' },
      scales: { x: { type: 'linear', title: { display: true, text: 't [s]' } }, y: { title: { display: true, text: yLabel } } },
      plugins: {
        title: { display: !!title, text: title },
        legend: legendOptions(),
        zoom: zoomOptions('x'),
        tooltip: {
          callbacks: {
            title: (items) => (items.length ? `t = ${withUnit(items[0].parsed.x, 's', 2)}` : ''),
            label: (c) => `${c.dataset.label}: ${withUnit(c.parsed.y, c.dataset.unit)}`,
          },
        },
      },
    },
  });
  touchScrolls(canvas);
  onDoubleClick(chart);
  return chart;
}

/** Links the x-range of time charts: zooming or panning one sets the
 * others (through the zoom plugin, so that each can reset); resetting one
 * resets all. A guard stops the plugin's callbacks from echoing back. */
export function linkX(charts) {
  let busy = false;
  for (const c of charts) {
    c.$onRange = (src) => {
      if (busy) return;
      busy = true;
      try {
        const zoomed = src.isZoomedOrPanned?.();
        const { min, max } = src.scales.x;
        for (const o of charts) {
          if (o === src) continue;
          if (zoomed) o.zoomScale('x', { min, max }, 'none');
          else o.resetZoom('none');
        }
      } finally {
        busy = false;
      }
    };
  }
}

/** Sets the shared time cursor on charts (null clears it). */
export function setCursor(charts, t) {
  for (const c of charts) {
    c.$cursor = t;
    c.draw();
  }
}

/** A chart as an SVG document, drawn from the chart's own scales: axes
 * with their ticks and titles, every visible dataset as a polyline (a
 * scatter dataset without a line as circles), the title, and the legend
 * below the plot ([`legendEntries`]), never over it. */
export function chartSvg(chart) {
  const { width, height } = chart;
  const { left, right, top, bottom } = chart.chartArea;
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;' })[c]);
  const xs = chart.scales.x;
  const ys = chart.scales.y;
  // The legend goes below the plot, where the chart draws its own, in
  // rows that wrap at the chart's width; the document grows to hold it.
  const entries = legendEntries(chart).filter((e) => e.indices.some((i) => chart.isDatasetVisible(i)));
  const legendTop = chart.legend?.options?.display !== false && chart.legend?.top != null ? chart.legend.top + 4 : height + 4;
  const placed = [];
  let lx = 8;
  let ly = legendTop + 10;
  for (const e of entries) {
    const w = 28 + 6.2 * String(e.label).length + 14;
    if (lx + w > width - 8 && lx > 8) {
      lx = 8;
      ly += 16;
    }
    placed.push({ ...e, x: lx, y: ly });
    lx += w;
  }
  const svgHeight = Math.max(height, entries.length ? ly + 10 : height);
  const out = [
    `<svg xmlns="http://www.w3.org/2000/svg" width="${width}" height="${svgHeight}" viewBox="0 0 ${width} ${svgHeight}" font-family="sans-serif" font-size="11">`,
    `<rect width="100%" height="100%" fill="#fff"/>`,
    `<defs><clipPath id="area"><rect x="${left}" y="${top}" width="${right - left}" height="${bottom - top}"/></clipPath></defs>`,
  ];
  for (const t of xs.ticks) {
    const px = xs.getPixelForValue(t.value);
    out.push(`<line x1="${px}" y1="${top}" x2="${px}" y2="${bottom}" stroke="#e5e5e5"/>`);
    out.push(`<text x="${px}" y="${bottom + 14}" text-anchor="middle">${esc(t.label ?? t.value)}</text>`);
  }
  for (const t of ys.ticks) {
    const py = ys.getPixelForValue(t.value);
    out.push(`<line x1="${left}" y1="${py}" x2="${right}" y2="${py}" stroke="#e5e5e5"/>`);
    out.push(`<text x="${left - 4}" y="${py + 4}" text-anchor="end">${esc(t.label ?? t.value)}</text>`);
  }
  out.push(`<rect x="${left}" y="${top}" width="${right - left}" height="${bottom - top}" fill="none" stroke="#666"/>`);
  const xt = chart.options.scales.x.title?.text;
  const yt = chart.options.scales.y.title?.text;
  if (xt) out.push(`<text x="${(left + right) / 2}" y="${bottom + 30}" text-anchor="middle">${esc(xt)}</text>`);
  if (yt) out.push(`<text transform="translate(12 ${(top + bottom) / 2}) rotate(-90)" text-anchor="middle">${esc(yt)}</text>`);
  const title = chart.options.plugins?.title?.display ? chart.options.plugins.title.text : null;
  if (title) out.push(`<text x="${width / 2}" y="14" text-anchor="middle" font-weight="bold">${esc(title)}</text>`);
  out.push('<g clip-path="url(#area)">');
  chart.data.datasets.forEach((d, i) => {
    if (!chart.isDatasetVisible(i)) return;
    const color = d.borderColor || d.backgroundColor || '#000';
    const line = chart.config.type === 'line' || d.showLine;
    if (line) {
      let run = [];
      const flush = () => {
        if (run.length > 1) {
          const dash = d.borderDash?.length ? ` stroke-dasharray="${d.borderDash.join(' ')}"` : '';
          out.push(`<polyline fill="none" stroke="${color}" stroke-width="${d.borderWidth || 1.5}"${dash} points="${run.join(' ')}"/>`);
        }
        run = [];
      };
      for (const p of d.data) {
        if (p.y == null || p.x == null) flush();
        else run.push(`${xs.getPixelForValue(p.x).toFixed(1)},${ys.getPixelForValue(p.y).toFixed(1)}`);
      }
      flush();
    } else {
      for (const p of d.data) {
        if (p.y == null) continue;
        out.push(
          `<circle cx="${xs.getPixelForValue(p.x).toFixed(1)}" cy="${ys.getPixelForValue(p.y).toFixed(1)}" r="${Math.min(d.pointRadius ?? 3, 4)}" fill="${d.backgroundColor || color}"/>`,
        );
      }
    }
  });
  out.push('</g>');
  for (const e of placed) {
    const dash = e.dash?.length ? ` stroke-dasharray="${e.dash.join(' ')}"` : '';
    out.push(
      `<line x1="${e.x}" y1="${e.y - 4}" x2="${e.x + 22}" y2="${e.y - 4}" stroke="${e.color}" stroke-width="3"${dash}/><text x="${e.x + 28}" y="${e.y}">${esc(e.label)}</text>`,
    );
  }
  out.push('</svg>');
  return out.join('\n');
}

function save(name, href) {
  const a = h('a', { href, download: name });
  document.body.append(a);
  a.click();
  a.remove();
}

/** Width of an exported PNG [px]: 2400 px is 20 cm at 300 dpi. */
export const PRINT_WIDTH = 2400;

/** The chart drawn again at a pixel ratio that makes it PRINT_WIDTH wide,
 * as a PNG data URL; the chart on screen is restored after. */
export function printImage(chart) {
  const ratio = Math.max(2, PRINT_WIDTH / Math.max(1, chart.width));
  const before = chart.options.devicePixelRatio;
  chart.options.devicePixelRatio = ratio;
  chart.resize();
  const url = chart.toBase64Image('image/png', 1);
  chart.options.devicePixelRatio = before;
  chart.resize();
  return url;
}

/** Reset, PNG and SVG buttons for a chart; `name` is the file's stem and
 * `label` the chart's name, which each button says it acts on. */
export function chartTools(chart, name, label = chart.canvas.$name || name) {
  return h(
    'div',
    { class: 'chart-tools', role: 'group', 'aria-label': `${label}: zoom and export` },
    h(
      'button',
      { type: 'button', class: 'small', dataset: { testid: `reset-${name}` }, 'aria-label': `Reset zoom of ${label}`, onclick: () => resetView(chart) },
      'Reset zoom',
    ),
    h(
      'button',
      {
        type: 'button',
        class: 'small',
        dataset: { testid: `png-${name}` },
        'aria-label': `PNG of ${label}`,
        onclick: () => save(`${name}.png`, printImage(chart)),
      },
      'PNG',
    ),
    h(
      'button',
      {
        type: 'button',
        class: 'small',
        dataset: { testid: `svg-${name}` },
        'aria-label': `SVG of ${label}`,
        onclick: () => {
          const url = URL.createObjectURL(new Blob([chartSvg(chart)], { type: 'image/svg+xml' }));
          save(`${name}.svg`, url);
          setTimeout(() => URL.revokeObjectURL(url), 10_000);
        },
      },
      'SVG',
    ),
  );
}

/** Zips two columns into Chart.js points, dropping missing values. */
export function xy(xs, ys) {
  const out = [];
  for (let i = 0; i < xs.length; i++) if (xs[i] != null && ys[i] != null) out.push({ x: xs[i], y: ys[i] });
  return out;
}

export { Chart };
