// Start a trial: robot, path and controller, the controller's parameters
// (Table 1 defaults, editable, validated as you type), and the simulated
// field for mock motors (seed, terrain, plant). The robot's readiness for
// the path (RTK hold, pose at the start, sensors, e-stop, spool, battery)
// is a live checklist; the button says why it is disabled, and an operator
// may override it (recorded in the audit log). A server refusal (robot
// offline, busy or e-stopped, a bad parameter) shows next to its field.

import { can, get, post } from '../api.js';
import { errorBox, h, reveal } from '../dom.js';
import { paramEditor } from '../params.js';
import { isApproach, store, subscribe } from '../store.js';

/** How often the checklist asks the server again [ms]. */
const READINESS_PERIOD_MS = 1000;

const CHECK_NAMES = {
  link: 'Link',
  idle: 'Idle',
  estop: 'E-stop',
  rtk_fix: 'RTK fix',
  start_position: 'Position at start',
  start_heading: 'Heading at start',
  odometry: 'Wheel odometry',
  imu: 'IMU',
  gnss: 'GNSS',
  spool: 'Spool',
  disk: 'Disk',
  battery: 'Battery',
};

/** The readiness checklist: one row per check, pass or fail, its message. */
function checklist() {
  const list = h('ul', { class: 'checklist', dataset: { testid: 'readiness' } });
  const el = h('section', { class: 'card readiness', 'aria-live': 'polite' }, h('h2', {}, 'Readiness'), list);
  const show = (r, robotId, pathId) => {
    // Which robot and path the list is about (a test waits on them).
    list.dataset.robot = robotId;
    list.dataset.path = pathId;
    list.replaceChildren(
      ...r.checks.map((c) =>
        h(
          'li',
          { class: c.pass ? 'pass' : 'fail', dataset: { check: c.check, pass: String(c.pass) } },
          h('span', { class: 'mark', 'aria-hidden': 'true' }, c.pass ? '✓' : '✗'),
          h('strong', {}, CHECK_NAMES[c.check] || c.check),
          ' ',
          h('span', {}, c.message),
        ),
      ),
    );
  };
  const unknown = (why) => list.replaceChildren(h('li', { class: 'fail' }, why));
  return { el, show, unknown };
}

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
  const why = h('small', { class: 'why-disabled', dataset: { testid: 'why-disabled' }, 'aria-live': 'polite' });
  const force = h('input', { type: 'checkbox', id: 'force', name: 'force' });
  const forceField = h('label', { class: 'force', for: 'force' }, force, ' Start even though the robot is not ready (recorded in the audit log)');
  const checks = checklist();
  // Drive to the start: the robot plans and drives its own approach.
  const drive = h('button', { type: 'button', id: 'go-to-start', dataset: { testid: 'go-to-start' }, hidden: true }, 'Drive to start');
  const driveErr = h('span', { class: 'field-error', role: 'alert', dataset: { testid: 'go-to-start-error' } });
  checks.el.append(h('div', { class: 'drive' }, drive, ' ', driveErr));
  drive.addEventListener('click', async () => {
    driveErr.textContent = '';
    drive.disabled = true;
    try {
      const t = await post(`/robots/${robot.control.value}/go-to-start`, { path_id: Number(path.control.value) });
      location.hash = `#/live/${t.id}`;
    } catch (x) {
      driveErr.textContent = x.message;
      reveal(driveErr);
    } finally {
      drive.disabled = false;
    }
  });
  // The parameters' validity and the robot's readiness, each of which can hold the button.
  const state = { valid: true, ready: null, failing: '' };
  const updateButton = () => {
    const notReady = state.ready === false && !force.checked;
    submit.disabled = !state.valid || notReady;
    why.textContent = !state.valid ? 'Fix the parameters marked above.' : notReady ? `Not ready: ${state.failing}` : '';
    forceField.hidden = state.ready !== false;
  };
  force.addEventListener('change', updateButton);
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
      why,
      forceField,
    ),
  );
  const readOnly = viewer
    ? h('p', { class: 'notice', dataset: { testid: 'read-only' } }, 'Read only: you are signed in as a viewer, and trials are started by operators and admins.')
    : null;
  el.append(...[h('h1', {}, 'Start a trial'), readOnly, msg, checks.el, form].filter(Boolean));

  // The checklist follows the chosen robot and path, asked again every
  // second and at each status of that robot; a late answer for an earlier
  // choice is dropped.
  let closed = false;
  let asked = 0;
  const refresh = async () => {
    const rid = robot.control.value;
    const pid = path.control.value;
    if (!rid || !pid) return;
    const n = ++asked;
    try {
      const r = await get(`/robots/${rid}/readiness?path_id=${pid}`);
      if (closed || n !== asked) return;
      checks.show(r, rid, pid);
      state.ready = r.ready;
      // Offered when the robot could drive: only its pose keeps it from the start.
      const offStart = r.checks.filter((c) => !c.pass).map((c) => c.check);
      drive.hidden = !can('operator') || offStart.length === 0 || !offStart.every((c) => c === 'start_position' || c === 'start_heading');
      state.failing = r.checks
        .filter((c) => !c.pass)
        .map((c) => c.message)
        .join('; ');
    } catch (x) {
      if (closed || n !== asked) return;
      checks.unknown(`readiness unknown: ${x.message}`);
      state.ready = null;
    }
    updateButton();
  };
  const timer = setInterval(refresh, READINESS_PERIOD_MS);
  let lastEvent = 0;
  const unsubscribe = subscribe((ev) => {
    if (ev.type !== 'status' || String(ev.robot_id) !== robot.control.value) return;
    const now = Date.now();
    if (now - lastEvent < READINESS_PERIOD_MS / 2) return;
    lastEvent = now;
    refresh();
  });
  robot.control.addEventListener('change', refresh);
  path.control.addEventListener('change', refresh);

  let editors = {};
  let editor = null;
  const showEditor = () => {
    editor = editors[controller.control.value];
    paramsHost.replaceChildren(editor.el);
    state.valid = true;
    updateButton();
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
        ...(force.checked ? { force: true } : {}),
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
      updateButton();
    }
  });

  Promise.all([get('/robots'), get('/paths'), get('/controllers')])
    .then(([robots, all, ctrls]) => {
      const paths = all.filter((p) => !isApproach(p));
      robot.control.replaceChildren(
        ...robots.map((x) => {
          const live = store.robots.get(x.id) || x;
          const state = live.estop
            ? 'e-stopped'
            : live.link !== 'online'
              ? 'offline'
              : live.status?.trial_id != null
                ? `busy (trial #${live.status.trial_id})`
                : 'idle';
          return h('option', { value: x.id }, `${x.name} (${state})`);
        }),
      );
      const wantRobot = r.query.get('robot');
      if (wantRobot) robot.control.value = wantRobot;
      path.control.replaceChildren(...paths.map((p) => h('option', { value: p.id }, `${p.name} · ${p.duration_s.toFixed(0)} s`)));
      if (paths.length) path.control.value = r.query.get('path') || paths[paths.length - 1].id;
      controller.control.replaceChildren(...ctrls.map((c) => h('option', { value: c.name }, c.title)));
      editors = Object.fromEntries(ctrls.map((c) => [c.name, paramEditor(c, { idPrefix: 'trial' })]));
      for (const ed of Object.values(editors))
        ed.el.addEventListener('validity', (e) => {
          state.valid = !!e.detail;
          updateButton();
        });
      controller.control.value = r.query.get('controller') || 'nmpc';
      showEditor();
      refresh();
    })
    .catch((e) => msg.replaceChildren(errorBox(e)));
  return () => {
    closed = true;
    clearInterval(timer);
    unsubscribe();
  };
}
