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

/** What the banner shows, as text: it is rebuilt only when this changes, so
 * live updates never replace a control under the user's pointer or focus,
 * and the alert is announced once per change. */
let shown = null;
/** Latched robots listed one by one, each with its Release, up to this many. */
const FEW = 2;
/** Whether the list of many latched robots is open. */
let expanded = false;

function renderLatched() {
  const latched = [...store.robots.values()].filter((r) => r.estop);
  forgetReleased(latched);
  estopBtn.classList.toggle('latched', latched.length > 0);
  const faults = Object.values(store.storage);
  const pending = store.storage.latches?.pending_latches || 0;
  const storage = faults.length
    ? `The server cannot store data (${faults[0].fault}); e-stops still reach the robots${pending ? ` and ${pending} latch(es) wait to be stored` : ''}; the robots resend their telemetry until it is stored.`
    : null;
  const operator = can('operator');
  const key = JSON.stringify([failure, storage, operator, latched.map((r) => [r.id, r.name])]);
  if (key === shown) return;
  shown = key;
  banner.hidden = latched.length === 0 && !failure && !storage;
  const parts = [];
  if (failure) parts.push(h('strong', {}, failure), ' ');
  if (storage) parts.push(h('strong', { dataset: { testid: 'storage-fault' } }, storage), ' ');
  if (latched.length) {
    const names = latched.map((r) => r.name).join(', ');
    const all = operator && latched.length > 1 ? twoStep('release-all', 'Release all', 'Confirm release of all', () => post('/release')) : null;
    const each = operator ? latched.map((r) => releaseButton(r)) : [h('span', {}, 'An operator must release them.')];
    if (latched.length <= FEW) {
      parts.push(h('strong', {}, `E-STOP LATCHED: ${names}`), ' Motors are held at zero until released. ', ...each, all);
    } else {
      // Many latched: one line, whatever the fleet's size; the robots and
      // their own releases open on request.
      const more = h(
        'details',
        { class: 'latched-robots', open: expanded, ontoggle: (e) => (expanded = e.target.open) },
        h('summary', {}, `${latched.length} latched · show robots`),
        h('span', {}, names, ' '),
        ...each,
      );
      parts.push(h('strong', {}, `E-STOP LATCHED: ${latched.length} robots`), ' Motors at zero until released. ', all, ' ', more);
    }
  }
  const focused = banner.contains(document.activeElement) ? document.activeElement : null;
  banner.replaceChildren(...parts);
  if (focused && banner.contains(focused)) focused.focus();
}

/** Buttons are kept per key, so that live redraws do not disarm a pressed
 * one; each remembers the robots it releases. */
const buttons = new Map();

/** Drops the buttons of robots that are no longer latched (and "Release
 * all" whenever the latched set changes), disarmed: a robot latched again
 * gets a new button that needs both presses again. */
function forgetReleased(latched) {
  const ids = latched.map((r) => r.id).join(',');
  for (const [key, b] of buttons) {
    const stale = b.releases === 'all' ? b.latchedSet !== ids : !latched.some((r) => r.id === b.releases);
    if (stale) {
      b.disarm();
      buttons.delete(key);
    }
  }
}

/** A two-press button: the first press arms it for 5 s, the second runs
 * `act`. `releases` is the robot id it releases, or 'all'. */
function twoStep(key, label, confirmLabel, act, releases = 'all') {
  if (buttons.has(key)) return buttons.get(key);
  const b = h('button', { class: 'release', type: 'button', dataset: { testid: key } }, label);
  b.releases = releases;
  b.latchedSet = [...store.robots.values()]
    .filter((r) => r.estop)
    .map((r) => r.id)
    .join(',');
  buttons.set(key, b);
  let armed = null;
  b.disarm = () => {
    clearTimeout(armed);
    armed = null;
    b.textContent = label;
    b.classList.remove('armed');
  };
  b.addEventListener('click', async () => {
    if (!armed) {
      b.textContent = confirmLabel;
      b.classList.add('armed');
      armed = setTimeout(b.disarm, 5000);
      return;
    }
    b.disarm();
    b.disabled = true;
    try {
      await act();
      failure = null;
      await refreshRobots();
      // Focus stays in the banner (the next Release) or goes to E-STOP.
      const next = banner.querySelector('button.release');
      (next || estopBtn).focus();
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
  return twoStep(`release-${r.name}${suffix}`, `Release ${r.name}`, `Confirm release of ${r.name}`, () => post(`/robots/${r.id}/release`), r.id);
}
