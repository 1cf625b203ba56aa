// Simulations from the dashboard: pick a path and controllers (each with
// its Table 1 parameters, editable), run them against the mock motors on
// the server, watch them finish, and land on their comparison with PD as
// the baseline when it ran.

import { get, post } from '../api.js';
import { errorBox, h } from '../dom.js';
import { paramEditor } from '../params.js';
import { fieldControls } from './start.js';

export function render(el) {
  const msg = h('div');
  const pathSel = h('select', { id: 'sim-path' });
  const boxes = h('div', { class: 'controller-boxes' });
  const editorsHost = h('div');
  const fc = fieldControls('sim');
  const run = h('button', { type: 'submit', class: 'primary', id: 'run-simulation' }, 'Run simulations');
  const status = h('div', { dataset: { testid: 'sim-status' } });
  const form = h(
    'form',
    { class: 'card', novalidate: true },
    h('div', { class: 'fields' }, h('div', { class: 'field' }, h('label', { for: 'sim-path' }, 'Path'), pathSel), ...Object.values(fc.fields).map((f) => f.el)),
    h('fieldset', {}, h('legend', {}, 'Controllers'), boxes),
    editorsHost,
    run,
  );
  el.append(
    h('h1', {}, 'Simulate'),
    h(
      'p',
      { class: 'hint' },
      'Runs on the server against the mock motors (the skid-steer simulator with slip), through the same EKF and controllers as the robot. Results are stored as trials.',
    ),
    msg,
    form,
    status,
  );

  let editors = [];
  let timer = null;
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    msg.replaceChildren();
    const chosen = editors.filter((x) => x.box.checked);
    if (!chosen.length) {
      msg.replaceChildren(errorBox(new Error('choose at least one controller')));
      return;
    }
    const fv = fc.read();
    const valid = await Promise.all(chosen.map((x) => x.editor.check()));
    if (!fv || valid.includes(false)) {
      chosen.filter((_, i) => !valid[i]).forEach((x) => (x.details.open = true));
      return;
    }
    run.disabled = true;
    try {
      const res = await post('/simulations', {
        path_id: Number(pathSel.value),
        controllers: chosen.map((x) => ({ controller: x.editor.name, params: x.editor.values() })),
        ...fv,
      });
      const ids = res.trial_ids;
      const pdAt = chosen.findIndex((x) => x.editor.name === 'pd');
      const pd = pdAt >= 0 ? { id: ids[pdAt] } : null;
      const poll = async () => {
        const ts = await Promise.all(ids.map((id) => get(`/trials/${id}`)));
        status.replaceChildren(
          h(
            'ul',
            {},
            ts.map((t) => h('li', {}, `#${t.id} ${t.controller}: ${t.status}${t.error ? ` (${t.error})` : ''}`)),
          ),
        );
        if (ts.every((t) => !['queued', 'running'].includes(t.status))) {
          clearInterval(timer);
          run.disabled = false;
          const done = ts.filter((t) => t.status === 'completed').map((t) => t.id);
          if (done.length) location.hash = `#/compare?ids=${done.join(',')}${pd && done.includes(pd.id) ? `&baseline=${pd.id}` : ''}`;
          else msg.replaceChildren(errorBox(new Error('no simulation completed')));
        }
      };
      timer = setInterval(() => poll().catch((x) => msg.replaceChildren(errorBox(x))), 1000);
      poll().catch(() => {});
    } catch (x) {
      run.disabled = false;
      const m = /^controllers\[(\d+)\]\.params\.?(.*)$/.exec(x.field || '');
      if (m && chosen[Number(m[1])]) {
        chosen[Number(m[1])].details.open = true;
        if (!chosen[Number(m[1])].editor.showError(m[2], x.message)) msg.replaceChildren(errorBox(x));
      } else if (fc.fields[x.field]) fc.fields[x.field].err.textContent = x.message;
      else msg.replaceChildren(errorBox(x));
    }
  });

  Promise.all([get('/paths'), get('/controllers')])
    .then(([paths, ctrls]) => {
      pathSel.replaceChildren(...paths.map((p) => h('option', { value: p.id }, `${p.name} · ${p.duration_s.toFixed(0)} s`)));
      if (paths.length) pathSel.value = paths[paths.length - 1].id;
      editors = ctrls.map((c) => {
        const box = h('input', { type: 'checkbox', checked: true, id: `sim-${c.name}`, value: c.name });
        const editor = paramEditor(c, { idPrefix: 'sim' });
        const details = h('details', { class: 'sim-params' }, h('summary', {}, `${c.name.toUpperCase()} parameters`), editor.el);
        boxes.append(h('label', { class: 'check' }, box, ` ${c.title}`));
        box.addEventListener('change', () => (details.hidden = !box.checked));
        editorsHost.append(details);
        return { box, editor, details };
      });
    })
    .catch((e) => msg.replaceChildren(errorBox(e)));
  return () => clearInterval(timer);
}
