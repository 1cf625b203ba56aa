// Fleet: every robot with its link, e-stop, current trial, last pose and
// GNSS fix quality, updated live. While the dashboard's link to the server
// is down every row reads "stale" and is dimmed: what it shows may be old.

import { can, post } from '../api.js';
import { robotColor } from '../charts.js';
import { hasEstimate, linkState, refreshRobots, store, subscribe } from '../store.js';
import { deg, errorBox, fixName, fmt, h, when } from '../dom.js';
import { releaseButton } from '../estop.js';

export function render(el) {
  const body = h('tbody');
  const table = h(
    'table',
    { class: 'grid', dataset: { testid: 'fleet' } },
    h(
      'thead',
      {},
      h(
        'tr',
        {},
        [
          ['Robot'],
          ['Link'],
          ['E-stop'],
          ['Trial'],
          ['Progress', 'hide-narrow'],
          ['Pose x, y [m], θ [°]'],
          ['GNSS fix', 'hide-narrow'],
          ['Last seen', 'hide-narrow'],
          [''],
        ].map(([c, cls]) => h('th', { class: cls }, c)),
      ),
    ),
    body,
  );
  const msg = h('div');
  el.append(
    h('h1', {}, 'Fleet'),
    msg,
    h('div', { class: 'table-scroll' }, table),
    h('p', { class: 'hint' }, 'Poses are the onboard EKF estimate in the map frame (REP-105), x east, y north, θ counter-clockwise from east.'),
  );

  const draw = () => {
    const robots = [...store.robots.values()];
    if (!robots.length) {
      body.replaceChildren(
        h(
          'tr',
          {},
          h('td', { colspan: 9 }, 'No robots registered. Start aros-server with --demo for a simulated fleet, or register one with POST /api/v1/robots.'),
        ),
      );
      return;
    }
    body.replaceChildren(
      ...robots.map((r) => {
        const s = r.status || {};
        const estimated = hasEstimate(r.status);
        const trial = s.trial_id != null ? h('a', { href: `#/live/${s.trial_id}` }, `#${s.trial_id}`) : '–';
        const link = linkState(r);
        return h(
          'tr',
          { dataset: { testid: `robot-${r.name}` }, class: link === 'stale' ? 'stale' : '' },
          h('td', {}, h('span', { class: 'swatch', style: `background:${robotColor(r.id)}` }), h('strong', {}, r.name)),
          h('td', {}, h('span', { class: `pill ${link === 'online' ? 'ok' : ''}`, dataset: { testid: `link-${r.name}` } }, link)),
          h('td', {}, r.estop ? h('span', { class: 'pill bad' }, 'LATCHED') : 'clear'),
          h('td', {}, trial),
          h('td', { class: 'hide-narrow' }, s.trial_id != null ? h('progress', { max: 1, value: s.progress || 0 }) : '–'),
          h(
            'td',
            { class: 'num', dataset: { testid: `pose-${r.name}` } },
            estimated ? `${fmt(s.x, 2)}, ${fmt(s.y, 2)}, ${deg(s.theta)}` : '– (no estimate yet)',
          ),
          h('td', { class: 'hide-narrow' }, estimated ? fixName(s.fix) : '–'),
          h('td', { class: 'hide-narrow' }, when(r.last_seen)),
          h(
            'td',
            {},
            r.estop
              ? can('operator')
                ? releaseButton(r, 'fleet')
                : ''
              : h(
                  'button',
                  {
                    class: 'estop small',
                    onclick: () =>
                      post(`/robots/${r.id}/estop`)
                        .then(refreshRobots)
                        .catch((e) => msg.replaceChildren(errorBox(e))),
                  },
                  'E-stop',
                ),
          ),
        );
      }),
    );
  };
  draw();
  refreshRobots().catch((e) => msg.replaceChildren(errorBox(e)));
  let pending = false;
  const unsub = subscribe(() => {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      draw();
    });
  });
  return unsub;
}
