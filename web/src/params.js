// The controller parameter editor: one input per number of the
// controller's defaults (GET /api/v1/controllers, the paper's Table 1 and
// our solver settings), Table 1 first and the rest folded away. Every edit
// is checked by the server's own rules (POST /controllers/{name}/validate)
// before anything is sent, and an error appears next to the field it names.

import { api } from './api.js';
import { h } from './dom.js';
import { paramLabel } from './paraminfo.js';

/** Known string choices, from the serde enums of aros_agent. */
const CHOICES = { mode: ['converged', 'real_time_iteration'], qp_form: ['condensed', 'sparse'], variant: ['improved', 'paper'] };

/** The editable leaves of a parameter object: `{path: 'weights.q[0]', value}`; nulls ("same as q") are not editable. */
export function leaves(value, path, out) {
  if (Array.isArray(value) && value.every((v) => typeof v === 'number')) {
    value.forEach((v, i) => out.push({ path: `${path}[${i}]`, value: v }));
  } else if (value && typeof value === 'object' && !Array.isArray(value)) {
    for (const [k, v] of Object.entries(value)) leaves(v, path ? `${path}.${k}` : k, out);
  } else if (value !== null) {
    out.push({ path, value });
  }
  return out;
}

/** Sets `path` (`a.b[1]`) in `obj`. */
export function assign(obj, path, v) {
  const keys = path.replace(/\[(\d+)\]/g, '.$1').split('.');
  let o = obj;
  keys.forEach((k, i) => {
    const last = i === keys.length - 1;
    const nextIsIndex = !last && /^\d+$/.test(keys[i + 1]);
    if (last) o[k] = v;
    else o = o[k] ??= nextIsIndex ? [] : {};
  });
}

/** True when server field `name` (without the `params.` prefix) is about the
 * input at `path`. */
export const about = (name, path) => path === name || path.startsWith(`${name}[`) || path.startsWith(`${name}.`);

/** Builds an editor for controller `desc` ({name, title, table1, defaults}). */
export function paramEditor(desc, { idPrefix = 'p' } = {}) {
  // `controller` is the defaults' tag (which controller), not a parameter.
  const { controller: _tag, ...defaults } = desc.defaults;
  const fields = leaves(defaults, '', []);
  const inputs = new Map(); // path -> {input, err, kind}
  const row = (f) => {
    const id = `${idPrefix}-${desc.name}-${f.path.replace(/[^a-z0-9]+/gi, '-')}`;
    const leaf = f.path
      .split('.')
      .pop()
      .replace(/\[\d+\]$/, '');
    let input;
    let kind;
    if (typeof f.value === 'boolean') {
      input = h('input', { id, type: 'checkbox', checked: f.value });
      kind = 'bool';
    } else if (typeof f.value === 'number') {
      input = h('input', { id, type: 'number', step: 'any', value: String(f.value), required: true, inputmode: 'decimal' });
      kind = 'number';
    } else if (CHOICES[leaf]) {
      input = h('select', { id }, ...CHOICES[leaf].map((c) => h('option', { value: c, selected: c === f.value }, c)));
      kind = 'string';
    } else {
      input = h('input', { id, type: 'text', value: String(f.value) });
      kind = 'string';
    }
    input.dataset.param = f.path;
    const err = h('span', { class: 'field-error', role: 'alert', dataset: { errorFor: f.path } });
    inputs.set(f.path, { input, err, kind });
    const label = paramLabel(desc.name, f.path);
    return h(
      'div',
      { class: 'field' },
      h('label', { for: id, title: f.path }, label, label !== f.path ? h('code', { class: 'param-key' }, f.path) : null),
      input,
      err,
    );
  };
  const isTable1 = (f) => f.path === 'variant' || desc.table1.some((k) => about(k, f.path));
  const main = fields.filter(isTable1);
  const rest = fields.filter((f) => !isTable1(f));
  const general = h('p', { class: 'field-error', role: 'alert' });
  const el = h(
    'fieldset',
    { class: 'params', dataset: { controller: desc.name } },
    h('legend', {}, `${desc.title}: parameters (paper's Table 1 defaults)`),
    h('div', { class: 'fields' }, main.map(row)),
    rest.length ? h('details', {}, h('summary', {}, 'Limits, solver and implementation settings'), h('div', { class: 'fields' }, rest.map(row))) : null,
    h('button', { type: 'button', class: 'small', onclick: () => reset() }, 'Reset to Table 1'),
    general,
  );

  function reset() {
    for (const f of fields) {
      const { input, kind } = inputs.get(f.path);
      if (kind === 'bool') input.checked = f.value;
      else input.value = String(f.value);
    }
    check();
  }

  function clearErrors() {
    general.textContent = '';
    for (const { input, err } of inputs.values()) {
      err.textContent = '';
      input.classList.remove('invalid');
      input.removeAttribute('aria-invalid');
    }
  }

  /** Shows `message` beside the inputs that server field `name` is about:
   * exactly that input when one has the name (`weights.q[0]`), else every
   * input under it (`weights.q` marks q[0..2]); false when none matched. */
  function showError(name, message) {
    const exact = inputs.has(name) ? [[name, inputs.get(name)]] : null;
    const hits = exact || [...inputs.entries()].filter(([p]) => about(name, p));
    hits.forEach(([, { input }]) => {
      input.classList.add('invalid');
      input.setAttribute('aria-invalid', 'true');
    });
    if (hits.length) hits[0][1].err.textContent = message;
    else general.textContent = message;
    return hits.length > 0;
  }

  /** The edited values as overrides, or null with the errors shown when a
   * number does not parse. */
  function values() {
    const out = {};
    let ok = true;
    for (const [path, { input, kind }] of inputs) {
      if (kind === 'bool') assign(out, path, input.checked);
      else if (kind === 'string') assign(out, path, input.value);
      else {
        const v = input.value.trim() === '' ? NaN : Number(input.value);
        if (!Number.isFinite(v)) {
          showError(path, `${path} must be a finite number`);
          ok = false;
        }
        assign(out, path, v);
      }
    }
    return ok ? out : null;
  }

  let seq = 0;
  /** Validates with the server; resolves to true when valid. */
  async function check() {
    const mine = ++seq;
    clearErrors();
    const v = values();
    if (!v) return false;
    try {
      await api('POST', `/controllers/${desc.name}/validate`, v);
      return true;
    } catch (e) {
      if (mine === seq) {
        const name = (e.field || '').replace(/^params\.?/, '');
        if (!name || !showError(name, e.message)) general.textContent = e.message;
      }
      return false;
    }
  }

  /** Switching the variant loads that variant's preset into every input
   * (the paper's PD, say, turns its feed-forward off). */
  async function applyVariant(variant) {
    const r = await api('POST', `/controllers/${desc.name}/validate`, { variant });
    for (const leaf of leaves(r.params, '', [])) {
      const slot = inputs.get(leaf.path);
      if (!slot) continue;
      if (slot.kind === 'bool') slot.input.checked = leaf.value;
      else slot.input.value = String(leaf.value);
    }
  }
  inputs.get('variant')?.input.addEventListener('change', (e) => {
    e.stopPropagation();
    applyVariant(e.target.value)
      .then(() => check())
      .then((ok) => el.dispatchEvent(new CustomEvent('validity', { detail: ok })))
      .catch((x) => (general.textContent = x.message));
  });

  let timer = null;
  const onEdit = () => {
    clearTimeout(timer);
    timer = setTimeout(() => check().then((ok) => el.dispatchEvent(new CustomEvent('validity', { detail: ok }))), 150);
  };
  el.addEventListener('input', onEdit);
  el.addEventListener('change', onEdit);
  return { el, values, check, showError, clearErrors, name: desc.name };
}
