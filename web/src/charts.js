// Charts on Chart.js, with chartjs-plugin-zoom for zoom and pan: the
// orchard map (metres on both axes, equal scale), and time-series charts
// for tracking errors, commands and solver times.

import { Chart, registerables } from 'chart.js';
import zoomPlugin from 'chartjs-plugin-zoom';

/** Writes the number of plotted points to the canvas's `data-points`, so
 * that tests and screen readers can tell an empty chart from a drawn one. */
const pointCount = {
  id: 'arosPointCount',
  afterUpdate(chart) {
    const n = chart.data.datasets.reduce((a, d) => a + d.data.filter((p) => p && p.y != null).length, 0);
    chart.canvas.dataset.points = String(n);
  },
};

Chart.register(...registerables, zoomPlugin, pointCount);
Chart.defaults.animation = false;
Chart.defaults.font.family = 'system-ui, sans-serif';
Chart.defaults.maintainAspectRatio = false;

/** One colour per controller, the same on every page. */
export const CONTROLLER_COLORS = {
  pd: '#1f77b4',
  clf: '#ff7f0e',
  smc: '#2ca02c',
  nmpc: '#d62728',
  tbnmpc: '#9467bd',
  mpsmc: '#8c564b',
};
const ROBOT_COLORS = ['#d62728', '#1f77b4', '#9467bd', '#ff7f0e', '#17becf', '#e377c2'];
export const robotColor = (i) => ROBOT_COLORS[i % ROBOT_COLORS.length];

export const SEGMENTS = [
  { key: 'straight', label: 'straight', color: '#4c78a8' },
  { key: 'small_t_turn', label: 'small T-turn', color: '#f58518' },
  { key: 'large_t_turn', label: 'large T-turn', color: '#e45756' },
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
      order: 5,
    };
  });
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

const zoomOptions = {
  pan: { enabled: true, mode: 'xy' },
  zoom: { wheel: { enabled: true }, pinch: { enabled: true }, mode: 'xy' },
};

/** The orchard map: a scatter chart in the map frame, metres on the axes. */
export function mapChart(canvas, datasets, { onResize } = {}) {
  return new Chart(canvas, {
    type: 'scatter',
    data: { datasets },
    options: {
      parsing: false,
      normalized: true,
      onResize,
      scales: {
        x: { type: 'linear', title: { display: true, text: 'x [m] (map frame, east)' } },
        y: { type: 'linear', title: { display: true, text: 'y [m] (map frame, north)' } },
      },
      plugins: {
        legend: { position: 'bottom', labels: { filter: (item, data) => !data.datasets[item.datasetIndex].hideInLegend } },
        zoom: zoomOptions,
        tooltip: { callbacks: { label: (c) => `${c.dataset.label}: (${c.parsed.x.toFixed(2)} m, ${c.parsed.y.toFixed(2)} m)` } },
      },
    },
  });
}

/** A time-series chart: x is trial time [s]; `series` are {label, color,
 * data: [{x, y}], dash?}. Wheel zooms, drag pans. */
export function timeChart(canvas, { title, yLabel, series }) {
  return new Chart(canvas, {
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
      })),
    },
    options: {
      parsing: false,
      normalized: true,
      interaction: { mode: 'nearest', intersect: false, axis: 'x' },
      scales: { x: { type: 'linear', title: { display: true, text: 't [s]' } }, y: { title: { display: true, text: yLabel } } },
      plugins: {
        title: { display: !!title, text: title },
        legend: { position: 'bottom' },
        zoom: { ...zoomOptions, zoom: { ...zoomOptions.zoom, mode: 'x' }, pan: { enabled: true, mode: 'x' } },
      },
    },
  });
}

/** Zips two columns into Chart.js points, dropping missing values. */
export function xy(xs, ys) {
  const out = [];
  for (let i = 0; i < xs.length; i++) if (xs[i] != null && ys[i] != null) out.push({ x: xs[i], y: ys[i] });
  return out;
}

export { Chart };
