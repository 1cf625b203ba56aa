// Start a trial: robot, path and controller, the controller's parameters
// (Table 1 defaults, editable, validated as you type), and the simulated
// field for mock motors (seed, terrain, plant). A server refusal (robot
// offline, busy or e-stopped, a bad parameter) shows next to its field.

import { can, get, post } from '../api.js';
import { errorBox, h, reveal } from '../dom.js';
import { paramEditor } from '../params.js';
import { store } from '../store.js';

/** A labelled control with its own error slot. */
export function field(label, control, note) {
  const err = h('span', { class: 'field-error', role: 'alert', dataset: { errorFor: control.name || control.id } });
  return { el: h('div', { class: 'field' }, h('label', { for: control.id }, label), control, note ? h('small', {}, note) : null, err), err, control };
}

/** Seed, terrain and plant of the mock motors, shared with simulations. */
export function fieldControls(idPrefix) {
  const seed = field('Seed', h('input', { id: `${idPrefix}-seed`, name: 'seed', type: 'number', min: 0, step: 1, value: '1' }), 'deterministic per seed');
  const terrain = field(
    'Terrain',
    h('select', { id: `${idPrefix}-terrain`, name: 'terrain' }, ...['soft', 'firm', 'snowmelt'].map((t) => h('option', { value: t }, t))),
    'mock motors only',
  );
  const plant = field(
    'Plant',
    h(
      'select',
      { id: `${idPrefix}-plant`, name: 'plant' },
      h('option', { value: 'dynamic' }, 'dynamic (force-based skid-steer)'),
      h('option', { value: 'icr' }, 'icr (kinematic, Mandow 2007)'),
    ),
  );
  const read = () => {
    const s = seed.control.value.trim();
    if (!/^\d+$/.test(s)) {
      seed.err.textContent = 'seed must be a whole number ≥ 0';
      return null;
    }
    seed.err.textContent = '';
    return { seed: Number(s), terrain: terrain.control.value, plant: plant.control.value };
  };
  return { fields: { seed, terrain, plant }, read };
}

export function render(el, r) {
  const msg = h('div');
  const robot = field('Robot', h('select', { id: 'robot', name: 'robot_id' }));
  // A robot's refusal (busy, offline, e-stopped) is about that robot only.
  robot.control.addEventListener('change', () => (robot.err.textContent = ''));
  const path = field('Path', h('select', { id: 'path', name: 'path_id' }));
  const controller = field('Controller', h('select', { id: 'controller', name: 'controller' }));
  const fc = fieldControls('trial');
  const paramsHost = h('div');
  const submit = h('button', { type: 'submit', class: 'primary', id: 'start-trial' }, 'Start trial');
  // A viewer sees the form read-only, and why, before typing anything.
  const viewer = !can('operator');
  const form = h(
    'form',
    { class: 'card', novalidate: true },
    h(
      'fieldset',
      { class: 'plain', disabled: viewer },
      h('div', { class: 'fields' }, robot.el, path.el, controller.el, ...Object.values(fc.fields).map((f) => f.el)),
      paramsHost,
      submit,
    ),
  );
  const readOnly = viewer
    ? h('p', { class: 'notice', dataset: { testid: 'read-only' } }, 'Read only: you are signed in as a viewer, and trials are started by operators and admins.')
    : null;
  el.append(h('h1', {}, 'Start a trial'), readOnly, msg, form);

  let editors = {};
  let editor = null;
  const showEditor = () => {
    editor = editors[controller.control.value];
    paramsHost.replaceChildren(editor.el);
    submit.disabled = false;
  };
  controller.control.addEventListener('change', showEditor);
  const fieldErrors = { robot_id: robot, path_id: path, controller, seed: fc.fields.seed, terrain: fc.fields.terrain, plant: fc.fields.plant };

  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    msg.replaceChildren();
    Object.values(fieldErrors).forEach((f) => (f.err.textContent = ''));
    const fieldVals = fc.read();
    const ok = await editor.check();
    if (!ok || !fieldVals) return;
    if (!robot.control.value) {
      robot.err.textContent = 'choose a robot';
      return;
    }
    submit.disabled = true;
    try {
      const t = await post('/trials', {
        robot_id: Number(robot.control.value),
        path_id: Number(path.control.value),
        controller: controller.control.value,
        params: editor.values(),
        ...fieldVals,
      });
      location.hash = `#/live/${t.id}`;
    } catch (x) {
      const name = x.field || '';
      let shown = null;
      if (name.startsWith('params')) {
        if (!editor.showError(name.replace(/^params\.?/, ''), x.message)) msg.replaceChildren((shown = errorBox(x)));
        else shown = el.querySelector('[aria-invalid="true"]');
      } else if (fieldErrors[name]) {
        (shown = fieldErrors[name].err).textContent = x.message;
      } else if (x.status === 409 || (x.status === 404 && /robot/.test(x.message))) {
        (shown = robot.err).textContent = x.message; // offline, busy or e-stopped
      } else if (x.status === 404 && /path/.test(x.message)) {
        (shown = path.err).textContent = x.message;
      } else {
        msg.replaceChildren((shown = errorBox(x)));
      }
      reveal(shown);
    } finally {
      submit.disabled = false;
    }
  });

  Promise.all([get('/robots'), get('/paths'), get('/controllers')])
    .then(([robots, paths, ctrls]) => {
      robot.control.replaceChildren(
        ...robots.map((x) => {
          const live = store.robots.get(x.id) || x;
          const state = live.estop
            ? 'e-stopped'
            : live.link !== 'online'
              ? 'offline'
              : live.status?.trial_id != null
                ? `busy (trial #${live.status.trial_id})`
                : 'ready';
          return h('option', { value: x.id }, `${x.name} (${state})`);
        }),
      );
      const wantRobot = r.query.get('robot');
      if (wantRobot) robot.control.value = wantRobot;
      path.control.replaceChildren(...paths.map((p) => h('option', { value: p.id }, `${p.name} · ${p.duration_s.toFixed(0)} s`)));
      if (paths.length) path.control.value = r.query.get('path') || paths[paths.length - 1].id;
      controller.control.replaceChildren(...ctrls.map((c) => h('option', { value: c.name }, c.title)));
      editors = Object.fromEntries(ctrls.map((c) => [c.name, paramEditor(c, { idPrefix: 'trial' })]));
      for (const ed of Object.values(editors)) ed.el.addEventListener('validity', (e) => (submit.disabled = !e.detail));
      controller.control.value = r.query.get('controller') || 'nmpc';
      showEditor();
    })
    .catch((e) => msg.replaceChildren(errorBox(e)));
}
