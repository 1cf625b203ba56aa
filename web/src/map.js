// The orchard map, shared by the orchard page and the live trial view:
// trees and rows from the orchard's GeoJSON (map-frame coordinates in each
// feature's `properties.map`), the selected path coloured by segment, and
// each robot's live pose (a triangle along its heading), trail and the
// reference point it is tracking. Wheel or pinch zooms, drag pans, and
// "Fit" restores an equal-scale view of the whole orchard.

import { get } from './api.js';
import { boundsOf, fitEqual, headingRotation, mapChart, robotColor, segmentDatasets } from './charts.js';
import { deg, h } from './dom.js';
import { hasEstimate, store, subscribe } from './store.js';

/** Mounts a map in `container`; `only` limits the robots drawn to one id. */
export function createMap(container, { orchardId, pathId, only = null, height = 520 }) {
  const canvas = h('canvas', { dataset: { testid: 'map' } });
  const fit = h('button', { class: 'small', onclick: () => refit() }, 'Fit');
  const readout = h('div', { class: 'readout', dataset: { testid: 'map-readout' } });
  container.append(h('div', { class: 'map-wrap', style: `height:${height}px` }, canvas), h('div', { class: 'map-tools' }, fit, readout));

  let bounds = null;
  let closed = false; // after destroy(): late fetches and frames do nothing
  const robotSets = new Map(); // robot id -> {trail, pose, target}
  const chart = mapChart(canvas, [], { onResize: () => requestAnimationFrame(refit) });

  function refit() {
    if (closed) return;
    fitEqual(chart, bounds);
  }

  function robotDatasets(r, i) {
    const c = robotColor(i);
    const sets = {
      trail: {
        label: `${r.name} trail`,
        data: [],
        showLine: true,
        borderColor: c,
        backgroundColor: c,
        pointRadius: 0,
        borderWidth: 1.5,
        order: 2,
        hideInLegend: true,
      },
      pose: {
        label: `${r.name}`,
        data: [],
        pointStyle: 'triangle',
        pointRadius: 9,
        pointRotation: 0,
        backgroundColor: c,
        borderColor: '#000',
        borderWidth: 1,
        order: 0,
      },
      target: { label: `${r.name} reference`, data: [], pointStyle: 'crossRot', pointRadius: 8, borderColor: c, borderWidth: 2, order: 1, hideInLegend: true },
    };
    chart.data.datasets.push(sets.trail, sets.pose, sets.target);
    return sets;
  }

  function updateRobots() {
    if (closed) return;
    const robots = [...store.robots.values()].filter((r) => only == null || r.id === only);
    const lines = [];
    robots.forEach((r, i) => {
      if (!robotSets.has(r.id)) robotSets.set(r.id, robotDatasets(r, i));
      const sets = robotSets.get(r.id);
      const s = r.status;
      if (!hasEstimate(s)) {
        lines.push(h('span', { dataset: { testid: `map-pose-${r.name}` } }, `${r.name}: no estimate yet`));
        return;
      }
      sets.pose.data = [{ x: s.x, y: s.y }];
      sets.pose.pointRotation = headingRotation(s.theta);
      sets.trail.data = store.trails.get(r.id)?.points || [];
      sets.target.data = s.trial_id != null && s.target ? [{ x: s.target[0], y: s.target[1] }] : [];
      lines.push(
        h(
          'span',
          { dataset: { testid: `map-pose-${r.name}` } },
          `${r.name}: x ${s.x.toFixed(2)} m, y ${s.y.toFixed(2)} m, θ ${deg(s.theta)}°`,
          s.trial_id != null ? ` · trial #${s.trial_id} ${(100 * (s.progress || 0)).toFixed(0)} %` : '',
        ),
      );
    });
    readout.replaceChildren(...lines);
    chart.update('none');
  }

  async function load() {
    const ds = [];
    const pts = [];
    if (orchardId != null) {
      const o = await get(`/orchards/${orchardId}`);
      if (closed) return;
      const trees = o.features.filter((f) => f.properties.kind === 'tree').map((f) => ({ x: f.properties.map[0], y: f.properties.map[1] }));
      const rows = [];
      for (const f of o.features.filter((f) => f.properties.kind === 'row')) {
        const m = f.properties.map;
        rows.push({ x: m.x_start, y: m.y }, { x: m.x_end, y: m.y }, { x: m.x_end, y: null });
      }
      ds.push({ label: 'tree rows', data: rows, showLine: true, spanGaps: false, borderColor: '#a4c49a', borderWidth: 6, pointRadius: 0, order: 9 });
      ds.push({ label: 'trees', data: trees, pointRadius: 4, backgroundColor: '#2e7d32', borderColor: '#1b5e20', order: 8 });
      pts.push(...trees);
    }
    if (pathId != null) {
      const p = await get(`/paths/${pathId}`);
      if (closed) return;
      ds.push(...segmentDatasets(p.points));
      pts.push(...p.points);
    }
    chart.data.datasets = ds;
    robotSets.clear();
    bounds = boundsOf(pts);
    updateRobots();
    refit();
  }

  let pending = false;
  const unsub = subscribe((ev) => {
    if (ev.type !== 'status' && ev.type !== 'refresh' && ev.type !== 'robot') return;
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      updateRobots();
    });
  });
  const ready = load();
  return {
    ready,
    chart,
    destroy() {
      closed = true;
      unsub();
      chart.destroy();
    },
  };
}
