// Browser tests of the dashboard at 1440 px, as a lab works it: sign in
// with a password, start a trial and watch it stream at 25 Hz, e-stop and
// release all, replay a finished trial, run a multi-seed simulation batch
// and read its paper-grade comparison, annotate trials, read the audit log,
// add a viewer. Driven by playwright-core in Debian's chromium, against
// aros-server with the demo fleet on loopback. With AROS_SCREENSHOTS=DIR it
// also saves a screenshot of every page there (docs/screenshots is made
// this way).

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, readFileSync } from 'node:fs';
import { join } from 'node:path';
import { ADMIN_PASSWORD, contrast, launchBrowser, signIn, startServer, until, checkApiCalls, recordApiCalls } from './harness.mjs';

let srv;
let browser;
let context;
let page;
let calls;
const errors = [];
const foreign = [];
const shots = process.env.AROS_SCREENSHOTS;

async function shot(name) {
  if (!shots) return;
  mkdirSync(shots, { recursive: true });
  await page.waitForTimeout(400);
  await page.screenshot({ path: join(shots, `${name}.png`), fullPage: true });
}

/** The number of points a chart plots (its `data-points`). */
async function points(testid) {
  return Number(await page.getAttribute(`canvas[data-testid="${testid}"]`, 'data-points'));
}

/** Evaluates `fn(chart, arg)` on the chart behind a canvas. */
function onChart(testid, fn, arg) {
  return page
    .locator(`canvas[data-testid="${testid}"]`)
    .evaluate((c, [src, a]) => new Function('chart', 'arg', `return (${src})(chart, arg)`)(c.arosChart, a), [fn.toString(), arg]);
}

/** The value of the option of `select` whose text contains `text`. */
async function optionValue(select, text) {
  await page.locator(`${select} option`, { hasText: text }).first().waitFor({ state: 'attached' });
  return page.locator(`${select} option`, { hasText: text }).first().getAttribute('value');
}

/** Ctrl + wheel over the middle of a canvas (zoom in). */
async function ctrlWheel(testid, dy = -400) {
  await page.locator(`canvas[data-testid="${testid}"]`).scrollIntoViewIfNeeded();
  const box = await page.locator(`canvas[data-testid="${testid}"]`).boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.keyboard.down('Control');
  for (let i = 0; i < 5; i++) {
    await page.mouse.wheel(0, dy);
    await page.waitForTimeout(50);
  }
  await page.keyboard.up('Control');
}

before(async () => {
  srv = await startServer({ robots: 2, timeScale: 25 });
  browser = await launchBrowser();
  context = await browser.newContext({ viewport: { width: 1440, height: 900 }, acceptDownloads: true });
  page = await context.newPage();
  calls = recordApiCalls(page);
  page.on('pageerror', (e) => errors.push(e.message));
  page.on('request', (r) => {
    const u = new URL(r.url());
    if (!['127.0.0.1', 'localhost'].includes(u.hostname) && !['data:', 'blob:'].includes(u.protocol)) foreign.push(r.url());
  });
  page.setDefaultTimeout(30000);
});

after(async () => {
  await browser?.close();
  await srv?.stop();
});

test('signed out there is no e-stop button, only the hint; sign-in takes a password and sets an HttpOnly SameSite=Strict cookie', async () => {
  await page.goto(srv.base);
  await page.locator('#name').waitFor();
  assert.ok(!(await page.locator('[data-testid="estop"]').isVisible()), 'no e-stop while signed out');
  assert.match(await page.locator('[data-testid="no-estop"]').textContent(), /hardware e-stop/);
  // The hint is readable on the header (WCAG AA).
  const [fg, bg] = await page.evaluate(() => [
    getComputedStyle(document.querySelector('#no-estop')).color,
    getComputedStyle(document.querySelector('header')).backgroundColor,
  ]);
  assert.ok(contrast(fg, bg) >= 4.5, `the signed-out hint's contrast is ${contrast(fg, bg).toFixed(2)}:1`);
  await page.fill('#name', 'admin');
  await page.fill('#password', 'not-the-password');
  await page.click('#signin');
  await page.locator('[data-testid="signin-error"]').getByText('Wrong name or password').waitFor();
  await shot('signin');
  await page.fill('#password', ADMIN_PASSWORD);
  await page.click('#signin');
  for (const name of ['demo-1', 'demo-2']) await page.locator(`[data-testid="robot-${name}"]`).getByText('online').waitFor();
  await page.locator('#link-state.ok').waitFor();
  assert.ok(await page.locator('[data-testid="estop"]').isVisible());
  const [cookie] = (await context.cookies()).filter((c) => c.name === 'aros_session');
  assert.ok(cookie, 'a session cookie');
  assert.equal(cookie.httpOnly, true);
  assert.equal(cookie.sameSite, 'Strict');
  assert.equal(cookie.secure, false, 'plain HTTP on loopback: not Secure');
  const stored = await page.evaluate(() => JSON.stringify({ ...localStorage }) + JSON.stringify({ ...sessionStorage }) + document.cookie);
  assert.ok(!stored.includes('aros_'), `no credential readable by scripts: ${stored}`);
  assert.ok(!page.url().includes('token'), page.url());
  // Each row shows the robot's health: the simulated pack's charge and, on
  // a wide screen, the computer, spool and link figures.
  const health = page.locator('[data-testid="health-demo-1"]');
  await health.getByText(/\d+ %/).first().waitFor();
  await health.getByText(/RTT \d+ ms/).waitFor();
  const text = await health.textContent();
  for (const part of ['CPU', 'mem', 'GiB free', 'spool']) assert.ok(text.includes(part), `${part} in the health cell: ${text}`);
  await shot('fleet');
});

let trialId;

test('start a trial: labelled Table 1 defaults, an error marks only its field, the live charts fill at 25 Hz', async () => {
  await page.goto(`${srv.base}/#/start`);
  await page.selectOption('#controller', 'pd');
  const kpx = page.locator('[data-param="k_px"]');
  assert.equal(await kpx.inputValue(), '0.8', 'PD K_Px prefilled with Table 1');
  assert.match(await page.locator(`label[for="${await kpx.getAttribute('id')}"]`).textContent(), /^K_Px, proportional gain on x_e \(Eq\. 12\) \[1\/s\]/);
  await kpx.fill('-1');
  const err = page.locator('fieldset[data-controller="pd"] [data-error-for="k_px"]');
  await err.getByText('must be non-negative').waitFor();
  assert.ok(await page.locator('#start-trial').isDisabled(), 'start is disabled while a parameter is invalid');
  await kpx.fill('0.8');
  await until(async () => !(await page.locator('#start-trial').isDisabled()), 10000, 'start enabled again');
  // The paper's PD, as printed: choosing the variant loads its preset.
  const ff = page.locator('fieldset[data-controller="pd"] [data-param="feedforward"]');
  assert.ok(await ff.isChecked(), 'the improved PD has feed-forward');
  await page.selectOption('fieldset[data-controller="pd"] [data-param="variant"]', 'paper');
  await until(async () => !(await ff.isChecked()), 10000, 'the paper PD has no feed-forward');
  await until(async () => !(await page.locator('#start-trial').isDisabled()), 10000, 'the paper preset is valid');
  await page.selectOption('fieldset[data-controller="pd"] [data-param="variant"]', 'improved');
  await until(async () => ff.isChecked(), 10000, 'and back');
  // An error in Q's first entry marks that entry only.
  await page.selectOption('#controller', 'nmpc');
  const q = (i) => page.locator(`fieldset[data-controller="nmpc"] [data-param="weights.q[${i}]"]`);
  assert.equal(await q(2).inputValue(), '1.3');
  await q(0).fill('0');
  await page.locator('fieldset[data-controller="nmpc"] [data-error-for="weights.q[0]"]').getByText('positive definite').waitFor();
  assert.equal(await q(0).getAttribute('aria-invalid'), 'true');
  for (const i of [1, 2]) assert.equal(await q(i).getAttribute('aria-invalid'), null, `q[${i}] is not marked`);
  await q(0).fill('1');
  await until(async () => !(await page.locator('#start-trial').isDisabled()), 10000, 'start enabled again');
  await page.selectOption('#robot', await optionValue('#robot', 'demo-1'));
  await shot('start-trial');
  await page.click('#start-trial');
  await page.waitForURL(/#\/live\/\d+/);
  trialId = Number(/live\/(\d+)/.exec(page.url())[1]);
  await until(async () => Number.parseFloat(await page.locator('[data-testid="progress-text"]').textContent()) > 1, 30000, 'progress above 1 %');
  await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'running', 10000, 'running');
  assert.match(await page.locator('[data-testid="live-numbers"]').textContent(), /x_e .* solve/);
  for (const c of ['chart-errors', 'chart-v', 'chart-omega', 'chart-solve']) await until(async () => (await points(c)) > 4, 10000, `${c} to plot data`);
  // At 25× the status arrives every ~6 s of trial time; the samples fill the gaps.
  const before = await points('chart-errors');
  await page.waitForTimeout(3000);
  assert.ok((await points('chart-errors')) > before + 3 * 60, 'the chart grows by the stream, not only by status');
  const gap = Number(await page.getAttribute('canvas[data-testid="chart-errors"]', 'data-max-gap'));
  const where = await onChart('chart-errors', (c) => {
    const d = c.data.datasets[0].data;
    let k = 1;
    for (let i = 1; i < d.length; i++) if (d[i].x - d[i - 1].x > d[k].x - d[k - 1].x) k = i;
    return `${d.length} points, t ${d[0]?.x}…${d[d.length - 1]?.x}, gap ${d[k - 1]?.x} → ${d[k]?.x}`;
  });
  assert.ok(gap <= 0.2, `no straight-line gaps: the largest step is ${gap} s (${where})`);
  // The trail on the map is the 25 Hz trajectory, not status samples.
  const trail = await onChart('map', (c) => c.data.datasets.find((d) => d.label === 'demo-1 trail')?.data.length ?? 0);
  assert.ok(trail > 100, `the map's trail has ${trail} points`);
  if (shots) await page.waitForTimeout(3000);
  await shot('live-trial');
});

test("the robot's pose changes on the orchard map, and zooming into its middle hides nothing in view", async () => {
  await page.goto(`${srv.base}/#/orchard`);
  const pose = page.locator('[data-testid="map-pose-demo-1"]');
  await pose.getByText(`trial #${trialId}`).waitFor();
  const first = await pose.textContent();
  const second = await until(
    async () => {
      const now = await pose.textContent();
      return now !== first && now;
    },
    15000,
    'a new pose',
  );
  assert.notEqual(first, second);
  await shot('orchard');
  // The wheel alone scrolls the page; with Ctrl it zooms.
  const range = () => onChart('map', (c) => [c.scales.x.min, c.scales.x.max]);
  const [x0, x1] = await range();
  const box = await page.locator('canvas[data-testid="map"]').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.wheel(0, -400);
  await page.waitForTimeout(300);
  assert.deepEqual(await range(), [x0, x1], 'a plain wheel does not zoom');
  await ctrlWheel('map', -300);
  await page.waitForTimeout(300);
  const [z0, z1] = await range();
  assert.ok(z1 - z0 < 0.8 * (x1 - x0), `Ctrl + wheel zooms in: ${z1 - z0} of ${x1 - x0} m`);
  // Every tree and every row line inside the zoomed view is in the range
  // Chart.js draws (`_drawStart`, `_drawCount` of each dataset's controller).
  const hidden = await onChart('map', (c) => {
    const { min: x0, max: x1 } = c.scales.x;
    const { min: y0, max: y1 } = c.scales.y;
    const out = [];
    for (const label of ['trees', 'tree rows']) {
      const i = c.data.datasets.findIndex((d) => d.label === label);
      const data = c.data.datasets[i].data;
      const ctl = c.getDatasetMeta(i).controller;
      const start = ctl._drawStart ?? 0;
      const end = start + (ctl._drawCount ?? data.length);
      data.forEach((p, k) => {
        if (p.y == null) return;
        const inView = p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1;
        const q = data[k - 1];
        const crosses = k > 0 && q && q.y != null && p.y >= y0 && p.y <= y1 && Math.min(p.x, q.x) <= x1 && Math.max(p.x, q.x) >= x0;
        if ((inView && (k < start || k >= end)) || (crosses && (k - 1 < start || k >= end))) out.push(`${label}[${k}]`);
      });
    }
    return out;
  });
  assert.deepEqual(hidden, [], 'nothing in view is skipped');
  await page.locator('canvas[data-testid="map"]').dblclick();
  await page.waitForTimeout(300);
  const [r0, r1] = await range();
  assert.ok(Math.abs(r1 - r0 - (x1 - x0)) < 1e-6, 'a double-click restores the whole orchard');
});

test('e-stop latches every robot in a banner announced as an alert, zeroes the commanded speed, refuses trials, and releases all on a confirmed press', async () => {
  await page.goto(`${srv.base}/#/live/${trialId}`);
  await until(async () => /v 0\.[1-9]/.test(await page.locator('[data-testid="live-numbers"]').textContent()), 20000, 'a moving robot');
  await page.click('[data-testid="estop"]');
  const banner = page.locator('[data-testid="latched"]');
  await banner.getByText('E-STOP LATCHED').waitFor();
  assert.equal(await banner.getAttribute('role'), 'alert');
  assert.match(await banner.textContent(), /demo-1.*demo-2/);
  // The live view says the commanded speed is zero, at once and after the trial ends.
  await page.locator('[data-testid="latch-note"]').getByText('commanded v 0.000 m/s').waitFor({ timeout: 10000 });
  const t = await until(
    async () => {
      const r = await srv.api('GET', `/trials/${trialId}`);
      return !['running', 'queued'].includes(r.body.status) && r.body;
    },
    20000,
    'the trial to end',
  );
  assert.equal(t.status, 'stopped');
  await page.goto(`${srv.base}/#/fleet`);
  await page.locator('[data-testid="robot-demo-1"]').getByText('LATCHED').waitFor();
  await shot('fleet-estop');
  await page.goto(`${srv.base}/#/start`);
  await page.selectOption('#robot', await optionValue('#robot', 'demo-1'));
  // The checklist names the latch, and the button says why it is disabled.
  await page.locator('[data-testid="readiness"] li[data-check="estop"][data-pass="false"]').waitFor();
  await page.locator('[data-testid="why-disabled"]').getByText('e-stop latched').waitFor();
  assert.ok(await page.locator('#start-trial').isDisabled(), 'no start while e-stopped');
  // Overriding readiness does not override the latch: the server refuses.
  await page.check('#force');
  await page.click('#start-trial');
  await page.locator('[data-error-for="robot_id"]').getByText('robot demo-1 is e-stopped').waitFor();
  // Release all, two presses; the armed button meets WCAG AA contrast.
  const all = page.locator('[data-testid="release-all"]');
  await all.click();
  await all.getByText('Confirm release of all').waitFor();
  const [fg, bg] = await all.evaluate((b) => [getComputedStyle(b).color, getComputedStyle(b).backgroundColor]);
  const ratio = contrast(fg, bg);
  assert.ok(ratio >= 4.5, `armed release button contrast ${ratio.toFixed(2)}:1`);
  await shot('release-armed');
  await all.click();
  await page.goto(`${srv.base}/#/live/${trialId}`);
  await until(async () => await page.locator('[data-testid="latch-note"]').isHidden(), 10000, 'the latch note goes with the latch');
  await until(async () => !(await banner.isVisible()), 10000, 'the banner to clear');
  const robots = (await srv.api('GET', '/robots')).body;
  assert.ok(
    robots.every((r) => !r.estop),
    'every robot released',
  );
});

test('a finished trial replays: full trajectory on the map, scrubber, play at 50×, a cursor on every chart', async () => {
  await page.goto(`${srv.base}/#/live/${trialId}`);
  await page.locator('[data-testid="replay"]').waitFor();
  const samples = (await srv.api('GET', `/trials/${trialId}`)).body.telemetry_samples;
  const drawn = Number(await page.getAttribute('canvas[data-testid="map"]', 'data-replay-points'));
  assert.equal(drawn, samples, 'every stored 25 Hz sample is on the map');
  const scrub = page.locator('[data-testid="scrubber"]');
  const max = Number(await scrub.getAttribute('max'));
  await scrub.fill(String(max / 2));
  const poseT = async () => Number(/t = ([\d.]+) s/.exec(await page.locator('[data-testid="replay-pose"]').textContent())[1]);
  assert.ok(Math.abs((await poseT()) - max / 2) < 0.1, 'the robot is where the scrubber says');
  for (const c of ['chart-errors', 'chart-v', 'chart-omega', 'chart-solve']) {
    const cursor = await onChart(c, (ch) => ch.$cursor);
    assert.ok(Math.abs(cursor - max / 2) < 0.1, `${c} cursor at ${cursor}`);
  }
  await page.selectOption('[data-testid="speed"]', '50');
  // From the start, so that a slow machine's extra wall time cannot run the
  // replay into its end (where Play would start it over).
  await scrub.fill(await scrub.getAttribute('min'));
  const t0 = await poseT();
  await page.click('[data-testid="play"]');
  await page.waitForTimeout(1500);
  const t1 = await poseT();
  if ((await page.textContent('[data-testid="play"]')).includes('Pause')) await page.click('[data-testid="play"]');
  assert.ok(t1 - t0 > 30 || Math.abs(t1 - max) < 0.1, `50× plays about 75 s of trial in 1.5 s: ${t0} → ${t1} (end ${max})`);
  // Notes and tags on the record.
  await page.fill('#trial-notes', 'stopped by the e-stop test');
  await page.fill('#trial-tags', 'estop, browser-test');
  await page.click('#save-notes');
  await page.locator('#save-notes').getByText('Saved').waitFor();
  assert.deepEqual((await srv.api('GET', `/trials/${trialId}`)).body.tags, ['estop', 'browser-test']);
  await shot('replay');
});

test('a running trial stops from its live view', async () => {
  await page.goto(`${srv.base}/#/start?controller=clf`);
  await page.selectOption('#robot', await optionValue('#robot', 'demo-2'));
  await page.locator('fieldset[data-controller="clf"]').waitFor();
  // demo-2 is parked in the headland: the checklist fails its pose and
  // heading with their values, and the button says so.
  const pos = page.locator('[data-testid="readiness"] li[data-check="start_position"]');
  await pos.and(page.locator('[data-pass="false"]')).waitFor();
  assert.match(await pos.textContent(), /pose \d+\.\d\d m from the path's start \(limit 0\.5 m\)/);
  await page.locator('[data-testid="readiness"] li[data-check="rtk_fix"][data-pass="true"]').waitFor();
  await page.locator('[data-testid="why-disabled"]').getByText("from the path's start").waitFor();
  assert.ok(await page.locator('#start-trial').isDisabled(), 'no start off the start');
  await shot('start-readiness');
  // An operator may override it; the forced start is in the audit log.
  await page.check('#force');
  await page.click('#start-trial');
  await page.waitForURL(/#\/live\/\d+/);
  const id = Number(/live\/(\d+)/.exec(page.url())[1]);
  await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'running', 20000, 'running');
  // "Open in Foxglove": a single-use ticket, and Foxglove's app on the
  // robot's foxglove.websocket.v1 socket, the ticket the URL's only secret.
  // (The popup is not opened here: no other host is reached.)
  await page.evaluate(() => {
    window.open = () => null;
  });
  await page.click('[data-testid="open-foxglove"]');
  await until(async () => (await page.locator('[data-testid="open-foxglove"]').getAttribute('data-url')) != null, 10000, 'a Foxglove URL');
  const fox = new URL(await page.locator('[data-testid="open-foxglove"]').getAttribute('data-url'));
  assert.equal(fox.origin, 'https://app.foxglove.dev');
  assert.equal(fox.searchParams.get('ds'), 'foxglove-websocket');
  const dsUrl = fox.searchParams.get('ds.url');
  assert.match(dsUrl, /^ws:\/\/127\.0\.0\.1:\d+\/api\/v1\/foxglove\?robot_id=\d+&ticket=fgt_[0-9a-f]+$/);
  const first = await page.evaluate(
    (u) =>
      new Promise((resolve, reject) => {
        const ws = new WebSocket(u, ['foxglove.websocket.v1']);
        const got = [];
        ws.onmessage = (m) => {
          got.push(JSON.parse(m.data).op);
          if (got.length === 2) {
            ws.close();
            resolve({ protocol: ws.protocol, got });
          }
        };
        ws.onerror = () => reject(new Error('the Foxglove socket refused the ticket'));
      }),
    dsUrl,
  );
  assert.deepEqual(first, { protocol: 'foxglove.websocket.v1', got: ['serverInfo', 'advertise'] });
  await page.click('#stop-trial');
  await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'stopped', 10000, 'stopped on the page');
  assert.ok(await page.locator('#stop-trial').isDisabled());
  const t = (await srv.api('GET', `/trials/${id}`)).body;
  assert.equal(t.status, 'stopped');
  assert.equal(t.controller, 'clf');
  const audit = (await srv.api('GET', '/audit')).body;
  assert.ok(
    audit.some((a) => a.action === 'trial_force' && a.trial_id === id),
    'the forced start is audited',
  );
});

test('a two-seed simulation batch lands on a comparison with the paper beside ours, mean ± σ, linked zoom and figure export', async () => {
  await page.goto(`${srv.base}/#/simulate`);
  await page.locator('#sim-nmpc').waitFor();
  for (const c of ['smc', 'tbnmpc', 'mpsmc']) await page.uncheck(`#sim-${c}`);
  const paths = (await srv.api('GET', '/paths')).body;
  await page.selectOption('#sim-path', String(paths.find((p) => p.duration_s < 400).id));
  await page.fill('#sim-seed', '1-2');
  await shot('simulate');
  await page.click('#run-simulation');
  await page.locator('[data-testid="sim-progress"]').getByText('% of 6 runs').waitFor();
  await page.waitForURL(/#\/compare\?ids=/, { timeout: 240000 });
  const t2 = page.locator('[data-testid="table2"] tbody tr');
  await until(async () => (await t2.count()) === 9, 30000, 'six runs and three paper rows in Table 2');
  const rows = await t2.allTextContents();
  assert.match(rows[0], /^PD/, 'PD first, the baseline');
  // Improvements are over the mean of PD's two seeds, not over one of them.
  assert.match(await page.locator('[data-testid="table2"] caption').textContent(), /improvement over PD, the mean of its 2 runs \(#\d+, #\d+\)/);
  assert.ok(
    rows.some((r) => /^paper: NMPC0\.11860\.10870\.01950\.03200\.02950\.3083\+149\.0 %/.test(r)),
    rows.join('\n'),
  );
  assert.ok((await page.locator('[data-testid="table2"] td.best').count()) >= 6, 'the best value of each column is marked');
  assert.match(await page.locator('[data-testid="table2"] th').nth(6).getAttribute('title'), /sum of the five RMSE/);
  const seeds = await page.locator('[data-testid="seeds"] tbody tr').allTextContents();
  assert.equal(seeds.length, 3, seeds.join('\n'));
  const seedHead = await page.locator('[data-testid="seeds"] thead th').allTextContents();
  for (const col of ['RMSE v', 'RMSE ω', 'Improvement (RMSE sum)', 'Improvement (IAC sum)'])
    assert.ok(
      seedHead.some((h) => h.startsWith(col)),
      `mean ± σ has ${col}: ${seedHead}`,
    );
  assert.match(seeds[0], /^PD.*\+0\.0 %/, "the baseline's mean improves on itself by 0 %");
  // A column's meaning opens on a press, not only on hover.
  await page.locator('[data-testid="table2"] thead button.info').first().click();
  assert.match(await page.locator('[data-testid="table2-help"]').textContent(), /RMSE of the x position/);
  assert.ok(
    seeds.every((r) => /2 \(1, 2\).*±/.test(r)),
    seeds.join('\n'),
  );
  const details = await page.locator('[data-testid="details"] tbody tr').allTextContents();
  assert.ok(
    details.filter((r) => r.startsWith('PD')).every((r) => r.includes('n/a')),
    'PD has no solver',
  );
  assert.ok(
    details.filter((r) => r.startsWith('NMPC')).every((r) => !r.includes('n/a')),
    'the NMPC has',
  );
  for (const c of ['fig8', 'fig7-x', 'fig7-y', 'fig7-theta', 'fig9-v', 'fig9-omega']) {
    await until(async () => (await points(c)) > 500, 20000, `${c} to plot every trial`);
  }
  assert.ok(await onChart('fig8', (c) => c.data.datasets.some((d) => d.label === 'trees' && d.data.length > 50)), "Fig. 8 has the orchard's trees");
  // Colours come from the controller: one legend entry and one hue per
  // controller, its runs told apart by shade and dash.
  for (const c of ['fig8', 'fig7-x', 'fig9-v']) {
    const legend = await onChart(c, (ch) => ch.legend.legendItems.map((i) => i.text));
    for (const k of ['PD (2 runs)', 'CLF (2 runs)', 'NMPC (2 runs)']) assert.ok(legend.includes(k), `${c}'s legend: ${legend}`);
    assert.ok(legend.filter((t) => / #\d+$/.test(t)).length === 0, `${c}'s legend collapses runs by controller: ${legend}`);
  }
  const styles = await onChart('fig7-x', (ch) => ch.data.datasets.map((d) => [d.legendGroup, d.legendColor, d.borderColor, JSON.stringify(d.borderDash)]));
  const byController = new Map();
  for (const [group, color] of styles) byController.set(group, [...(byController.get(group) || []), color]);
  assert.equal(byController.size, 3);
  for (const [group, colors] of byController) assert.equal(new Set(colors).size, 1, `${group}'s runs share its colour`);
  assert.equal(new Set([...byController.values()].map((c) => c[0])).size, 3, 'each controller its own colour');
  assert.equal(new Set(styles.map((s) => s[2] + s[3])).size, 6, 'every run is drawn differently');
  // The legend does not squeeze the plot.
  const plotHeight = await onChart('fig7-x', (ch) => ch.chartArea.bottom - ch.chartArea.top);
  assert.ok(plotHeight >= 150, `Fig. 7's plot is ${plotHeight} px tall`);
  // Every canvas is named and summarised in text.
  for (const c of ['fig8', 'fig7-x', 'fig9-omega']) {
    const a11y = await page.locator(`canvas[data-testid="${c}"]`).evaluate((el) => ({
      role: el.getAttribute('role'),
      name: el.getAttribute('aria-label'),
      summary: document.getElementById(el.getAttribute('aria-describedby'))?.textContent || '',
    }));
    assert.equal(a11y.role, 'img');
    assert.match(a11y.name, /^Fig\. \d/);
    assert.match(a11y.summary, /PD \(2 runs\): -?\d/, `${c}'s summary: ${a11y.summary}`);
  }
  assert.match(await page.locator('[data-testid^="png-fig7-x"]').getAttribute('aria-label'), /PNG of Fig\. 7: x_e/);
  // Fig. 7 and 9 zoom together, and reset together.
  const xr = (c) => onChart(c, (ch) => [ch.scales.x.min, ch.scales.x.max]);
  const full = await xr('fig7-y');
  await ctrlWheel('fig7-x', -300);
  await page.waitForTimeout(300);
  const zoomed = await xr('fig7-x');
  assert.ok(zoomed[1] - zoomed[0] < 0.8 * (full[1] - full[0]), 'zoomed');
  for (const c of ['fig7-y', 'fig7-theta', 'fig9-v', 'fig9-omega']) assert.deepEqual(await xr(c), zoomed, `${c} follows`);
  await page.locator('[data-testid^="reset-fig7-x"]').click();
  await page.waitForTimeout(300);
  assert.deepEqual(await xr('fig7-y'), full, 'reset restores every panel');
  // Downloads: the server names telemetry, the page names figures.
  const ids = /ids=([\d,]+)/.exec(page.url())[1].split(',').map(Number);
  const [csv] = await Promise.all([page.waitForEvent('download'), page.locator('[data-testid="exports"] a[href*="format=csv"]').first().click()]);
  assert.match(csv.suggestedFilename(), /^trial-\d+-(pd|clf|nmpc)\.csv$/);
  assert.match(readFileSync(await csv.path(), 'utf8'), /^seq,t,x,y/);
  const [png] = await Promise.all([page.waitForEvent('download'), page.locator('[data-testid^="png-fig8"]').click()]);
  assert.equal(png.suggestedFilename(), `fig8-${ids.join('-')}.png`);
  const pngBytes = readFileSync(await png.path());
  assert.equal(pngBytes.subarray(1, 4).toString(), 'PNG');
  assert.ok(pngBytes.readUInt32BE(16) >= 2400, `the PNG is ${pngBytes.readUInt32BE(16)} px wide, print resolution`);
  const [svg] = await Promise.all([page.waitForEvent('download'), page.locator('[data-testid^="svg-fig9-v"]').click()]);
  const svgText = readFileSync(await svg.path(), 'utf8');
  assert.match(svgText, /^<svg xmlns="http:\/\/www\.w3\.org\/2000\/svg"/);
  assert.ok((svgText.match(/<polyline/g) || []).length >= 7, 'every series is a polyline');
  // The legend lies below the plot's frame, not over it.
  const frame = /<rect x="[\d.]+" y="([\d.]+)" width="[\d.]+" height="([\d.]+)" fill="none"/.exec(svgText);
  const plotBottom = Number(frame[1]) + Number(frame[2]);
  const legendYs = [...svgText.matchAll(/<line x1="[\d.]+" y1="([\d.]+)" x2="[\d.]+" y2="[\d.]+" stroke="[^"]+" stroke-width="3"/g)].map((m) => Number(m[1]));
  assert.ok(legendYs.length >= 4, 'the SVG has its legend');
  assert.ok(Math.min(...legendYs) > plotBottom, `legend at y ≥ ${Math.min(...legendYs)}, plot ends at ${plotBottom}`);
  const links = await page.locator('[data-testid="exports"] a').evaluateAll((as) => as.map((a) => a.getAttribute('href')));
  assert.ok(!links.some((h) => h.includes('token')), 'no token in a link');
  const unauthorized = await fetch(`${srv.base}${links.find((h) => h.includes('format=csv'))}`);
  assert.equal(unauthorized.status, 401, 'the link alone, without the session, is not enough');
  await shot('compare');
  // Changing the baseline recomputes the improvements.
  const clf = await page.locator('#baseline option', { hasText: 'CLF' }).first().getAttribute('value');
  await page.selectOption('#baseline', clf);
  await until(
    async () => /improvement over CLF, the mean of its 2 runs/.test(await page.locator('[data-testid="table2"] caption').textContent()),
    10000,
    'CLF as the baseline',
  );
  assert.match(
    (await page.locator('[data-testid="seeds"] tbody tr').allTextContents()).find((r) => r.startsWith('CLF')),
    /\+0\.0 %/,
  );
});

test('the trials list groups the batch, shows the field and tags, and marks partial metrics', async () => {
  await page.goto(`${srv.base}/#/trials`);
  const batch = page.locator('[data-testid^="batch-"]').first();
  await batch.getByText('6 runs').waitFor();
  assert.match(await batch.textContent(), /2 seeds/);
  const row = page.locator(`[data-testid="trial-${trialId}"]`);
  assert.match(await row.textContent(), /estop.*browser-test/);
  const rmse = await page.locator(`[data-testid="rmse-${trialId}"]`).textContent();
  assert.ok(rmse === '–' || /partial/.test(rmse), `a stopped trial's RMSE is not shown as complete: ${rmse}`);
  assert.match(await page.locator(`[data-testid="field-${trialId}"]`).textContent(), /^1 \/ soft \/ dynamic$/);
  await page.fill('#filter-tag', 'browser-test');
  await page.locator('#filter-tag').dispatchEvent('change');
  const rows = page.locator('[data-testid="trials"] tbody tr');
  await until(async () => (await rows.count()) === 1, 10000, 'only the tagged trial');
  await page.fill('#filter-tag', '');
  await page.locator('#filter-tag').dispatchEvent('change');
  await page.selectOption('#filter-status', 'completed');
  await until(async () => (await rows.allTextContents()).every((r) => /completed|Simulation batch/.test(r)), 10000, 'only completed trials');
  await shot('trials');
});

test('the audit log names who started, e-stopped and released; an admin adds a viewer, who sees no start and cannot release', async () => {
  await page.goto(`${srv.base}/#/audit`);
  const log = page.locator('[data-testid="audit"] tbody');
  await log.getByText('estop fleet').first().waitFor();
  const text = await log.textContent();
  for (const a of ['trial start', 'estop fleet', 'release fleet', 'simulation start', 'trial annotate']) assert.ok(text.includes(a), `${a} in the log`);
  assert.ok(text.includes('admin'), 'by the admin');
  await shot('audit');
  await page.goto(`${srv.base}/#/operators`);
  await page.fill('#op-name', 'vera');
  await page.selectOption('#op-role', 'viewer');
  await page.fill('#op-password', 'short');
  await page.click('#add-operator');
  await page.locator('[data-error-for="password"]').getByText('8–256').waitFor();
  await page.fill('#op-password', 'vera-viewer-pw');
  await page.click('#add-operator');
  await page.locator('[data-testid="operator-vera"]').waitFor();
  await shot('operators');
  // The viewer, in a browser of her own.
  const other = await browser.newContext({ viewport: { width: 1440, height: 900 } });
  const vp = await other.newPage();
  await signIn(vp, srv.base, 'vera', 'vera-viewer-pw');
  await vp.locator('[data-testid="robot-demo-1"]').waitFor();
  assert.ok(!(await vp.locator('#nav a[href="#/start"]').isVisible()), 'a viewer is offered no start');
  assert.ok(await vp.locator('[data-testid="estop"]').isVisible(), 'a viewer may stop the fleet');
  await vp.click('[data-testid="estop"]');
  await vp.locator('[data-testid="latched"]').getByText('An operator must release them').waitFor();
  assert.equal(await vp.locator('[data-testid="latched"] button').count(), 0, 'no release button for a viewer');
  // Typing the address of a form she cannot use shows it read-only, with why.
  for (const [route, button] of [
    ['start', '#start-trial'],
    ['simulate', '#run-simulation'],
  ]) {
    await vp.goto(`${srv.base}/#/${route}`);
    await vp.locator('[data-testid="read-only"]').getByText('viewer').waitFor();
    assert.ok(await vp.locator(button).isDisabled(), `${button} is disabled for a viewer`);
  }
  await other.close();
  const r = await srv.api('POST', '/release');
  assert.equal(r.status, 200);
  await page.goto(`${srv.base}/#/audit`);
  await until(async () => /vera.*viewer.*estop fleet/.test(await log.textContent()), 10000, "the viewer's e-stop, by name");
});

test('drive to start: the approach plays on the map, and the checklist passes at the start', async () => {
  // An approach that ends outside the tolerances (the simulated receiver
  // can drop to float on the way) is offered again from where it ended.
  const demo2 = (await srv.api('GET', '/robots')).body.find((r) => r.name === 'demo-2').id;
  const list = () => page.locator(`[data-testid="readiness"][data-robot="${demo2}"]`);
  const atStart = async () =>
    (await list().locator('li[data-check="start_position"][data-pass="true"]').count()) > 0 &&
    (await list().locator('li[data-check="start_heading"][data-pass="true"]').count()) > 0;
  let approaches = 0;
  for (let attempt = 0; attempt < 3; attempt++) {
    await page.goto(`${srv.base}/#/start`);
    await page.selectOption('#robot', await optionValue('#robot', 'demo-2'));
    const drive = page.locator('[data-testid="go-to-start"]');
    await list().waitFor();
    await until(async () => (await atStart()) || (await drive.isVisible()), 30000, 'the checklist, and Drive to start when off the start');
    if (await atStart()) break;
    await drive.click();
    await page.waitForURL(/#\/live\/\d+/);
    const id = Number(/live\/(\d+)/.exec(page.url())[1]);
    approaches++;
    assert.equal((await srv.api('GET', `/trials/${id}`)).body.kind, 'approach');
    await page.getByText('approach of demo-2').waitFor();
    if (approaches === 1) {
      await until(async () => Number.parseFloat(await page.locator('[data-testid="progress-text"]').textContent()) > 20, 30000, 'the approach under way');
      await shot('approach');
    }
    await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'completed', 60000, 'the approach completed');
  }
  assert.ok(approaches >= 1, 'demo-2 was driven');
  await page.goto(`${srv.base}/#/start`);
  await page.selectOption('#robot', await optionValue('#robot', 'demo-2'));
  await until(atStart, 30000, 'the position and heading checks pass at the start');
  await shot('start-ready');
});

test("a fleet row's E-stop takes a held press and a keyboard Enter every time while trials run; a robot latched again needs both release presses again", async () => {
  const robots = (await srv.api('GET', '/robots')).body;
  const byName = Object.fromEntries(robots.map((r) => [r.name, r]));
  const paths = (await srv.api('GET', '/paths')).body;
  // Trials on both robots, so that statuses stream while the buttons are
  // used; wherever earlier tests left them (forced).
  for (const name of ['demo-1', 'demo-2']) {
    await until(
      async () => (await srv.api('POST', '/trials', { robot_id: byName[name].id, path_id: paths[0].id, controller: 'pd', force: true })).status === 201,
      20000,
      `a trial on ${name}`,
    );
  }
  await page.goto(`${srv.base}/#/fleet`);
  const latched = async (name) => (await srv.api('GET', `/robots/${byName[name].id}`)).body.estop;
  const button = page.locator('[data-testid="robot-demo-2"] button.estop');
  for (let i = 0; i < 10; i++) {
    await button.waitFor();
    const box = await button.boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.waitForTimeout(150);
    await page.mouse.up();
    await until(() => latched('demo-2'), 5000, `press ${i + 1} of 10 latches demo-2`);
    assert.equal((await srv.api('POST', `/robots/${byName['demo-2'].id}/release`)).status, 200);
    await page.locator('[data-testid="robot-demo-2"]').getByText('clear').waitFor();
  }
  // Keyboard: focus stays on the row's button through a second of live updates.
  await button.focus();
  await page.waitForTimeout(1000);
  assert.equal(await page.evaluate(() => document.activeElement?.getAttribute('aria-label')), 'E-stop demo-2', 'focus stays on the button');
  await page.keyboard.press('Enter');
  await until(() => latched('demo-2'), 5000, 'Enter latches demo-2');
  // Arm demo-2's release; someone else releases all and latches the fleet again.
  const release = page.locator('[data-testid="latched"] [data-testid="release-demo-2"]');
  await release.click();
  await release.getByText('Confirm release of demo-2').waitFor();
  assert.equal((await srv.api('POST', '/release')).status, 200);
  await until(async () => !(await latched('demo-2')), 5000, 'released elsewhere');
  await page.waitForTimeout(300);
  assert.equal((await srv.api('POST', '/estop')).status, 200);
  await page.locator('[data-testid="latched"]').getByText('E-STOP LATCHED').waitFor();
  await release.waitFor();
  assert.equal((await release.textContent()).trim(), 'Release demo-2', 'a new latch starts disarmed');
  await release.click();
  await page.waitForTimeout(500);
  assert.ok(await latched('demo-2'), 'one press does not release a robot latched again');
  await release.click();
  await until(async () => !(await latched('demo-2')), 5000, 'the second press releases it');
  assert.equal((await srv.api('POST', '/release')).status, 200);
});

test('the bundle is compressed and its hashed assets are cached as immutable', async () => {
  const html = await (await fetch(`${srv.base}/`)).text();
  const asset = /src="(\/assets\/[^"]+\.js)"/.exec(html)[1];
  const res = await fetch(`${srv.base}${asset}`, { headers: { 'Accept-Encoding': 'br, gzip' } });
  assert.ok(['br', 'gzip'].includes(res.headers.get('content-encoding')), `content-encoding ${res.headers.get('content-encoding')}`);
  assert.equal(res.headers.get('cache-control'), 'public, max-age=31536000, immutable');
  const page0 = await fetch(`${srv.base}/`);
  assert.equal(page0.headers.get('cache-control'), 'no-cache');
});

test('the page raised no script errors and loaded nothing from another host', () => {
  assert.deepEqual(errors, []);
  assert.deepEqual(foreign, [], 'everything is bundled: no CDN');
});

test('every REST call this page made is an operation of the OpenAPI document, with the documented status and bodies', async () => {
  const problems = await checkApiCalls(srv.base, calls);
  assert.ok(calls.length > 20, `only ${calls.length} calls were recorded`);
  assert.ok(calls.live.length > 20, `only ${calls.live.length} live events were recorded`);
  assert.deepEqual(problems, [], problems.join('\n'));
});
