// The audit log: every start, stop, e-stop and release, and every change of
// accounts and tokens, with who did it and when, newest first; filtered by
// action, paged with "Older".

import { get } from '../api.js';
import { errorBox, h, when } from '../dom.js';
import { store } from '../store.js';

const ACTIONS = [
  'trial_start',
  'trial_force',
  'go_to_start',
  'teleop_take',
  'teleop_release',
  'teleop_break',
  'trial_stop',
  'simulation_start',
  'estop',
  'estop_fleet',
  'release',
  'release_fleet',
  'trial_annotate',
  'trial_delete',
  'sign_in',
  'sign_out',
  'operator_create',
  'operator_update',
  'operator_delete',
  'token_issue',
  'token_revoke',
  'robot_register',
  'robot_settings',
  'health_warning',
  'health_clear',
];

export function render(el) {
  const actionSel = h(
    'select',
    { id: 'audit-action' },
    h('option', { value: '' }, 'every action'),
    ...ACTIONS.map((a) => h('option', { value: a }, a.replace(/_/g, ' '))),
  );
  const body = h('tbody');
  const msg = h('div');
  const older = h('button', { class: 'small', id: 'audit-older' }, 'Older');
  el.append(
    h('h1', {}, 'Audit log'),
    h('div', { class: 'toolbar' }, h('label', {}, 'Action ', actionSel)),
    msg,
    h(
      'div',
      { class: 'table-scroll' },
      h(
        'table',
        { class: 'grid', dataset: { testid: 'audit' } },
        h(
          'thead',
          {},
          h(
            'tr',
            {},
            ['When', 'Who', 'Role', 'Action', 'Robot', 'Trial', 'Detail'].map((c) => h('th', {}, c)),
          ),
        ),
        body,
      ),
    ),
    older,
  );
  let last = null;
  const load = async (more) => {
    const q = new URLSearchParams({ limit: '100' });
    if (actionSel.value) q.set('action', actionSel.value);
    if (more && last != null) q.set('before', String(last));
    const list = await get(`/audit?${q}`);
    const rows = list.map((e) =>
      h(
        'tr',
        { dataset: { testid: `audit-${e.id}` } },
        h('td', {}, when(e.at)),
        h('td', {}, h('strong', {}, e.actor)),
        h('td', {}, e.role),
        h('td', {}, e.action.replace(/_/g, ' ')),
        h('td', {}, e.robot_id != null ? (store.robots.get(e.robot_id)?.name ?? `robot ${e.robot_id}`) : '–'),
        h('td', {}, e.trial_id != null ? h('a', { href: `#/live/${e.trial_id}` }, `#${e.trial_id}`) : '–'),
        h('td', {}, e.detail),
      ),
    );
    if (more) body.append(...rows);
    else body.replaceChildren(...(rows.length ? rows : [h('tr', {}, h('td', { colspan: 7 }, 'Nothing recorded yet.'))]));
    if (list.length) last = list[list.length - 1].id;
    older.hidden = list.length < 100;
  };
  actionSel.addEventListener('change', () => load(false).catch((e) => msg.replaceChildren(errorBox(e))));
  older.addEventListener('click', () => load(true).catch((e) => msg.replaceChildren(errorBox(e))));
  load(false).catch((e) => msg.replaceChildren(errorBox(e)));
  const timer = setInterval(() => !last || load(false).catch(() => {}), 5000);
  return () => clearInterval(timer);
}
