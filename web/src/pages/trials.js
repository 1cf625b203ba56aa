// Trials: every robot trial and simulation, newest first, filtered by
// robot, controller and status (kept in the address, so a filtered view can
// be bookmarked). Tick trials and compare them.

import { downloadLink, get } from '../api.js';
import { errorBox, fmt, h, when } from '../dom.js';

const STATUSES = ['queued', 'running', 'completed', 'stopped', 'failed', 'interrupted'];
const CONTROLLERS = ['pd', 'clf', 'smc', 'nmpc', 'tbnmpc', 'mpsmc'];

export function render(el, r) {
  const q = r.query;
  const robotSel = h('select', { id: 'filter-robot' }, h('option', { value: '' }, 'any robot'), h('option', { value: 'sim' }, 'simulations'));
  const ctrlSel = h(
    'select',
    { id: 'filter-controller' },
    h('option', { value: '' }, 'any controller'),
    ...CONTROLLERS.map((c) => h('option', { value: c }, c)),
  );
  const statusSel = h('select', { id: 'filter-status' }, h('option', { value: '' }, 'any status'), ...STATUSES.map((s) => h('option', { value: s }, s)));
  const compareBtn = h('button', { class: 'primary', id: 'compare-selected', disabled: true }, 'Compare selected');
  const body = h('tbody');
  const msg = h('div');
  el.append(
    h('h1', {}, 'Trials'),
    h(
      'div',
      { class: 'toolbar' },
      h('label', {}, 'Robot ', robotSel),
      h('label', {}, 'Controller ', ctrlSel),
      h('label', {}, 'Status ', statusSel),
      compareBtn,
    ),
    msg,
    h(
      'table',
      { class: 'grid', dataset: { testid: 'trials' } },
      h(
        'thead',
        {},
        h(
          'tr',
          {},
          ['', 'Trial', 'Kind', 'Robot', 'Controller', 'Path', 'Status', 'Created', 'Duration [s]', 'RMSE sum', 'Export'].map((c) => h('th', {}, c)),
        ),
      ),
      body,
    ),
  );
  const selected = new Set();
  const sync = () => {
    compareBtn.disabled = selected.size === 0;
    compareBtn.textContent = `Compare selected (${selected.size})`;
  };
  compareBtn.addEventListener('click', () => (location.hash = `#/compare?ids=${[...selected].join(',')}`));

  let robots = new Map();
  let paths = new Map();
  const load = async () => {
    const params = new URLSearchParams();
    if (robotSel.value && robotSel.value !== 'sim') params.set('robot_id', robotSel.value);
    if (ctrlSel.value) params.set('controller', ctrlSel.value);
    if (statusSel.value) params.set('status', statusSel.value);
    history.replaceState(null, '', `#/trials?robot=${robotSel.value}&controller=${ctrlSel.value}&status=${statusSel.value}`);
    let list = await get(`/trials?${params}`);
    if (robotSel.value === 'sim') list = list.filter((t) => t.kind === 'simulation');
    body.replaceChildren(
      ...(list.length
        ? list.map((t) => {
            const box = h('input', {
              type: 'checkbox',
              checked: selected.has(t.id),
              disabled: t.status !== 'completed',
              title: t.status === 'completed' ? 'select for comparison' : 'only completed trials have metrics',
            });
            box.addEventListener('change', () => {
              if (box.checked) selected.add(t.id);
              else selected.delete(t.id);
              sync();
            });
            const dur = t.finished_at && (t.started_at || t.created_at) ? t.finished_at - (t.started_at || t.created_at) : null;
            return h(
              'tr',
              { dataset: { testid: `trial-${t.id}` } },
              h('td', {}, box),
              h('td', {}, h('a', { href: `#/live/${t.id}` }, `#${t.id}`)),
              h('td', {}, t.kind),
              h('td', {}, t.robot_id != null ? (robots.get(t.robot_id)?.name ?? t.robot_id) : '–'),
              h('td', {}, t.controller),
              h('td', {}, paths.get(t.path_id)?.name ?? t.path_id),
              h('td', {}, h('span', { class: `pill status-${t.status}` }, t.status), t.error ? h('small', { class: 'error' }, ` ${t.error}`) : null),
              h('td', {}, when(t.created_at)),
              h('td', { class: 'num' }, fmt(t.metrics?.duration_s ?? dur, 1)),
              h('td', { class: 'num' }, fmt(t.metrics?.rmse?.sum, 4)),
              h(
                'td',
                {},
                downloadLink(`/trials/${t.id}/telemetry`, { format: 'csv' }, 'CSV'),
                ' ',
                downloadLink(`/trials/${t.id}/telemetry`, { format: 'mcap' }, 'MCAP'),
              ),
            );
          })
        : [h('tr', {}, h('td', { colspan: 11 }, 'No trials match.'))]),
    );
  };
  for (const s of [robotSel, ctrlSel, statusSel]) s.addEventListener('change', () => load().catch((e) => msg.replaceChildren(errorBox(e))));
  Promise.all([get('/robots'), get('/paths')])
    .then(([rs, ps]) => {
      robots = new Map(rs.map((x) => [x.id, x]));
      paths = new Map(ps.map((x) => [x.id, x]));
      robotSel.append(...rs.map((x) => h('option', { value: x.id }, x.name)));
      robotSel.value = q.get('robot') || '';
      ctrlSel.value = q.get('controller') || '';
      statusSel.value = q.get('status') || '';
      return load();
    })
    .catch((e) => msg.replaceChildren(errorBox(e)));
  const timer = setInterval(() => load().catch(() => {}), 5000);
  return () => clearInterval(timer);
}
