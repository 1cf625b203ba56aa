// Small DOM helpers: `h` builds elements, `fmt` formats numbers with units.

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v == null || v === false) continue;
    if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2), v);
    else if (k === 'class') el.className = v;
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (k in el && typeof v !== 'string') el[k] = v;
    else el.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat(Infinity)) if (c != null && c !== false) el.append(c instanceof Node ? c : String(c));
  return el;
}

export function fmt(v, digits = 3) {
  return v == null || !Number.isFinite(v) ? '–' : v.toFixed(digits);
}

export function pct(v) {
  return v == null || !Number.isFinite(v) ? '–' : `${v >= 0 ? '+' : ''}${v.toFixed(1)} %`;
}

/** A heading in degrees, wrapped to (−180, 180] for reading (headings stay
 * continuous everywhere else). */
export function deg(theta) {
  if (theta == null || !Number.isFinite(theta)) return '–';
  let d = ((theta * 180) / Math.PI) % 360;
  if (d > 180) d -= 360;
  if (d <= -180) d += 360;
  return d.toFixed(0);
}

export const FIX = { 0: 'no fix', 1: 'GPS', 2: 'DGPS', 4: 'RTK fixed', 5: 'RTK float' };
export const fixName = (q) => `${FIX[q] ?? `quality ${q}`} (${q})`;

export function when(ts) {
  return ts ? new Date(ts * 1000).toLocaleString() : '–';
}

/** Parses `#/page/arg?k=v` into {page, arg, query}. */
export function route() {
  const raw = location.hash.replace(/^#\/?/, '');
  const [path, qs] = raw.split('?');
  const [page, ...rest] = path.split('/');
  return { page: page || 'fleet', arg: rest.join('/') || null, query: new URLSearchParams(qs || '') };
}

/** Brings the feedback to a user's own action into view and gives it
 * focus (so that a screen reader reads it too): an error must not land
 * off screen, hundreds of pixels above the button that was pressed. */
export function reveal(el) {
  if (!el || !el.isConnected) return;
  if (!el.hasAttribute('tabindex')) el.setAttribute('tabindex', '-1');
  el.scrollIntoView({ block: 'center', behavior: 'instant' });
  el.focus({ preventScroll: true });
}

export function errorBox(e) {
  return h('p', { class: 'error', role: 'alert' }, e.message || String(e));
}
