// The parameter editor's path helpers, without a browser: flattening a
// controller's defaults into editable leaves and assigning them back gives
// the same object (so the form sends what it shows), and a server field
// name marks exactly the inputs it is about.

import { test } from 'node:test';
import assert from 'node:assert/strict';
import { about, assign, leaves } from '../src/params.js';

const NMPC = {
  horizon: 10,
  dt: 0.2,
  weights: { q: [1, 1, 1.3], r: [0.5, 0.5], p: null },
  limits: { v_max: 1, w_max: 1 },
  solver: { mode: 'converged', polish: true, qp: { tol_gap: 1e-7 } },
};

const withoutNulls = (v) => JSON.parse(JSON.stringify(v, (_, x) => (x === null ? undefined : x)));

function rebuild(obj) {
  const out = {};
  for (const { path, value } of leaves(obj, '', [])) assign(out, path, value);
  return out;
}

test('leaves name every editable number with the server’s paths', () => {
  const paths = leaves(NMPC, '', []).map((l) => l.path);
  assert.deepEqual(paths.slice(0, 7), ['horizon', 'dt', 'weights.q[0]', 'weights.q[1]', 'weights.q[2]', 'weights.r[0]', 'weights.r[1]']);
  assert.ok(!paths.includes('weights.p'), 'null (P = Q) is not an input');
  assert.ok(paths.includes('solver.qp.tol_gap'));
});

test('assigning the leaves back rebuilds the defaults (random objects too)', () => {
  assert.deepEqual(rebuild(NMPC), withoutNulls(NMPC));
  let seed = 7;
  const rnd = () => (seed = (seed * 1103515245 + 12345) % 2 ** 31) / 2 ** 31;
  const gen = (depth) => {
    const o = {};
    const n = 1 + Math.floor(rnd() * 4);
    for (let i = 0; i < n; i++) {
      const k = `k${i}`;
      const r = rnd();
      if (depth < 3 && r < 0.3) o[k] = gen(depth + 1);
      else if (r < 0.5) o[k] = Array.from({ length: 1 + Math.floor(rnd() * 3) }, () => Math.round(rnd() * 100) / 10);
      else if (r < 0.6) o[k] = rnd() < 0.5;
      else if (r < 0.7) o[k] = 'mode';
      else o[k] = Math.round(rnd() * 1000) / 100;
    }
    return o;
  };
  for (let i = 0; i < 200; i++) {
    const o = gen(0);
    assert.deepEqual(rebuild(o), o);
  }
});

test('a server field marks the inputs it is about, and no others', () => {
  assert.ok(about('weights.q', 'weights.q[2]'));
  assert.ok(about('solver', 'solver.qp.tol_gap'));
  assert.ok(about('k_px', 'k_px'));
  assert.ok(!about('weights.q', 'weights.r[0]'));
  assert.ok(!about('q', 'qp_form'), 'a prefix of a name is not the name');
  assert.ok(!about('k_p', 'k_px'));
});
