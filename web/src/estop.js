// The e-stop that is always on screen while signed in: one press latches
// every robot (POST /api/v1/estop); anyone signed in may press it. A banner
// inside the sticky header (so nothing scrolls over it) lists the latched
// robots, is announced as an alert, and stays until each is released.
// Releasing needs the operator role and two presses: arm, then confirm
// within 5 s; "Release all" works the same way on every latched robot.

import { can, post } from './api.js';
import { refreshRobots, store, subscribe } from './store.js';
import { h } from './dom.js';

let estopBtn;
let banner;
let failure = null;

export function installEstop() {
  estopBtn = document.getElementById('estop');
  banner = document.getElementById('latched');
  subscribe((ev) => {
    if (['estop', 'refresh', 'status', 'connection', 'storage'].includes(ev.type)) renderLatched();
  });
  estopBtn.addEventListener('click', async () => {
    estopBtn.disabled = true;
    try {
      await post('/estop');
      failure = null;
      await refreshRobots();
    } catch (e) {
      failure = `E-stop request failed: ${e.message}. Use the robot's hardware e-stop.`;
      renderLatched();
    } finally {
      estopBtn.disabled = false;
    }
  });
}

function renderLatched() {
  const latched = [...store.robots.values()].filter((r) => r.estop);
  estopBtn.classList.toggle('latched', latched.length > 0);
  const faults = Object.values(store.storage);
  const pending = store.storage.latches?.pending_latches || 0;
  const storage = faults.length
    ? `The server cannot store data (${faults[0].fault}); e-stops still reach the robots${pending ? ` and ${pending} latch(es) wait to be stored` : ''}; the robots resend their telemetry until it is stored.`
    : null;
  banner.hidden = latched.length === 0 && !failure && !storage;
  const parts = [];
  if (failure) parts.push(h('strong', {}, failure), ' ');
  if (storage) parts.push(h('strong', { dataset: { testid: 'storage-fault' } }, storage), ' ');
  if (latched.length) {
    parts.push(
      h('strong', {}, `E-STOP LATCHED: ${latched.map((r) => r.name).join(', ')}`),
      ' Motors are held at zero until released. ',
      ...(can('operator')
        ? [
            ...latched.map((r) => releaseButton(r)),
            latched.length > 1 ? twoStep('release-all', 'Release all', 'Confirm release of all', () => post('/release')) : null,
          ]
        : [h('span', {}, 'An operator must release them.')]),
    );
  }
  banner.replaceChildren(...parts);
}

/** Buttons are kept per key, so that live redraws do not disarm a pressed one. */
const buttons = new Map();

/** A two-press button: the first press arms it for 5 s, the second runs `act`. */
function twoStep(key, label, confirmLabel, act) {
  if (buttons.has(key)) return buttons.get(key);
  const b = h('button', { class: 'release', dataset: { testid: key } }, label);
  buttons.set(key, b);
  let armed = null;
  b.addEventListener('click', async () => {
    if (!armed) {
      b.textContent = confirmLabel;
      b.classList.add('armed');
      armed = setTimeout(() => {
        armed = null;
        b.textContent = label;
        b.classList.remove('armed');
      }, 5000);
      return;
    }
    clearTimeout(armed);
    armed = null;
    b.disabled = true;
    try {
      await act();
      buttons.clear();
      failure = null;
      await refreshRobots();
    } catch (e) {
      b.disabled = false;
      failure = `Release failed: ${e.message}`;
      renderLatched();
    }
  });
  return b;
}

/** The two-press release button of a latched robot. */
export function releaseButton(r, place = 'banner') {
  const suffix = place === 'banner' ? '' : `-${place}`;
  return twoStep(`release-${r.name}${suffix}`, `Release ${r.name}`, `Confirm release of ${r.name}`, () => post(`/robots/${r.id}/release`));
}
