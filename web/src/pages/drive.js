// Drive: teleoperate one robot (`#/drive/ID`). Opening the page takes the
// robot's lease (POST /robots/{id}/teleop: one driver at a time, and the
// others see "driven by …"); leaving it gives the lease back. Three inputs
// make a twist (v, ω), scaled by the robot's caps:
//   - the on-screen joystick, for touch and mouse (pointer events);
//   - the keyboard: arrows or WASD, space to stop;
//   - a game controller (the Gamepad API): left stick.
// The twist goes over the live socket as {"type": "teleop", "robot_id", "v",
// "omega"} at 20 Hz while an input is held (and at once on a key press),
// then zeros for half a second. The robot applies its own rules: its caps
// and acceleration limits, a zero twist 250 ms after the last command (a
// closed tab, a dropped link), the geofence, and the e-stop above all.

import { api, can, post, session } from '../api.js';
import { deg, errorBox, fmt, h } from '../dom.js';
import { send, store, subscribe } from '../store.js';

/** How often the twist is sent while an input is held [ms] (20 Hz). */
const PERIOD_MS = 50;
/** Zeros are sent this long after the inputs return to rest [ms]. */
const TAIL_MS = 500;
/** How often the open page renews its lease [ms] (the server lets an unused one lapse after 30 s). */
const RENEW_MS = 10000;
/** A stick within this of its centre is at rest. */
const DEADZONE = 0.12;

const KEYS = {
  ArrowUp: 'up',
  KeyW: 'up',
  ArrowDown: 'down',
  KeyS: 'down',
  ArrowLeft: 'left',
  KeyA: 'left',
  ArrowRight: 'right',
  KeyD: 'right',
};

const BLOCKS = { geofence: 'held at the geofence: drive back in', sensor: 'held: a sensor is silent', estop: 'held by the e-stop' };

/** The on-screen joystick: a pad and its knob; `value()` is (x right, y up) in the unit disc. */
function joystick() {
  const knob = h('div', { class: 'knob' });
  const pad = h('div', { class: 'joystick', role: 'application', 'aria-label': 'Joystick: drag to drive', dataset: { testid: 'joystick' } }, knob);
  let at = { x: 0, y: 0 };
  let pointer = null;
  const place = () => {
    knob.style.transform = `translate(${at.x * 75}%, ${-at.y * 75}%)`;
  };
  const move = (e) => {
    const r = pad.getBoundingClientRect();
    let x = ((e.clientX - r.left) / r.width) * 2 - 1;
    let y = -(((e.clientY - r.top) / r.height) * 2 - 1);
    const n = Math.hypot(x, y);
    if (n > 1) [x, y] = [x / n, y / n];
    at = { x, y };
    place();
  };
  const rest = () => {
    pointer = null;
    at = { x: 0, y: 0 };
    place();
  };
  pad.addEventListener('pointerdown', (e) => {
    pointer = e.pointerId;
    pad.setPointerCapture(e.pointerId);
    move(e);
    e.preventDefault();
  });
  pad.addEventListener('pointermove', (e) => e.pointerId === pointer && move(e));
  for (const ev of ['pointerup', 'pointercancel', 'lostpointercapture']) pad.addEventListener(ev, (e) => e.pointerId === pointer && rest());
  return { el: pad, value: () => at, active: () => pointer != null, rest };
}

export function render(el, r) {
  const id = Number(r.arg);
  const robot = () => store.robots.get(id);
  const title = h('h1', {}, `Drive ${robot()?.name || `robot ${id}`}`);
  const lease = h('p', { class: 'lease', role: 'status', dataset: { testid: 'lease' } }, 'Taking the lease…');
  const msg = h('div');
  const stick = joystick();
  const readout = h('dl', { class: 'drive-readout', dataset: { testid: 'drive-readout' } });
  const held = new Set();
  let caps = null; // {max_v, max_omega} once the lease is ours
  let lastActive = 0;
  let sent = { v: 0, omega: 0 };

  const breakButton = h('button', { type: 'button', hidden: true, onclick: () => take(true) }, 'Break the lease and drive');
  const stop = () => {
    held.clear();
    stick.rest();
    lastActive = Date.now();
    tick(true);
  };
  el.append(
    title,
    lease,
    msg,
    h(
      'div',
      { class: 'drive' },
      h(
        'section',
        { class: 'card' },
        stick.el,
        h('p', { class: 'hint' }, 'Drag the knob, or use the arrow keys or W A S D; space stops. A game controller drives with its left stick.'),
      ),
      h(
        'section',
        { class: 'card' },
        readout,
        h(
          'div',
          { class: 'actions' },
          h('button', { type: 'button', class: 'primary', dataset: { testid: 'drive-stop' }, onclick: stop }, 'Stop'),
          h('button', { type: 'button', dataset: { testid: 'drive-release' }, onclick: () => (location.hash = '#/fleet') }, 'Release'),
          breakButton,
        ),
      ),
    ),
  );

  /** The input's twist as fractions of the caps: (forward, left). */
  const input = () => {
    if (stick.active()) return stick.value();
    if (held.size) return { x: (held.has('right') ? 1 : 0) - (held.has('left') ? 1 : 0), y: (held.has('up') ? 1 : 0) - (held.has('down') ? 1 : 0) };
    for (const g of navigator.getGamepads ? navigator.getGamepads() : []) {
      if (!g || !g.connected) continue;
      const [x, y] = [g.axes[0] || 0, -(g.axes[1] || 0)];
      if (Math.hypot(x, y) > DEADZONE) return { x, y };
    }
    return { x: 0, y: 0 };
  };

  /** Sends the twist: while an input is held, then zeros for TAIL_MS. */
  function tick(now = false) {
    if (!caps) return;
    const i = input();
    const moving = i.x !== 0 || i.y !== 0;
    if (moving) lastActive = Date.now();
    if (!moving && !now && Date.now() - lastActive > TAIL_MS) return;
    sent = { v: i.y * caps.max_v, omega: -i.x * caps.max_omega };
    send({ type: 'teleop', robot_id: id, v: sent.v, omega: sent.omega });
    show();
  }

  function show() {
    const rb = robot();
    const s = rb?.status || {};
    const cmd = s.command || [0, 0];
    const block = s.drive?.blocked;
    const rows = [
      ['Sent', `${fmt(sent.v, 2)} m/s, ${fmt(sent.omega, 2)} rad/s`],
      ['At the motors', `${fmt(cmd[0], 2)} m/s, ${fmt(cmd[1], 2)} rad/s`],
      ['Pose x, y [m], θ [°]', `${fmt(s.x, 2)}, ${fmt(s.y, 2)}, ${deg(s.theta)}`],
      [
        'State',
        rb?.estop ? 'E-stop latched: the robot ignores every command until released' : block ? BLOCKS[block] || block : s.drive?.alive ? 'driving' : 'at rest',
      ],
    ];
    readout.replaceChildren(...rows.flatMap(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]));
  }

  /** Takes the lease, or renews it (`renewing`: a failure that is not
   * someone else's lease leaves the drive as it is). */
  async function take(breaking = false, renewing = false) {
    try {
      if (breaking) await api('DELETE', `/robots/${id}/teleop`);
      const l = await post(`/robots/${id}/teleop`);
      caps = { max_v: l.max_v, max_omega: l.max_omega };
      lease.textContent = `You drive ${robot()?.name || id}: at most ${fmt(l.max_v, 2)} m/s and ${fmt(l.max_omega, 2)} rad/s.`;
      lease.className = 'lease ok';
      breakButton.hidden = true;
      msg.replaceChildren();
    } catch (e) {
      if (renewing && !/driven by/.test(e.message)) return;
      caps = null;
      lease.textContent = e.message;
      lease.className = 'lease bad';
      breakButton.hidden = !(can('admin') && /driven by/.test(e.message));
    }
  }

  const keydown = (e) => {
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLTextAreaElement) return;
    if (e.code === 'Space') {
      e.preventDefault();
      stop();
      return;
    }
    const k = KEYS[e.code];
    if (!k) return;
    e.preventDefault();
    if (held.has(k)) return;
    held.add(k);
    tick(true);
  };
  const keyup = (e) => {
    const k = KEYS[e.code];
    if (k && held.delete(k)) tick(true);
  };
  // A tab that loses focus stops: its key-ups would never come.
  const blur = () => {
    if (held.size) stop();
  };
  window.addEventListener('keydown', keydown);
  window.addEventListener('keyup', keyup);
  window.addEventListener('blur', blur);
  const loop = setInterval(() => tick(), PERIOD_MS);
  const renew = setInterval(() => caps && take(false, true), RENEW_MS);
  const unsub = subscribe((ev) => {
    if (ev.type === 'refused' && (ev.robot_id === id || ev.robot_id == null)) {
      msg.replaceChildren(errorBox(ev));
      // The lease is gone (someone else drives, or it lapsed); other
      // refusals (a database busy for a moment) leave it as it is.
      if (/driven by|lease first/.test(ev.message)) {
        caps = null;
        lease.textContent = `${ev.message}.`;
        lease.className = 'lease bad';
      }
    }
    if (ev.type === 'teleop' && ev.robot_id === id && ev.driver !== session?.name && caps) {
      caps = null;
      lease.textContent = ev.driver ? `The lease was taken by ${ev.driver}.` : 'The lease was ended (released, or broken by an admin).';
      lease.className = 'lease bad';
    }
    if (ev.robot_id === id || ev.type === 'refresh') {
      title.textContent = `Drive ${robot()?.name || `robot ${id}`}`;
      show();
    }
  });
  show();
  take();
  return () => {
    clearInterval(loop);
    clearInterval(renew);
    window.removeEventListener('keydown', keydown);
    window.removeEventListener('keyup', keyup);
    window.removeEventListener('blur', blur);
    unsub();
    if (caps) {
      send({ type: 'teleop', robot_id: id, v: 0, omega: 0 });
      api('DELETE', `/robots/${id}/teleop`).catch(() => {});
    }
  };
}
