// The orchard map, shared by the orchard page, the live trial view and the
// replay: trees and rows from the orchard's GeoJSON, the selected path
// coloured by segment, and each robot's live pose (a triangle along its
// heading), its 25 Hz trail and the reference point it is tracking, in the
// robot's own colour. A replay draws its robot through `replay()` instead.
// Drag pans, Ctrl + wheel or pinch zooms, and a double-click or "Fit"
// restores an equal-scale view of the whole orchard.

import { get } from './api.js';
import { boundsOf, chartTools, fitEqual, headingRotation, mapChart, orchardDatasets, robotColor, segmentDatasets } from './charts.js';
import { deg, h } from './dom.js';
import { hasEstimate, store, subscribe } from './store.js';

/** Mounts a map in `container`; `only` limits the live robots drawn to one
 * id (-1: none, for a replay). */
export function createMap(container, { orchardId, pathId, only = null, height = 520, name = 'orchard-map' }) {
  const canvas = h('canvas', { dataset: { testid: 'map' } });
  const readout = h('div', { class: 'readout', dataset: { testid: 'map-readout' } });
  const wrap = h('div', { class: 'map-wrap', style: `height:${height}px` }, canvas);
  const tools = h('div', { class: 'map-tools' });
  container.append(wrap, tools);

  let bounds = null;
  let closed = false; // after destroy(): late fetches and frames do nothing
  const robotSets = new Map(); // robot id -> {trail, pose, target}
  let replaySets = null;
  const chart = mapChart(canvas, [], {
    onResize: () => requestAnimationFrame(refit),
    name: 'Orchard map: tree rows, trees, the path and the robots (x east, y north, metres)',
  });
  chart.$reset = () => {
    chart.resetZoom('none');
    refit();
  };
  const fit = h('button', { class: 'small', dataset: { testid: 'map-fit' }, onclick: () => chart.$reset() }, 'Fit');
  tools.append(fit, chartTools(chart, name), readout);

  function refit() {
    if (closed) return;
    fitEqual(chart, bounds);
  }

  function robotDatasets(r) {
    const c = robotColor(r.id);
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
    for (const r of robots) {
      if (!robotSets.has(r.id)) robotSets.set(r.id, robotDatasets(r));
      const sets = robotSets.get(r.id);
      const s = r.status;
      if (!hasEstimate(s)) {
        lines.push(h('span', { dataset: { testid: `map-pose-${r.name}` } }, `${r.name}: no estimate yet`));
        continue;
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
    }
    if (!replaySets) readout.replaceChildren(...lines);
    chart.update('none');
  }

  async function load() {
    const ds = [];
    const pts = [];
    if (orchardId != null) {
      const o = await get(`/orchards/${orchardId}`);
      if (closed) return;
      const { trees, datasets } = orchardDatasets(o);
      ds.push(...datasets);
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
    if (replaySets) chart.data.datasets.push(replaySets.trail, replaySets.pose);
    bounds = boundsOf(pts);
    updateRobots();
    refit();
  }

  /** Draws a replayed robot: its trajectory so far and its pose now. */
  function replay({ name: who, color, trail, pose }) {
    if (!replaySets) {
      replaySets = {
        trail: { label: `${who} trajectory`, data: [], showLine: true, borderColor: color, backgroundColor: color, pointRadius: 0, borderWidth: 1.5, order: 2 },
        pose: { label: who, data: [], pointStyle: 'triangle', pointRadius: 9, backgroundColor: color, borderColor: '#000', borderWidth: 1, order: 0 },
      };
      chart.data.datasets.push(replaySets.trail, replaySets.pose);
    }
    replaySets.trail.data = trail;
    replaySets.pose.data = pose ? [{ x: pose.x, y: pose.y }] : [];
    replaySets.pose.pointRotation = pose ? headingRotation(pose.theta) : 0;
    readout.replaceChildren(
      h(
        'span',
        { dataset: { testid: 'replay-pose' } },
        pose ? `${who} at t = ${pose.t.toFixed(2)} s: x ${pose.x.toFixed(2)} m, y ${pose.y.toFixed(2)} m, θ ${deg(pose.theta)}°` : '',
      ),
    );
    chart.update('none');
  }

  let pending = false;
  const unsub = subscribe((ev) => {
    if (!['status', 'refresh', 'robot', 'samples'].includes(ev.type)) return;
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
    replay,
    destroy() {
      closed = true;
      unsub();
      chart.destroy();
    },
  };
}
