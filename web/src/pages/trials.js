// Trials: every robot trial and simulation, newest first, filtered by
// robot, controller, status and tag (kept in the address, so a filtered
// view can be bookmarked). The runs of one simulation batch are grouped
// under their batch. Each row shows the simulated field (seed, terrain,
// plant), the notes and tags, and the RMSE sum only for a completed trial:
// a stopped or failed trial's metrics cover part of the path and are shown
// as partial, never beside complete runs. Tick trials and compare them.

import { downloadLink, get } from '../api.js';
import { CONTROLLER_COLORS } from '../charts.js';
import { errorBox, fmt, h, when } from '../dom.js';

const STATUSES = ['queued', 'running', 'completed', 'stopped', 'failed', 'interrupted'];
const CONTROLLERS = ['pd', 'clf', 'smc', 'nmpc', 'tbnmpc', 'mpsmc'];
const COLUMNS = [
  '',
  'Trial',
  'Kind',
  'Robot',
  'Controller',
  'Path',
  'Status',
  'Seed / terrain / plant',
  'Created',
  'Duration [s]',
  'RMSE sum',
  'Notes, tags',
  'Export',
];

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
  const tagInput = h('input', { id: 'filter-tag', size: 12, placeholder: 'tag' });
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
      h('label', {}, 'Tag ', tagInput),
      compareBtn,
    ),
    msg,
    h(
      'div',
      { class: 'table-scroll' },
      h(
        'table',
        { class: 'grid', dataset: { testid: 'trials' } },
        h(
          'thead',
          {},
          h(
            'tr',
            {},
            COLUMNS.map((c) => h('th', {}, c)),
          ),
        ),
        body,
      ),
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

  const row = (t) => {
    const box = h('input', {
      type: 'checkbox',
      checked: selected.has(t.id),
      disabled: t.status !== 'completed',
      title: t.status === 'completed' ? 'select for comparison' : 'only completed trials are compared',
      'aria-label': `select trial ${t.id}`,
    });
    box.addEventListener('change', () => {
      if (box.checked) selected.add(t.id);
      else selected.delete(t.id);
      sync();
    });
    const dur = t.finished_at && (t.started_at || t.created_at) ? t.finished_at - (t.started_at || t.created_at) : null;
    const cfg = t.config || {};
    const rmse = t.metrics?.rmse?.sum;
    return h(
      'tr',
      { dataset: { testid: `trial-${t.id}` } },
      h('td', {}, box),
      h('td', {}, h('a', { href: `#/live/${t.id}` }, `#${t.id}`)),
      h('td', {}, t.kind),
      h('td', {}, t.robot_id != null ? (robots.get(t.robot_id)?.name ?? `robot ${t.robot_id}`) : '–'),
      h(
        'td',
        { dataset: { testid: `controller-${t.id}` } },
        h('span', { class: 'swatch', style: `background:${CONTROLLER_COLORS[t.controller] || '#999'}` }),
        t.controller,
        t.variant === 'paper' ? h('small', { title: "the paper's equations as printed" }, ' (paper)') : null,
      ),
      h('td', {}, paths.get(t.path_id)?.name ?? t.path_id),
      h('td', {}, h('span', { class: `pill status-${t.status}` }, t.status), t.error ? h('small', { class: 'error' }, ` ${t.error}`) : null),
      h('td', { dataset: { testid: `field-${t.id}` } }, cfg.seed != null ? `${cfg.seed} / ${cfg.terrain} / ${cfg.plant}` : '–'),
      h('td', {}, when(t.created_at)),
      h('td', { class: 'num' }, fmt(t.metrics?.duration_s ?? dur, 1)),
      h(
        'td',
        { class: 'num', dataset: { testid: `rmse-${t.id}` } },
        rmse == null
          ? '–'
          : t.metrics_partial
            ? h('span', { class: 'partial', title: 'over the part of the path the trial ran; not comparable' }, `${fmt(rmse, 4)} (partial)`)
            : fmt(rmse, 4),
      ),
      h(
        'td',
        {},
        (t.tags || []).map((x) => h('span', { class: 'tag' }, x)),
        t.notes ? h('small', { title: t.notes }, t.notes.length > 40 ? `${t.notes.slice(0, 40)}…` : t.notes) : null,
      ),
      h(
        'td',
        {},
        downloadLink(`/trials/${t.id}/telemetry`, { format: 'csv' }, 'CSV'),
        ' ',
        downloadLink(`/trials/${t.id}/telemetry`, { format: 'mcap' }, 'MCAP (ROS 2)'),
      ),
    );
  };

  /** Rows, with a heading above the runs of each simulation batch. */
  const grouped = (list) => {
    const out = [];
    const seen = new Set();
    for (const t of list) {
      if (t.batch == null) {
        out.push(row(t));
        continue;
      }
      if (seen.has(t.batch)) continue;
      seen.add(t.batch);
      const runs = list.filter((x) => x.batch === t.batch).sort((a, b) => a.id - b.id);
      const seeds = [...new Set(runs.map((x) => x.config?.seed))];
      const done = runs.filter((x) => x.status === 'completed').map((x) => x.id);
      out.push(
        h(
          'tr',
          { class: 'batch-head', dataset: { testid: `batch-${t.batch}` } },
          h(
            'th',
            { colspan: COLUMNS.length },
            `Simulation batch #${t.batch}: ${runs.length} runs, ${[...new Set(runs.map((x) => x.controller))].join(', ')}, ${seeds.length} seed${seeds.length > 1 ? 's' : ''} `,
            done.length ? h('a', { href: `#/compare?ids=${done.join(',')}` }, `compare its ${done.length} completed runs`) : null,
          ),
        ),
        ...runs.map(row),
      );
    }
    return out;
  };

  const load = async () => {
    const params = new URLSearchParams();
    if (robotSel.value && robotSel.value !== 'sim') params.set('robot_id', robotSel.value);
    if (ctrlSel.value) params.set('controller', ctrlSel.value);
    if (statusSel.value) params.set('status', statusSel.value);
    if (tagInput.value.trim()) params.set('tag', tagInput.value.trim());
    history.replaceState(
      null,
      '',
      `#/trials?robot=${robotSel.value}&controller=${ctrlSel.value}&status=${statusSel.value}&tag=${encodeURIComponent(tagInput.value.trim())}`,
    );
    let list = await get(`/trials?${params}`);
    if (robotSel.value === 'sim') list = list.filter((t) => t.kind === 'simulation');
    body.replaceChildren(...(list.length ? grouped(list) : [h('tr', {}, h('td', { colspan: COLUMNS.length }, 'No trials match.'))]));
  };
  for (const s of [robotSel, ctrlSel, statusSel, tagInput]) s.addEventListener('change', () => load().catch((e) => msg.replaceChildren(errorBox(e))));
  Promise.all([get('/robots'), get('/paths')])
    .then(([rs, ps]) => {
      robots = new Map(rs.map((x) => [x.id, x]));
      paths = new Map(ps.map((x) => [x.id, x]));
      robotSel.append(...rs.map((x) => h('option', { value: x.id }, x.name)));
      robotSel.value = q.get('robot') || '';
      ctrlSel.value = q.get('controller') || '';
      statusSel.value = q.get('status') || '';
      tagInput.value = q.get('tag') || '';
      return load();
    })
    .catch((e) => msg.replaceChildren(errorBox(e)));
  const timer = setInterval(() => load().catch(() => {}), 5000);
  return () => clearInterval(timer);
}
