// The AROS dashboard: sign-in with a name and password, the always-visible
// e-stop and latch banner, and a hash router over the pages (fleet,
// orchard, start trial, live trial and replay, trials list, comparison,
// simulations, audit log, operator accounts, teleoperation). Each page renders into #view
// and returns a cleanup function that the router calls when the user leaves
// it. Links and pages are shown by role: a viewer sees no start or release.

import './style.css';
import { can, forgetSession, loadSession, session, signIn, signOut, whenUnauthorized } from './api.js';
import { connect, disconnect, store, subscribe } from './store.js';
import { h, route } from './dom.js';
import { installEstop } from './estop.js';
import { allowRoles, showActive } from './nav.js';
import * as fleet from './pages/fleet.js';
import * as orchard from './pages/orchard.js';
import * as start from './pages/start.js';
import * as live from './pages/live.js';
import * as trials from './pages/trials.js';
import * as compare from './pages/compare.js';
import * as simulate from './pages/simulate.js';
import * as audit from './pages/audit.js';
import * as operators from './pages/operators.js';
import * as drive from './pages/drive.js';

const PAGES = { fleet, orchard, start, live, trials, compare, simulate, audit, operators, drive };
const view = document.getElementById('view');
let cleanup = null;

function signinPage(el, message) {
  const name = h('input', { id: 'name', name: 'username', autocomplete: 'username', required: true, size: 32 });
  const password = h('input', { id: 'password', name: 'password', type: 'password', autocomplete: 'current-password', required: true, size: 32 });
  const err = h('p', { class: 'error', role: 'alert', dataset: { testid: 'signin-error' } }, message || '');
  const form = h(
    'form',
    {
      class: 'card signin',
      onsubmit: async (e) => {
        e.preventDefault();
        err.textContent = '';
        try {
          await signIn(name.value.trim(), password.value);
          connect();
          if (route().page === 'signin') location.hash = '#/fleet';
          render();
        } catch (x) {
          err.textContent = x.status === 401 ? 'Wrong name or password.' : x.message;
        }
      },
    },
    h('h1', {}, 'Sign in'),
    h('p', {}, 'Sign in with your operator account. The first admin password is printed by aros-server at its first start (or set with AROS_ADMIN_PASSWORD).'),
    h('label', { for: 'name' }, 'Name'),
    name,
    h('label', { for: 'password' }, 'Password'),
    password,
    h('button', { type: 'submit', id: 'signin', class: 'primary' }, 'Sign in'),
    err,
    h('p', { class: 'hint' }, 'Scripts use API tokens (Authorization: Bearer) instead; see the README.'),
  );
  el.replaceChildren(form);
  name.focus();
}

const who = document.getElementById('who');
function showSession() {
  document.body.classList.remove('loading');
  document.body.classList.toggle('signed-out', !session);
  who.textContent = session ? `${session.name} (${session.role})` : '';
  allowRoles(can);
}

function render() {
  if (cleanup) cleanup();
  cleanup = null;
  const r = route();
  showSession();
  showActive(r.page);
  if (!session || r.page === 'signin') {
    signinPage(view);
    return;
  }
  const page = PAGES[r.page];
  if (!page) {
    view.replaceChildren(h('p', { class: 'error' }, `No page “${r.page}”. `, h('a', { href: '#/fleet' }, 'Go to the fleet.')));
    return;
  }
  view.replaceChildren();
  cleanup = page.render(view, r) || null;
}

const linkPill = document.getElementById('link-state');
const staleBanner = document.getElementById('stale');
function showLink() {
  linkPill.textContent = store.connected ? 'live' : 'reconnecting…';
  linkPill.classList.toggle('ok', store.connected);
  const stale = !!session && !store.connected && store.staleSince != null;
  staleBanner.hidden = !stale;
  if (stale) {
    staleBanner.textContent = `No link to the AROS server since ${new Date(store.staleSince).toLocaleTimeString()}: what this page shows is stale. Reconnecting…`;
  }
}
subscribe((ev) => {
  if (ev.type === 'connection') showLink();
});

document.getElementById('signout').addEventListener('click', async (e) => {
  e.preventDefault();
  disconnect();
  await signOut().catch(() => {});
  location.hash = '#/signin';
  render();
});

whenUnauthorized(() => {
  if (!session) return;
  forgetSession();
  disconnect();
  location.hash = '#/signin';
  render();
});

installEstop();
window.addEventListener('hashchange', render);
loadSession()
  .catch(() => null)
  .then(() => {
    if (session) connect();
    render();
  });
