// Orchard view: trees and rows, the selected path coloured by segment, and
// every robot's live pose, trail and reference point, zoomable in metres.

import { get } from '../api.js';
import { errorBox, h } from '../dom.js';
import { createMap } from '../map.js';

export function render(el, r) {
  const orchardSel = h('select', { id: 'orchard-select' });
  const pathSel = h('select', { id: 'path-select' });
  const host = h('div');
  const msg = h('div');
  el.append(
    h('h1', {}, 'Orchard'),
    h('div', { class: 'toolbar' }, h('label', {}, 'Orchard ', orchardSel), h('label', {}, 'Path ', pathSel), msg),
    host,
    h(
      'p',
      { class: 'hint' },
      'Ctrl + wheel or pinch to zoom, drag to pan, double-click or Fit to see everything. Triangles are robots along their heading, in each robot’s colour; crosses are the reference points they track.',
    ),
  );
  let map = null;
  let paths = [];
  let closed = false;

  const mount = () => {
    if (closed) return;
    map?.destroy();
    host.replaceChildren();
    const oid = Number(orchardSel.value) || null;
    const pid = Number(pathSel.value) || null;
    map = createMap(host, { orchardId: oid, pathId: pid });
    map.ready.catch((e) => msg.replaceChildren(errorBox(e)));
    history.replaceState(null, '', `#/orchard?orchard=${oid ?? ''}&path=${pid ?? ''}`);
  };
  const fillPaths = () => {
    const oid = Number(orchardSel.value);
    const mine = paths.filter((p) => p.orchard_id === oid || p.orchard_id == null);
    pathSel.replaceChildren(
      h('option', { value: '' }, '(no path)'),
      ...mine.map((p) => h('option', { value: p.id }, `${p.name} · ${p.duration_s.toFixed(0)} s, ${p.length_m.toFixed(0)} m`)),
    );
    const want = r.query.get('path');
    if (want && mine.some((p) => String(p.id) === want)) pathSel.value = want;
    else if (mine.length) pathSel.value = mine[mine.length - 1].id;
  };
  orchardSel.addEventListener('change', () => {
    fillPaths();
    mount();
  });
  pathSel.addEventListener('change', mount);

  Promise.all([get('/orchards'), get('/paths')])
    .then(([orchards, ps]) => {
      paths = ps;
      if (!orchards.length) {
        msg.replaceChildren(h('p', {}, 'No orchards yet: create one with POST /api/v1/orchards, or start aros-server with --demo.'));
      }
      orchardSel.replaceChildren(...orchards.map((o) => h('option', { value: o.id }, o.name)));
      const want = r.query.get('orchard');
      if (want && orchards.some((o) => String(o.id) === want)) orchardSel.value = want;
      fillPaths();
      mount();
    })
    .catch((e) => msg.replaceChildren(errorBox(e)));
  return () => {
    closed = true;
    map?.destroy();
  };
}
