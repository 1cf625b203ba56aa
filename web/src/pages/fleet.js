// Fleet: every robot with its link, e-stop, current trial, last pose, GNSS
// fix quality and health (battery, computer, spool, link), updated live;
// a health threshold crossed shows as a warning on its row. "Drive" opens
// teleoperation (#/drive/ID) of an idle robot nobody else drives; a driven
// robot's row says who drives it. While the dashboard's link to the server
// is down every row reads "stale" and is dimmed: what it shows may be old.

import { can, post, session } from '../api.js';
import { robotColor } from '../charts.js';
import { hasEstimate, linkState, refreshRobots, store, subscribe } from '../store.js';
import { deg, errorBox, fixName, fmt, h, when } from '../dom.js';
import { releaseButton } from '../estop.js';

const WARNINGS = {
  battery_low: 'battery low',
  disk_low: 'disk low',
  spool_backlog: 'spool backlog',
  link_slow: 'slow link',
};

const GIB = 1024 ** 3;

/// The health cell: the battery, the warnings, and (on wide screens) the
/// computer, spool and link figures.
export function healthCell(hl) {
  if (!hl) return ['–'];
  const b = hl.battery;
  const parts = [];
  if (b && b.percentage != null) parts.push(h('span', { class: 'battery' }, `${Math.round(b.percentage * 100)} %${b.charging ? ' ⚡' : ''}`));
  for (const w of hl.warnings || []) parts.push(h('span', { class: 'pill bad', dataset: { testid: 'health-warning' } }, WARNINGS[w] || w));
  const detail = [];
  if (hl.cpu_load != null) detail.push(`CPU ${Math.round(hl.cpu_load * 100)} %`);
  if (hl.memory_total_bytes) detail.push(`mem ${fmt(hl.memory_used_bytes / GIB, 1)}/${fmt(hl.memory_total_bytes / GIB, 1)} GiB`);
  if (hl.disk_free_bytes != null) detail.push(`disk ${fmt(hl.disk_free_bytes / GIB, 1)} GiB free`);
  detail.push(`spool ${hl.spool_samples || 0} (${fmt((hl.spool_bytes || 0) / 1024 ** 2, 1)} MiB)`);
  if (hl.link_rtt_s != null) detail.push(`RTT ${Math.round(hl.link_rtt_s * 1000)} ms`);
  parts.push(h('div', { class: 'hint hide-narrow' }, detail.join(' · ')));
  if (parts.length === 1) parts.unshift('–');
  return parts;
}

export function render(el) {
  const body = h('tbody');
  const table = h(
    'table',
    { class: 'grid', dataset: { testid: 'fleet' } },
    h(
      'thead',
      {},
      h(
        'tr',
        {},
        [
          ['Robot'],
          ['Link'],
          ['E-stop'],
          ['Trial'],
          ['Progress', 'hide-narrow'],
          ['Pose x, y [m], θ [°]'],
          ['GNSS fix', 'hide-narrow'],
          ['Health'],
          ['Last seen', 'hide-narrow'],
          [''],
        ].map(([c, cls]) => h('th', { class: cls }, c)),
      ),
    ),
    body,
  );
  const msg = h('div');
  el.append(
    h('h1', {}, 'Fleet'),
    msg,
    h('div', { class: 'table-scroll' }, table),
    h('p', { class: 'hint' }, 'Poses are the onboard EKF estimate in the map frame (REP-105), x east, y north, θ counter-clockwise from east.'),
  );

  // One row per robot, built once and then updated cell by cell: a live
  // update never replaces a control under the user's pointer or focus
  // (a press that straddles a redraw would land on a removed button).
  const rows = new Map();
  const set = (el, text) => {
    if (el.textContent !== text) el.textContent = text;
  };
  const rowOf = (r) => {
    let row = rows.get(r.id);
    if (row) return row;
    const cell = (cls) => h('td', { class: cls });
    row = {
      name: h('strong', {}, r.name),
      link: h('span', { class: 'pill', dataset: { testid: `link-${r.name}` } }),
      estop: h('span', {}),
      trial: cell(),
      progress: cell('hide-narrow'),
      pose: h('td', { class: 'num', dataset: { testid: `pose-${r.name}` } }),
      fix: cell('hide-narrow'),
      health: h('td', { dataset: { testid: `health-${r.name}` } }),
      healthKey: undefined,
      seen: cell('hide-narrow'),
      action: cell(),
      slot: h('span'),
      driver: h('span', { class: 'pill driven', hidden: true, dataset: { testid: `driver-${r.name}` } }),
      driveLink: h('a', { class: 'button small', href: `#/drive/${r.id}`, style: 'visibility:hidden', dataset: { testid: `drive-${r.name}` } }, 'Drive'),
      estopButton: h(
        'button',
        {
          class: 'estop small',
          type: 'button',
          'aria-label': `E-stop ${r.name}`,
          onclick: () =>
            post(`/robots/${r.id}/estop`)
              .then(refreshRobots)
              .catch((e) => msg.replaceChildren(errorBox(e))),
        },
        'E-stop',
      ),
      trialId: undefined,
    };
    row.tr = h(
      'tr',
      { dataset: { testid: `robot-${r.name}` } },
      h('td', {}, h('span', { class: 'swatch', style: `background:${robotColor(r.id)}` }), row.name, ' ', row.driver),
      h('td', {}, row.link),
      h('td', {}, row.estop),
      row.trial,
      row.progress,
      row.pose,
      row.fix,
      row.health,
      row.seen,
      row.action,
    );
    row.action.append(row.slot, ' ', row.driveLink);
    rows.set(r.id, row);
    return row;
  };
  const update = (r) => {
    const row = rowOf(r);
    const s = r.status || {};
    const estimated = hasEstimate(r.status);
    const link = linkState(r);
    row.tr.className = link === 'stale' ? 'stale' : '';
    set(row.link, link);
    row.link.className = `pill ${link === 'online' ? 'ok' : ''}`;
    set(row.estop, r.estop ? 'LATCHED' : 'clear');
    row.estop.className = r.estop ? 'pill bad' : '';
    if (row.trialId !== s.trial_id) {
      row.trialId = s.trial_id;
      row.trial.replaceChildren(s.trial_id != null ? h('a', { href: `#/live/${s.trial_id}` }, `#${s.trial_id}`) : '–');
    }
    if (s.trial_id != null) {
      let bar = row.progress.querySelector('progress');
      if (!bar) row.progress.replaceChildren((bar = h('progress', { max: 1, value: 0 })));
      bar.value = s.progress || 0;
    } else set(row.progress, '–');
    set(row.pose, estimated ? `${fmt(s.x, 2)}, ${fmt(s.y, 2)}, ${deg(s.theta)}` : '– (no estimate yet)');
    set(row.fix, estimated ? fixName(s.fix) : '–');
    const key = JSON.stringify(s.health || null);
    if (row.healthKey !== key) {
      row.healthKey = key;
      row.health.replaceChildren(...healthCell(s.health));
    }
    set(row.seen, when(r.last_seen));
    const action = r.estop ? (can('operator') ? releaseButton(r, 'fleet') : null) : row.estopButton;
    if (action ? row.slot.firstChild !== action || row.slot.childNodes.length !== 1 : row.slot.childNodes.length) {
      row.slot.replaceChildren(...(action ? [action] : []));
    }
    const driver = r.driver?.name;
    row.driver.hidden = !driver;
    set(row.driver, driver ? `driven by ${driver}` : '');
    // Hidden by visibility, never by removal: its space stays, so the
    // row's E-stop never moves under a press as trials start and end.
    const drivable = can('operator') && link === 'online' && !r.estop && s.trial_id == null && (!driver || driver === session?.name);
    row.driveLink.style.visibility = drivable ? 'visible' : 'hidden';
    row.driveLink.tabIndex = drivable ? 0 : -1;
    row.driveLink.setAttribute('aria-hidden', String(!drivable));
    return row.tr;
  };
  const draw = () => {
    const robots = [...store.robots.values()];
    if (!robots.length) {
      rows.clear();
      body.replaceChildren(
        h(
          'tr',
          {},
          h('td', { colspan: 10 }, 'No robots registered. Start aros-server with --demo for a simulated fleet, or register one with POST /api/v1/robots.'),
        ),
      );
      return;
    }
    for (const id of rows.keys()) if (!store.robots.has(id)) rows.delete(id);
    const trs = robots.map(update);
    // Rows move only when the fleet changes, not at every update.
    if (trs.length !== body.children.length || trs.some((tr, i) => body.children[i] !== tr)) body.replaceChildren(...trs);
  };
  draw();
  refreshRobots().catch((e) => msg.replaceChildren(errorBox(e)));
  let pending = false;
  const unsub = subscribe(() => {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      draw();
    });
  });
  return unsub;
}
