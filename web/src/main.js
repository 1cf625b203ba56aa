// The AROS dashboard: sign-in, the always-visible e-stop, and a hash router
// over the pages (fleet, orchard, start trial, live trial, trials list,
// comparison, simulations). Each page renders into #view and returns a
// cleanup function that the router calls when the user leaves it.

import './style.css';
import { api, setToken, token, whenUnauthorized } from './api.js';
import { connect, disconnect, subscribe } from './store.js';
import { h, route } from './dom.js';
import { installEstop } from './estop.js';
import * as fleet from './pages/fleet.js';
import * as orchard from './pages/orchard.js';
import * as start from './pages/start.js';
import * as live from './pages/live.js';
import * as trials from './pages/trials.js';
import * as compare from './pages/compare.js';
import * as simulate from './pages/simulate.js';

const PAGES = { fleet, orchard, start, live, trials, compare, simulate };
const view = document.getElementById('view');
let cleanup = null;

function signinPage(el, message) {
  const input = h('input', { id: 'token', type: 'password', placeholder: 'aros_op_…', autocomplete: 'current-password', size: 48, required: true });
  const err = h('p', { class: 'error', role: 'alert' }, message || '');
  const form = h(
    'form',
    {
      class: 'card signin',
      onsubmit: async (e) => {
        e.preventDefault();
        const t = input.value.trim();
        try {
          await api('GET', '/robots', undefined, t);
          setToken(t);
          connect();
          location.hash = '#/fleet';
          render();
        } catch (x) {
          err.textContent = x.status === 401 || x.status === 403 ? 'That token is not an operator token.' : x.message;
        }
      },
    },
    h('h1', {}, 'Sign in'),
    h('p', {}, 'Paste the operator token that aros-server printed at its first start (or open the link it printed, which signs you in).'),
    h('label', { for: 'token' }, 'Operator token'),
    input,
    h('button', { type: 'submit', id: 'signin' }, 'Sign in'),
    err,
  );
  el.replaceChildren(form);
  input.focus();
}

function render() {
  if (cleanup) cleanup();
  cleanup = null;
  const r = route();
  document.querySelectorAll('#nav a').forEach((a) => a.classList.toggle('active', a.getAttribute('href') === `#/${r.page}`));
  if (!token() || r.page === 'signin') {
    document.body.classList.add('signed-out');
    signinPage(view);
    return;
  }
  document.body.classList.remove('signed-out');
  const page = PAGES[r.page];
  if (!page) {
    view.replaceChildren(h('p', { class: 'error' }, `No page “${r.page}”. `, h('a', { href: '#/fleet' }, 'Go to the fleet.')));
    return;
  }
  view.replaceChildren();
  cleanup = page.render(view, r) || null;
}

const linkPill = document.getElementById('link-state');
subscribe((ev) => {
  if (ev.type === 'connection') {
    linkPill.textContent = ev.connected ? 'live' : 'reconnecting…';
    linkPill.classList.toggle('ok', ev.connected);
  }
});

document.getElementById('signout').addEventListener('click', (e) => {
  e.preventDefault();
  setToken('');
  disconnect();
  location.hash = '#/signin';
});

whenUnauthorized(() => {
  setToken('');
  disconnect();
  location.hash = '#/signin';
});

// A link that carries the token (`/#token=…`, printed by aros-server at
// first start) signs in and drops the token from the address bar.
const m = location.hash.match(/^#token=([^&]+)/);
if (m) {
  setToken(decodeURIComponent(m[1]));
  history.replaceState(null, '', `${location.pathname}#/fleet`);
}
installEstop();
window.addEventListener('hashchange', render);
if (token()) connect();
render();
