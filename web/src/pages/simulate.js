// Simulations from the dashboard: pick a path, controllers (each with its
// Table 1 parameters, editable) and one or more seeds, run them against
// the mock motors on the server, watch them finish (each run's share of
// the path, the batch's percentage and an estimate of the time left, with
// a cancel), and land on their comparison with PD as the baseline when it
// ran. With several seeds the comparison shows mean ± σ over seeds.

import { can, get, post } from '../api.js';
import { isApproach } from '../store.js';
import { errorBox, h, reveal } from '../dom.js';
import { paramEditor } from '../params.js';
import { fieldControls } from './start.js';

/** "1", "1, 4, 9" or "1-10" → seeds, or a message naming what is wrong. */
export function parseSeeds(text) {
  const out = [];
  for (const part of text
    .split(',')
    .map((s) => s.trim())
    .filter(Boolean)) {
    const range = /^(\d+)\s*[-–]\s*(\d+)$/.exec(part);
    if (range) {
      const [a, b] = [Number(range[1]), Number(range[2])];
      if (b < a) return { error: `seeds: ${part} runs backwards` };
      for (let s = a; s <= b && out.length <= 10; s++) out.push(s);
    } else if (/^\d+$/.test(part)) out.push(Number(part));
    else return { error: `seeds: “${part}” is not a whole number or a range like 1-10` };
  }
  if (!out.length) return { error: 'seeds: give at least one seed' };
  if (out.length > 10) return { error: 'seeds: at most 10 seeds in one batch' };
  if (new Set(out).size !== out.length) return { error: 'seeds: a seed is given twice' };
  return { seeds: out };
}

export function render(el) {
  const msg = h('div');
  const pathSel = h('select', { id: 'sim-path' });
  const boxes = h('div', { class: 'controller-boxes' });
  const editorsHost = h('div');
  const fc = fieldControls('sim');
  // Several seeds replace the single seed field.
  fc.fields.seed.control.type = 'text';
  fc.fields.seed.control.value = '1';
  fc.fields.seed.el.querySelector('label').textContent = 'Seeds (e.g. 1 or 1-10)';
  fc.fields.seed.el.querySelector('small').textContent = 'several seeds give mean ± σ';
  const run = h('button', { type: 'submit', class: 'primary', id: 'run-simulation' }, 'Run simulations');
  const cancel = h('button', { type: 'button', class: 'danger', id: 'cancel-simulation', hidden: true }, 'Cancel');
  const status = h('div', { dataset: { testid: 'sim-status' } });
  // A viewer sees the form read-only, and why, before choosing anything.
  const viewer = !can('operator');
  const form = h(
    'form',
    { class: 'card', novalidate: true },
    h(
      'fieldset',
      { class: 'plain', disabled: viewer },
      h(
        'div',
        { class: 'fields' },
        h('div', { class: 'field' }, h('label', { for: 'sim-path' }, 'Path'), pathSel),
        ...Object.values(fc.fields).map((f) => f.el),
      ),
      h('fieldset', {}, h('legend', {}, 'Controllers'), boxes),
      editorsHost,
      run,
      ' ',
      cancel,
    ),
  );
  el.append(
    h('h1', {}, 'Simulate'),
    h(
      'p',
      { class: 'hint' },
      'Runs on the server against the mock motors (the skid-steer simulator with slip), through the same EKF and controllers as the robot. Results are stored as trials, grouped as one batch.',
    ),
    viewer
      ? h(
          'p',
          { class: 'notice', dataset: { testid: 'read-only' } },
          'Read only: you are signed in as a viewer, and simulations are run by operators and admins.',
        )
      : null,
    msg,
    form,
    status,
  );

  let editors = [];
  let timer = null;
  let active = [];
  cancel.addEventListener('click', async () => {
    cancel.disabled = true;
    await Promise.all(active.map((id) => post(`/trials/${id}/stop`).catch(() => null)));
  });
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    msg.replaceChildren();
    const chosen = editors.filter((x) => x.box.checked);
    if (!chosen.length) {
      msg.replaceChildren(errorBox(new Error('choose at least one controller')));
      return;
    }
    const seeds = parseSeeds(fc.fields.seed.control.value);
    fc.fields.seed.err.textContent = seeds.error || '';
    const valid = await Promise.all(chosen.map((x) => x.editor.check()));
    if (seeds.error || valid.includes(false)) {
      chosen.filter((_, i) => !valid[i]).forEach((x) => (x.details.open = true));
      return;
    }
    run.disabled = true;
    try {
      const path = Number(pathSel.value);
      const duration = Number(pathSel.selectedOptions[0]?.dataset.duration) || null;
      const res = await post('/simulations', {
        path_id: path,
        controllers: chosen.map((x) => ({ controller: x.editor.name, params: x.editor.values() })),
        seeds: seeds.seeds,
        terrain: fc.fields.terrain.control.value,
        plant: fc.fields.plant.control.value,
      });
      const ids = res.trial_ids;
      const started = Date.now();
      active = ids;
      cancel.hidden = false;
      cancel.disabled = false;
      const poll = async () => {
        const ts = await Promise.all(ids.map((id) => get(`/trials/${id}`)));
        const expected = duration ? duration * 25 : null;
        const share = (t) => (!['queued', 'running'].includes(t.status) ? 1 : expected ? Math.min(1, (t.telemetry_samples || 0) / expected) : 0);
        const done = ts.reduce((a, t) => a + share(t), 0) / ts.length;
        const elapsed = (Date.now() - started) / 1000;
        const eta = done > 0.02 && done < 1 ? (elapsed * (1 - done)) / done : null;
        active = ts.filter((t) => ['queued', 'running'].includes(t.status)).map((t) => t.id);
        status.replaceChildren(
          h(
            'p',
            { dataset: { testid: 'sim-progress' } },
            h('progress', { max: 1, value: done }),
            ` ${(100 * done).toFixed(0)} % of ${ts.length} runs`,
            eta != null ? ` · about ${Math.ceil(eta)} s left` : '',
          ),
          h(
            'ul',
            {},
            ts.map((t) =>
              h(
                'li',
                {},
                `#${t.id} ${t.controller}, seed ${t.config?.seed}: ${t.status}${['queued', 'running'].includes(t.status) ? ` (${(100 * share(t)).toFixed(0)} %)` : ''}${t.error ? ` (${t.error})` : ''}`,
              ),
            ),
          ),
        );
        if (!active.length) {
          clearInterval(timer);
          run.disabled = false;
          cancel.hidden = true;
          const ok = ts.filter((t) => t.status === 'completed');
          const pd = ok.find((t) => t.controller === 'pd');
          if (ok.length) location.hash = `#/compare?ids=${ok.map((t) => t.id).join(',')}${pd ? `&baseline=${pd.id}` : ''}`;
          else msg.replaceChildren(errorBox(new Error('no simulation completed')));
        }
      };
      timer = setInterval(() => poll().catch((x) => msg.replaceChildren(errorBox(x))), 1000);
      poll().catch(() => {});
    } catch (x) {
      run.disabled = false;
      const m = /^controllers\[(\d+)\]\.params\.?(.*)$/.exec(x.field || '');
      let shown = null;
      if (m && chosen[Number(m[1])]) {
        chosen[Number(m[1])].details.open = true;
        if (!chosen[Number(m[1])].editor.showError(m[2], x.message)) msg.replaceChildren((shown = errorBox(x)));
        else shown = chosen[Number(m[1])].details.querySelector('[aria-invalid="true"]');
      } else if (x.field && x.field.startsWith('seeds')) (shown = fc.fields.seed.err).textContent = x.message;
      else if (fc.fields[x.field]) (shown = fc.fields[x.field].err).textContent = x.message;
      else msg.replaceChildren((shown = errorBox(x)));
      reveal(shown);
    }
  });

  Promise.all([get('/paths'), get('/controllers')])
    .then(([paths, ctrls]) => {
      pathSel.replaceChildren(
        ...paths
          .filter((p) => !isApproach(p))
          .map((p) => h('option', { value: p.id, dataset: { duration: p.duration_s } }, `${p.name} · ${p.duration_s.toFixed(0)} s`)),
      );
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
