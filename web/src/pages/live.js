// One trial, live or replayed. While it runs: progress along the path, the
// robot on the map with its 25 Hz trail, and charts of the tracking errors
// (x_e, y_e, θ_e, Eq. 5), the commands (v, ω) against the reference and the
// solver time, filled from every stored sample the live stream pushes (the
// few-hertz status only moves the progress bar). Opening it mid-trial first
// fills everything with the telemetry stored so far. Once the trial has
// ended the page is a replay of its stored 25 Hz telemetry: a timeline
// scrubber, play at 1–50×, the robot moving on the orchard map along its
// full-resolution trajectory, and a cursor at the same time on every chart.
// The charts share their x-zoom; hovering one moves the cursor on all.
// A robot's trial opens in Foxglove too: "Open in Foxglove" mints a
// single-use ticket and opens Foxglove's app on this server's
// foxglove.websocket.v1 socket for the robot.

import { api, can, downloadLink, get, post } from '../api.js';
import { chartTools, linkX, robotColor, setCursor, timeChart, xy } from '../charts.js';
import { errorBox, fmt, h } from '../dom.js';
import { createMap } from '../map.js';
import { store, subscribe } from '../store.js';

const ACTIVE = ['queued', 'running'];
const SPEEDS = [1, 2, 5, 10, 25, 50];

/** Index of the last sample at or before `t` in the sorted `ts`. */
export function sampleAt(ts, t) {
  let lo = 0;
  let hi = ts.length - 1;
  if (hi < 0 || t <= ts[0]) return 0;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (ts[mid] <= t) lo = mid;
    else hi = mid - 1;
  }
  return lo;
}

function notesEditor(trial, onSaved) {
  const notes = h(
    'textarea',
    { id: 'trial-notes', rows: 2, cols: 60, maxlength: 4000, placeholder: 'Notes: weather, ground, what you changed…' },
    trial.notes || '',
  );
  const tags = h('input', { id: 'trial-tags', size: 40, value: (trial.tags || []).join(', '), placeholder: 'tags, comma separated' });
  const err = h('span', { class: 'field-error', role: 'alert', dataset: { errorFor: 'tags' } });
  const save = h('button', { type: 'submit', class: 'small', id: 'save-notes' }, 'Save notes');
  const form = h(
    'form',
    {
      class: 'notes',
      onsubmit: async (e) => {
        e.preventDefault();
        err.textContent = '';
        try {
          const t = await api('PATCH', `/trials/${trial.id}`, {
            notes: notes.value,
            tags: tags.value
              .split(',')
              .map((x) => x.trim())
              .filter(Boolean),
          });
          save.textContent = 'Saved';
          setTimeout(() => (save.textContent = 'Save notes'), 1500);
          onSaved(t);
        } catch (x) {
          err.textContent = x.message;
        }
      },
    },
    h('label', { for: 'trial-notes' }, 'Notes '),
    notes,
    h('label', { for: 'trial-tags' }, ' Tags '),
    tags,
    save,
    err,
  );
  if (!can('operator')) [notes, tags, save].forEach((x) => (x.disabled = true));
  return form;
}

export function render(el, r) {
  const id = Number(r.arg);
  const msg = h('div');
  const head = h('div', { class: 'trial-head' });
  const notesHost = h('div');
  const progress = h('progress', { max: 1, value: 0, dataset: { testid: 'progress' } });
  const progressText = h('span', { dataset: { testid: 'progress-text' } }, '0 %');
  const stopBtn = h('button', { class: 'danger', id: 'stop-trial', hidden: !can('operator') }, 'Stop trial');
  const replayBar = h('div', { class: 'replay', dataset: { testid: 'replay' }, hidden: true });
  const mapHost = h('div', { class: 'live-map' });
  const canvases = ['chart-errors', 'chart-v', 'chart-omega', 'chart-solve'].map((t) => h('canvas', { dataset: { testid: t } }));
  const chartBoxes = canvases.map((c) => h('div', {}, h('div', { class: 'chart' }, c)));
  const numbers = h('div', { class: 'readout', dataset: { testid: 'live-numbers' } });
  // While the trial's robot is latched: its motors are held at zero, whatever it last reported.
  const latchNote = h('div', { class: 'latch-note', dataset: { testid: 'latch-note' }, hidden: true });
  el.append(
    h('h1', {}, `Trial #${id}`),
    msg,
    head,
    notesHost,
    h('div', { class: 'toolbar' }, h('label', {}, 'Progress ', progress), progressText, stopBtn),
    replayBar,
    latchNote,
    numbers,
    h('div', { class: 'live-grid' }, mapHost, h('div', { class: 'charts-col' }, ...chartBoxes)),
  );
  if (!Number.isInteger(id)) {
    msg.replaceChildren(errorBox(new Error('no trial id in the address')));
    return;
  }
  const charts = [
    timeChart(canvases[0], {
      title: 'Tracking error (robot frame, Eq. 5)',
      yLabel: 'x_e, y_e [m]; θ_e [rad]',
      series: [
        { label: 'x_e [m]', color: '#1f77b4', unit: 'm', data: [] },
        { label: 'y_e [m]', color: '#ff7f0e', unit: 'm', data: [] },
        { label: 'θ_e [rad]', color: '#2ca02c', unit: 'rad', data: [] },
      ],
    }),
    timeChart(canvases[1], {
      title: 'Linear velocity',
      yLabel: 'v [m/s]',
      unit: 'm/s',
      series: [
        { label: 'v command', color: '#d62728', data: [] },
        { label: 'v_r reference', color: '#333', dash: [5, 4], data: [] },
      ],
    }),
    timeChart(canvases[2], {
      title: 'Angular velocity',
      yLabel: 'ω [rad/s]',
      unit: 'rad/s',
      series: [
        { label: 'ω command', color: '#9467bd', data: [] },
        { label: 'ω_r reference', color: '#333', dash: [5, 4], data: [] },
      ],
    }),
    timeChart(canvases[3], {
      title: 'Controller solve time',
      yLabel: 'solve time [µs]',
      unit: 'µs',
      series: [{ label: 'solve time [µs]', color: '#8c564b', data: [] }],
    }),
  ];
  linkX(charts);
  ['errors', 'v', 'omega', 'solve'].forEach((n, i) => chartBoxes[i].append(chartTools(charts[i], `trial-${id}-${n}`)));
  // Where each chart's series come from, by series-column name.
  const COLUMNS = [
    [0, 0, 'e_x'],
    [0, 1, 'e_y'],
    [0, 2, 'e_theta'],
    [1, 0, 'v_cmd'],
    [1, 1, 'v_ref'],
    [2, 0, 'omega_cmd'],
    [2, 1, 'omega_ref'],
    [3, 0, 'solve_us'],
  ];
  let trial = null;
  let map = null;
  let closed = false; // after cleanup: late fetches and frames do nothing
  let robotId = null;
  let series = null; // the stored telemetry, full resolution
  let replay = null;

  // Foxglove's app on the robot's live socket. The window opens at the
  // click (a popup opened after an await is blocked), then goes to
  // Foxglove once the ticket is minted; the URL carries only the ticket,
  // which the socket takes once within 60 s.
  const foxgloveLink = (robot) => {
    const a = h(
      'a',
      { href: '#', dataset: { testid: 'open-foxglove' }, title: 'Watch this robot live in Foxglove (foxglove.websocket.v1)' },
      'Open in Foxglove',
    );
    a.addEventListener('click', async (ev) => {
      ev.preventDefault();
      const w = window.open('about:blank', '_blank');
      try {
        const t = await post('/foxglove/tickets', { robot_id: robot });
        const ws = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}${t.url}`;
        const url = `https://app.foxglove.dev/~/view?ds=foxglove-websocket&ds.url=${encodeURIComponent(ws)}`;
        a.dataset.url = url;
        if (w) {
          w.opener = null;
          w.location.href = url;
        }
      } catch (e) {
        if (w) w.close();
        a.replaceWith(errorBox(e));
      }
    });
    return a;
  };

  const robotName = () => store.robots.get(trial?.robot_id)?.name ?? (trial?.robot_id != null ? `robot ${trial.robot_id}` : 'simulator');

  const showHead = () => {
    if (!trial) return;
    const cfg = trial.config || {};
    head.replaceChildren(
      h(
        'span',
        {},
        `Controller `,
        h('strong', {}, trial.controller),
        trial.variant === 'paper' ? h('span', { title: "the paper's equations as printed", dataset: { testid: 'variant' } }, ' (paper variant)') : null,
        ` · ${trial.kind === 'simulation' ? 'simulation' : trial.kind === 'approach' ? `approach of ${robotName()} to the start of path ${cfg.approach_to}` : `robot ${robotName()}`} · status `,
        h('strong', { dataset: { testid: 'trial-status' } }, trial.status),
        trial.error ? h('span', { class: 'error' }, ` · ${trial.error}`) : null,
        cfg.seed != null ? ` · seed ${cfg.seed}, ${cfg.terrain} terrain, ${cfg.plant} plant` : '',
        ' · ',
        downloadLink(`/trials/${id}/telemetry`, { format: 'csv' }, 'CSV'),
        ' · ',
        downloadLink(`/trials/${id}/telemetry`, { format: 'mcap' }, 'MCAP (ROS 2)'),
        trial.robot_id != null ? [' · ', foxgloveLink(trial.robot_id)] : null,
        trial.status === 'completed' ? [' · ', h('a', { href: `#/compare?ids=${id}` }, 'Metrics')] : null,
      ),
    );
    if (!notesHost.firstChild) notesHost.append(notesEditor(trial, (t) => (trial = { ...trial, notes: t.notes, tags: t.tags })));
    stopBtn.disabled = !ACTIVE.includes(trial.status);
  };

  // The charts plot at most CHART_POINTS per series (a pixel column holds
  // no more); the map's trajectory keeps every sample.
  const CHART_POINTS = 5000;
  const fill = () => {
    const k = Math.max(1, Math.ceil(series.t.length / CHART_POINTS));
    const every = (a) => (k === 1 ? a : a.filter((_, i) => i % k === 0 || i === a.length - 1));
    const t = every(series.t);
    const end = series.t.length ? series.t[series.t.length - 1] : -Infinity;
    for (const [c, i, key] of COLUMNS) {
      // Samples that streamed in while the series was being read are newer
      // than its end: they stay.
      const newer = charts[c].data.datasets[i].data.filter((p) => p.x > end);
      charts[c].data.datasets[i].data = xy(t, every(series[key])).concat(newer);
    }
    charts.forEach((c) => c.update('none'));
  };

  const backfill = async () => {
    // Every stored sample (more may have arrived since the trial was read).
    const n = Math.min(100000, Math.max(5000, 2 * (trial.telemetry_samples || 0)));
    const s = await get(`/trials/${id}/series?points=${n}`);
    if (closed) return;
    series = s;
    fill();
    // The map's trail of a running trial starts from everything stored.
    if (ACTIVE.includes(trial.status) && robotId != null) store.trails.set(robotId, { trial_id: id, points: xy(s.x_est, s.y_est) });
    if (!ACTIVE.includes(trial.status)) {
      const end = s.t.length ? s.t[s.t.length - 1] : null;
      const done = trial.status === 'completed' ? 1 : end != null && trial.$duration ? Math.min(1, end / trial.$duration) : 0;
      showProgress(done, end);
      startReplay();
    }
  };

  const showProgress = (p, t) => {
    progress.value = p;
    progressText.textContent = `${(100 * p).toFixed(1)} %${t != null ? ` · t = ${fmt(t, 1)} s` : ''}`;
  };

  const load = async () => {
    trial = await get(`/trials/${id}`);
    if (closed) return;
    robotId = trial.robot_id;
    showHead();
    showLatch();
    if (!map) {
      const paths = await get('/paths');
      if (closed) return;
      const p = paths.find((x) => x.id === trial.path_id);
      trial.$duration = p?.duration_s ?? null;
      const finished = !ACTIVE.includes(trial.status);
      map = createMap(mapHost, {
        orchardId: p?.orchard_id ?? null,
        pathId: trial.path_id,
        only: finished ? -1 : (robotId ?? -1),
        height: 420,
        name: `trial-${id}-map`,
      });
    }
    if (trial.status === 'completed') showProgress(1, trial.metrics?.duration_s);
    await backfill();
  };
  load().catch((e) => msg.replaceChildren(errorBox(e)));

  // ----- replay of a finished trial -----
  function startReplay() {
    if (replay || !series?.t?.length) return;
    const ts = series.t;
    const T = ts[ts.length - 1];
    const trail = ts.map((_, i) => ({ x: series.x_est[i], y: series.y_est[i] }));
    const scrub = h('input', { type: 'range', min: ts[0], max: T, step: 0.04, value: T, 'aria-label': 'Replay time', dataset: { testid: 'scrubber' } });
    const play = h('button', { class: 'small', dataset: { testid: 'play' } }, '▶ Play');
    const speed = h(
      'select',
      { dataset: { testid: 'speed' }, 'aria-label': 'Replay speed' },
      ...SPEEDS.map((s) => h('option', { value: s, selected: s === 10 }, `${s}×`)),
    );
    const clock = h('span', { class: 'readout', dataset: { testid: 'replay-time' } });
    replayBar.hidden = false;
    replayBar.replaceChildren(h('strong', {}, 'Replay '), play, speed, scrub, clock);
    map.chart.canvas.dataset.replayPoints = String(trail.length);
    let playing = false;
    let last = null;
    let lastDraw = 0;
    const color = robotColor(trial.robot_id ?? 0);
    const who = trial.kind === 'simulation' ? `${trial.controller} (simulated)` : robotName();
    const seek = (t, drawCharts = true) => {
      const i = sampleAt(ts, t);
      const pose = { t: ts[i], x: series.x_est[i], y: series.y_est[i], theta: series.theta_est[i] };
      map.replay({ name: who, color, trail: trail.slice(0, i + 1), pose });
      clock.textContent = `t = ${ts[i].toFixed(2)} s of ${T.toFixed(1)} s`;
      numbers.textContent = `x_e ${fmt(series.e_x[i])} m · y_e ${fmt(series.e_y[i])} m · θ_e ${fmt(series.e_theta[i])} rad · v ${fmt(series.v_cmd[i])} (v_r ${fmt(series.v_ref[i])}) m/s · ω ${fmt(series.omega_cmd[i])} (ω_r ${fmt(series.omega_ref[i])}) rad/s`;
      if (drawCharts) setCursor(charts, ts[i]);
    };
    const frame = (now) => {
      if (!playing || closed) return;
      if (last != null) {
        const t = Math.min(T, Number(scrub.value) + ((now - last) / 1000) * Number(speed.value));
        scrub.value = t;
        const chartsDue = now - lastDraw > 66; // the charts at ~15 Hz, the map every frame
        if (chartsDue) lastDraw = now;
        seek(t, chartsDue);
        if (t >= T) {
          playing = false;
          play.textContent = '▶ Play';
          setCursor(charts, T);
          return;
        }
      }
      last = now;
      requestAnimationFrame(frame);
    };
    play.addEventListener('click', () => {
      playing = !playing;
      play.textContent = playing ? '❚❚ Pause' : '▶ Play';
      if (playing) {
        if (Number(scrub.value) >= T) scrub.value = ts[0];
        last = null;
        requestAnimationFrame(frame);
      }
    });
    scrub.addEventListener('input', () => seek(Number(scrub.value)));
    // Hovering a chart moves the replay there.
    charts.forEach((c) =>
      c.canvas.addEventListener('mousemove', (e) => {
        if (playing) return;
        const t = c.scales.x.getValueForPixel(e.offsetX);
        if (t >= ts[0] && t <= T) {
          scrub.value = t;
          seek(t);
        }
      }),
    );
    replay = { seek };
    seek(T);
  }

  stopBtn.addEventListener('click', async () => {
    try {
      trial = { ...trial, ...(await post(`/trials/${id}/stop`)) };
      showHead();
    } catch (e) {
      msg.replaceChildren(errorBox(e));
    }
  });

  const push = (chart, i, x, y) => {
    const d = chart.data.datasets[i].data;
    if (y == null || (d.length && x <= d[d.length - 1].x)) return;
    d.push({ x, y });
  };
  let pending = false;
  const redraw = () => {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      if (!closed) charts.forEach((c) => c.update('none'));
    });
  };
  const unsub = subscribe((ev) => {
    if (ev.type === 'trial' && ev.trial_id === id) {
      load().catch((e) => msg.replaceChildren(errorBox(e)));
      return;
    }
    // After a reconnect (or a lagged stream), what the stream missed comes
    // from storage: the trial's state first (it may have ended, say
    // interrupted by a server restart), then its samples.
    if (ev.type === 'refresh' && trial && ACTIVE.includes(trial.status)) {
      get(`/trials/${id}`)
        .then((t) => {
          if (t.status !== trial.status) return load();
          trial = { ...trial, ...t };
          return backfill();
        })
        .catch(() => {});
      return;
    }
    if (ev.type === 'samples' && ev.trial_id === id) {
      for (const s of ev.samples) for (const [c, i, k] of COLUMNS) push(charts[c], i, s.t, s[k]);
      redraw();
      return;
    }
    if (ev.type !== 'status' || ev.robot_id !== robotId || ev.live.trial_id !== id) return;
    const s = ev.live;
    if (trial && trial.status === 'queued') {
      trial.status = 'running';
      showHead();
    }
    showProgress(s.progress, s.t);
    // A latched robot's motors are held at zero whatever its last report said.
    const latched = store.robots.get(robotId)?.estop;
    const [v, w] = latched ? [0, 0] : s.command;
    // PD, CLF and SMC solve nothing: "n/a", as the comparison says.
    const solve = ['pd', 'clf', 'smc'].includes(trial?.controller) ? 'n/a' : `${fmt(s.solve_us, 0)} µs`;
    numbers.textContent = `x_e ${fmt(s.error[0])} m · y_e ${fmt(s.error[1])} m · θ_e ${fmt(s.error[2])} rad · v ${fmt(v)} (v_r ${fmt(s.reference[0])}) m/s · ω ${fmt(w)} (ω_r ${fmt(s.reference[1])}) rad/s · solve ${solve}${latched ? ' · E-STOP LATCHED: motors at zero' : ''}`;
  });
  // The latch shows at once, between status reports and after the trial.
  const showLatch = () => {
    const r = store.robots.get(robotId);
    latchNote.hidden = !r?.estop;
    latchNote.textContent = r?.estop ? `E-STOP LATCHED on ${r.name}: commanded v 0.000 m/s, ω 0.000 rad/s (motors held at zero until released)` : '';
  };
  const unsubEstop = subscribe((ev) => {
    if ((ev.type === 'estop' && ev.robot_id === robotId) || ev.type === 'refresh') showLatch();
  });
  return () => {
    closed = true;
    unsub();
    unsubEstop();
    map?.destroy();
    charts.forEach((c) => c.destroy());
  };
}
