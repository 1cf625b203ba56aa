// Operator accounts (admin only): who may sign in, with which role, and
// their passwords. Removing an account or changing its role or password
// ends its sessions. The last admin can be neither demoted nor removed.

import { api, get, post, session } from '../api.js';
import { errorBox, h, when } from '../dom.js';
import { field } from './start.js';

const ROLES = [
  ['viewer', 'viewer: reads, may press the e-stop'],
  ['operator', 'operator: also starts, stops and releases'],
  ['admin', 'admin: also accounts, tokens, retention'],
];

export function render(el) {
  const msg = h('div');
  const body = h('tbody');
  const name = field('Name', h('input', { id: 'op-name', name: 'name', autocomplete: 'off' }));
  const role = field('Role', h('select', { id: 'op-role', name: 'role' }, ...ROLES.map(([v, l]) => h('option', { value: v }, l))));
  const password = field('Password', h('input', { id: 'op-password', name: 'password', type: 'password', autocomplete: 'new-password' }), '8–256 characters');
  const form = h(
    'form',
    { class: 'card', novalidate: true },
    h('h2', {}, 'Add an operator'),
    h('div', { class: 'fields' }, name.el, role.el, password.el),
    h('button', { type: 'submit', class: 'primary', id: 'add-operator' }, 'Add'),
  );
  el.append(
    h('h1', {}, 'Operators'),
    msg,
    h(
      'div',
      { class: 'table-scroll' },
      h(
        'table',
        { class: 'grid', dataset: { testid: 'operators' } },
        h(
          'thead',
          {},
          h(
            'tr',
            {},
            ['Name', 'Role', 'Since', ''].map((c) => h('th', {}, c)),
          ),
        ),
        body,
      ),
    ),
    form,
  );
  const fields = { name, role, password };
  const load = async () => {
    const list = await get('/operators');
    body.replaceChildren(
      ...list.map((o) => {
        const sel = h('select', { 'aria-label': `role of ${o.name}` }, ...ROLES.map(([v]) => h('option', { value: v, selected: v === o.role }, v)));
        sel.addEventListener('change', () =>
          api('PATCH', `/operators/${o.id}`, { role: sel.value })
            .then(load)
            .catch((e) => {
              msg.replaceChildren(errorBox(e));
              sel.value = o.role;
            }),
        );
        const remove = h('button', { class: 'small danger', disabled: o.name === session?.name }, 'Remove');
        remove.addEventListener('click', () => {
          if (!confirm(`Remove ${o.name}? Their sessions end at once.`)) return;
          api('DELETE', `/operators/${o.id}`)
            .then(load)
            .catch((e) => msg.replaceChildren(errorBox(e)));
        });
        return h(
          'tr',
          { dataset: { testid: `operator-${o.name}` } },
          h('td', {}, h('strong', {}, o.name)),
          h('td', {}, sel),
          h('td', {}, when(o.created_at)),
          h('td', {}, remove),
        );
      }),
    );
  };
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    msg.replaceChildren();
    Object.values(fields).forEach((f) => (f.err.textContent = ''));
    try {
      await post('/operators', { name: name.control.value, role: role.control.value, password: password.control.value });
      name.control.value = '';
      password.control.value = '';
      await load();
    } catch (x) {
      if (fields[x.field]) fields[x.field].err.textContent = x.message;
      else msg.replaceChildren(errorBox(x));
    }
  });
  load().catch((e) => msg.replaceChildren(errorBox(e)));
}
