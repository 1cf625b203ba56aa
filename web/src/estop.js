// The e-stop that is always on screen: one press latches every robot
// (POST /api/v1/estop); a banner lists the latched robots until each is
// released, and release takes two presses (arm, then confirm within 5 s).

import { post } from './api.js';
import { refreshRobots, store, subscribe } from './store.js';
import { h } from './dom.js';

let estopBtn;
let banner;

export function installEstop() {
  estopBtn = document.getElementById('estop');
  banner = document.getElementById('latched');
  subscribe((ev) => {
    if (ev.type === 'estop' || ev.type === 'refresh' || ev.type === 'status') renderLatched();
  });
  estopBtn.addEventListener('click', async () => {
    estopBtn.disabled = true;
    try {
      await post('/estop');
      await refreshRobots();
    } catch (e) {
      alertBanner(`E-stop request failed: ${e.message}. Use the robot's hardware e-stop.`);
    } finally {
      estopBtn.disabled = false;
    }
  });
}

function alertBanner(text) {
  banner.hidden = false;
  banner.replaceChildren(h('strong', {}, text));
}

function renderLatched() {
  const latched = [...store.robots.values()].filter((r) => r.estop);
  banner.hidden = latched.length === 0;
  estopBtn.classList.toggle('latched', latched.length > 0);
  if (!latched.length) return;
  banner.replaceChildren(
    h('strong', {}, `E-STOP LATCHED: ${latched.map((r) => r.name).join(', ')}`),
    ' Motors are held at zero until released. ',
    ...latched.map((r) => releaseButton(r)),
  );
}

/** The two-press release button of a latched robot. Buttons are kept per
 * robot and place, so that live redraws do not disarm a pressed one. */
const releaseButtons = new Map();
export function releaseButton(r, place = 'banner') {
  const key = `${place}:${r.id}`;
  if (releaseButtons.has(key)) return releaseButtons.get(key);
  const b = h('button', { class: 'release', dataset: { testid: `release-${r.name}${place === 'banner' ? '' : `-${place}`}` } }, `Release ${r.name}`);
  releaseButtons.set(key, b);
  let armed = null;
  b.addEventListener('click', async () => {
    if (!armed) {
      b.textContent = `Confirm release of ${r.name}`;
      b.classList.add('armed');
      armed = setTimeout(() => {
        armed = null;
        b.textContent = `Release ${r.name}`;
        b.classList.remove('armed');
      }, 5000);
      return;
    }
    clearTimeout(armed);
    armed = null;
    b.disabled = true;
    try {
      await post(`/robots/${r.id}/release`);
      for (const k of [...releaseButtons.keys()]) if (k.endsWith(`:${r.id}`)) releaseButtons.delete(k);
      await refreshRobots();
    } catch (e) {
      b.disabled = false;
      alertBanner(`Release failed: ${e.message}`);
    }
  });
  return b;
}
