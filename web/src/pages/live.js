// Live trial view: progress along the path, the robot on the map, and
// rolling charts of the tracking errors (x_e, y_e, θ_e, Eq. 5), the
// commands (v, ω) against the reference, and the solver time, streamed
// from /api/v1/live. Opening it mid-trial first fills the charts with the
// telemetry stored so far; a finished trial shows its stored telemetry.

import { downloadLink, get, post } from '../api.js';
import { timeChart, xy } from '../charts.js';
import { errorBox, fmt, h } from '../dom.js';
import { createMap } from '../map.js';
import { store, subscribe } from '../store.js';

const MAX_POINTS = 6000;

export function render(el, r) {
  const id = Number(r.arg);
  const msg = h('div');
  const head = h('div', { class: 'trial-head' });
  const progress = h('progress', { max: 1, value: 0, dataset: { testid: 'progress' } });
  const progressText = h('span', { dataset: { testid: 'progress-text' } }, '0 %');
  const stopBtn = h('button', { class: 'danger', id: 'stop-trial' }, 'Stop trial');
  const mapHost = h('div', { class: 'live-map' });
  const c1 = h('canvas', { dataset: { testid: 'chart-errors' } });
  const c2 = h('canvas', { dataset: { testid: 'chart-v' } });
  const c3 = h('canvas', { dataset: { testid: 'chart-omega' } });
  const c4 = h('canvas', { dataset: { testid: 'chart-solve' } });
  const numbers = h('div', { class: 'readout', dataset: { testid: 'live-numbers' } });
  el.append(
    h('h1', {}, `Trial #${id}`),
    msg,
    head,
    h('div', { class: 'toolbar' }, h('label', {}, 'Progress ', progress), progressText, stopBtn),
    numbers,
    h('div', { class: 'live-grid' }, mapHost, h('div', { class: 'charts' }, ...[c1, c2, c3, c4].map((c) => h('div', { class: 'chart' }, c)))),
  );
  if (!Number.isInteger(id)) {
    msg.replaceChildren(errorBox(new Error('no trial id in the address')));
    return;
  }
  const charts = [
    timeChart(c1, {
      title: 'Tracking error (robot frame, Eq. 5)',
      yLabel: 'm, rad',
      series: [
        { label: 'x_e [m]', color: '#1f77b4', data: [] },
        { label: 'y_e [m]', color: '#ff7f0e', data: [] },
        { label: 'θ_e [rad]', color: '#2ca02c', data: [] },
      ],
    }),
    timeChart(c2, {
      title: 'Linear velocity',
      yLabel: 'v [m/s]',
      series: [
        { label: 'v command', color: '#d62728', data: [] },
        { label: 'v_r reference', color: '#333', dash: [5, 4], data: [] },
      ],
    }),
    timeChart(c3, {
      title: 'Angular velocity',
      yLabel: 'ω [rad/s]',
      series: [
        { label: 'ω command', color: '#9467bd', data: [] },
        { label: 'ω_r reference', color: '#333', dash: [5, 4], data: [] },
      ],
    }),
    timeChart(c4, { title: 'Controller solve time', yLabel: 'µs', series: [{ label: 'solve time [µs]', color: '#8c564b', data: [] }] }),
  ];
  const push = (chart, i, x, y) => {
    const d = chart.data.datasets[i].data;
    if (d.length && x <= d[d.length - 1].x) return;
    d.push({ x, y });
    if (d.length > MAX_POINTS) d.splice(0, d.length - MAX_POINTS);
  };
  let trial = null;
  let map = null;
  let closed = false; // after cleanup: late fetches and frames do nothing
  let robotId = null;

  const showHead = () => {
    if (!trial) return;
    const robot = store.robots.get(trial.robot_id);
    head.replaceChildren(
      h(
        'span',
        {},
        `Controller `,
        h('strong', {}, trial.controller),
        ` · robot ${robot?.name ?? trial.robot_id ?? 'simulator'} · status `,
        h('strong', { dataset: { testid: 'trial-status' } }, trial.status),
        trial.error ? h('span', { class: 'error' }, ` · ${trial.error}`) : null,
        ' · ',
        downloadLink(`/trials/${id}/telemetry`, { format: 'csv' }, 'CSV'),
        ' · ',
        downloadLink(`/trials/${id}/telemetry`, { format: 'mcap' }, 'MCAP'),
        trial.status === 'completed' ? [' · ', h('a', { href: `#/compare?ids=${id}` }, 'Metrics')] : null,
      ),
    );
    stopBtn.disabled = !['queued', 'running'].includes(trial.status);
  };

  const backfill = async () => {
    const s = await get(`/trials/${id}/series?points=3000`);
    if (closed) return;
    charts[0].data.datasets.forEach((d, i) => (d.data = xy(s.t, [s.e_x, s.e_y, s.e_theta][i])));
    charts[1].data.datasets[0].data = xy(s.t, s.v_cmd);
    charts[1].data.datasets[1].data = xy(s.t, s.v_ref);
    charts[2].data.datasets[0].data = xy(s.t, s.omega_cmd);
    charts[2].data.datasets[1].data = xy(s.t, s.omega_ref);
    charts[3].data.datasets[0].data = xy(s.t, s.solve_us);
    charts.forEach((c) => c.update('none'));
  };

  const load = async () => {
    trial = await get(`/trials/${id}`);
    if (closed) return;
    robotId = trial.robot_id;
    showHead();
    if (!map) {
      const paths = await get('/paths');
      if (closed) return;
      const p = paths.find((x) => x.id === trial.path_id);
      map = createMap(mapHost, { orchardId: p?.orchard_id ?? null, pathId: trial.path_id, only: robotId ?? -1, height: 420 });
    }
    await backfill();
  };
  load().catch((e) => msg.replaceChildren(errorBox(e)));
  // Live status comes at a few hertz of wall time; while the trial runs the
  // charts are refilled from the stored 25 Hz telemetry every few seconds.
  const refill = setInterval(() => {
    if (trial && ['queued', 'running'].includes(trial.status)) backfill().catch(() => {});
  }, 3000);

  stopBtn.addEventListener('click', async () => {
    try {
      trial = await post(`/trials/${id}/stop`);
      showHead();
    } catch (e) {
      msg.replaceChildren(errorBox(e));
    }
  });

  let pending = false;
  const unsub = subscribe((ev) => {
    if (ev.type === 'trial' && ev.trial_id === id) {
      load().catch((e) => msg.replaceChildren(errorBox(e)));
      return;
    }
    if (ev.type !== 'status' || ev.robot_id !== robotId || ev.live.trial_id !== id) return;
    const s = ev.live;
    if (trial && trial.status === 'queued') {
      trial.status = 'running';
      showHead();
    }
    progress.value = s.progress;
    progressText.textContent = `${(100 * s.progress).toFixed(1)} % · t = ${fmt(s.t, 1)} s`;
    numbers.textContent = `x_e ${fmt(s.error[0])} m · y_e ${fmt(s.error[1])} m · θ_e ${fmt(s.error[2])} rad · v ${fmt(s.command[0])} (v_r ${fmt(s.reference[0])}) m/s · ω ${fmt(s.command[1])} (ω_r ${fmt(s.reference[1])}) rad/s · solve ${fmt(s.solve_us, 0)} µs`;
    const t = s.t;
    s.error.forEach((e, i) => push(charts[0], i, t, e));
    push(charts[1], 0, t, s.command[0]);
    push(charts[1], 1, t, s.reference[0]);
    push(charts[2], 0, t, s.command[1]);
    push(charts[2], 1, t, s.reference[1]);
    push(charts[3], 0, t, s.solve_us);
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      if (!closed) charts.forEach((c) => c.update('none'));
    });
  });
  return () => {
    closed = true;
    clearInterval(refill);
    unsub();
    map?.destroy();
    charts.forEach((c) => c.destroy());
  };
}
