// Browser tests of the dashboard, as a user works it: sign in, start a
// trial and watch the robot move on the map, e-stop and release, run a
// comparison from the simulator and read its tables and charts. Driven by
// playwright-core in Debian's chromium, against aros-server with the demo
// fleet on loopback. With AROS_SCREENSHOTS=DIR it also saves a screenshot
// of every page there (docs/screenshots is made this way).

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, readFileSync } from 'node:fs';
import { join } from 'node:path';
import { launchBrowser, startServer, TOKEN, until } from './harness.mjs';

let srv;
let browser;
let page;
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

/** The value of the option of `select` whose text contains `text`. */
async function optionValue(select, text) {
  await page.locator(`${select} option`, { hasText: text }).first().waitFor({ state: 'attached' });
  return page.locator(`${select} option`, { hasText: text }).first().getAttribute('value');
}

before(async () => {
  srv = await startServer({ robots: 2, timeScale: 25 });
  browser = await launchBrowser();
  page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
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

test('sign-in refuses a wrong token, accepts the operator token and shows the demo fleet', async () => {
  await page.goto(srv.base);
  await page.fill('#token', 'not-a-token');
  await page.click('#signin');
  await page.getByText('not an operator token').waitFor();
  await shot('signin');
  await page.fill('#token', TOKEN);
  await page.click('#signin');
  for (const name of ['demo-1', 'demo-2']) {
    await page.locator(`[data-testid="robot-${name}"]`).getByText('online').waitFor();
  }
  await page.locator('#link-state.ok').waitFor();
  await shot('fleet');
});

test('a link with the token signs in and leaves no token in the address bar', async () => {
  const other = await browser.newPage();
  await other.goto(`${srv.base}/#token=${TOKEN}`);
  await other.locator('[data-testid="robot-demo-1"]').waitFor();
  assert.ok(!other.url().includes(TOKEN), other.url());
  await other.close();
});

let trialId;

test('start a trial: Table 1 defaults, a bad gain is caught beside its field, the live view streams', async () => {
  await page.goto(`${srv.base}/#/start`);
  await page.selectOption('#controller', 'pd');
  const kpx = page.locator('[data-param="k_px"]');
  assert.equal(await kpx.inputValue(), '0.8', 'PD K_Px prefilled with Table 1');
  assert.equal(await page.locator('[data-param="k_ptheta"]').inputValue(), '0.6');
  await kpx.fill('-1');
  const err = page.locator('fieldset[data-controller="pd"] [data-error-for="k_px"]');
  await err.getByText('must be non-negative').waitFor();
  assert.ok(await page.locator('#start-trial').isDisabled(), 'start is disabled while a parameter is invalid');
  await kpx.fill('0.8');
  await until(async () => !(await page.locator('#start-trial').isDisabled()), 10000, 'start enabled again');
  assert.equal(await err.textContent(), '');
  // The trial itself runs the NMPC, with its Table 1 weights.
  await page.selectOption('#controller', 'nmpc');
  assert.equal(await page.locator('fieldset[data-controller="nmpc"] [data-param="weights.q[2]"]').inputValue(), '1.3');
  await page.selectOption('#robot', await optionValue('#robot', 'demo-1'));
  await shot('start-trial');
  await page.click('#start-trial');
  await page.waitForURL(/#\/live\/\d+/);
  trialId = Number(/live\/(\d+)/.exec(page.url())[1]);
  await until(async () => Number.parseFloat(await page.locator('[data-testid="progress-text"]').textContent()) > 1, 30000, 'progress above 1 %');
  await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'running', 10000, 'running');
  assert.match(await page.locator('[data-testid="live-numbers"]').textContent(), /x_e .* solve/);
  for (const c of ['chart-errors', 'chart-v', 'chart-omega', 'chart-solve']) await until(async () => (await points(c)) > 4, 10000, `${c} to plot data`);
  if (shots) await page.waitForTimeout(5000); // a fuller picture for the docs
  await shot('live-trial');
});

test("the robot's pose changes on the orchard map", async () => {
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
});

test('e-stop latches every robot, ends the trial, refuses new trials, and releases on a confirmed press', async () => {
  await page.goto(`${srv.base}/#/fleet`);
  await page.click('[data-testid="estop"]');
  const banner = page.locator('[data-testid="latched"]');
  await banner.getByText('E-STOP LATCHED').waitFor();
  assert.match(await banner.textContent(), /demo-1.*demo-2/);
  await page.locator('[data-testid="robot-demo-1"]').getByText('LATCHED').waitFor();
  const t = await until(
    async () => {
      const r = await srv.api('GET', `/trials/${trialId}`);
      return r.body.status !== 'running' && r.body.status !== 'queued' && r.body;
    },
    20000,
    'the trial to end',
  );
  assert.equal(t.status, 'stopped');
  await shot('fleet-estop');

  await page.goto(`${srv.base}/#/start`);
  await page.selectOption('#robot', await optionValue('#robot', 'demo-1'));
  await page.click('#start-trial');
  await page.locator('[data-error-for="robot_id"]').getByText('e-stopped').waitFor();

  for (const name of ['demo-1', 'demo-2']) {
    const b = page.locator(`[data-testid="release-${name}"]`);
    await b.click();
    await b.getByText('Confirm release').waitFor();
    await b.click();
  }
  await until(async () => !(await banner.isVisible()), 10000, 'the banner to clear');
  const robots = (await srv.api('GET', '/robots')).body;
  assert.ok(
    robots.every((r) => !r.estop),
    'every robot released',
  );
});

test('a running trial stops from its live view', async () => {
  await page.goto(`${srv.base}/#/start?controller=clf`);
  await page.selectOption('#robot', await optionValue('#robot', 'demo-2'));
  await page.locator('fieldset[data-controller="clf"]').waitFor();
  await page.click('#start-trial');
  await page.waitForURL(/#\/live\/\d+/);
  const id = Number(/live\/(\d+)/.exec(page.url())[1]);
  await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'running', 20000, 'running');
  await page.click('#stop-trial');
  await until(async () => (await page.locator('[data-testid="trial-status"]').textContent()) === 'stopped', 10000, 'stopped on the page');
  assert.ok(await page.locator('#stop-trial').isDisabled());
  const t = (await srv.api('GET', `/trials/${id}`)).body;
  assert.equal(t.status, 'stopped');
  assert.equal(t.controller, 'clf');
});

test('simulations from the dashboard land on the comparison with tables, charts and exports', async () => {
  await page.goto(`${srv.base}/#/simulate`);
  await page.locator('#sim-nmpc').waitFor();
  for (const c of ['smc', 'tbnmpc', 'mpsmc']) await page.uncheck(`#sim-${c}`);
  await shot('simulate');
  await page.click('#run-simulation');
  await page.waitForURL(/#\/compare\?ids=/, { timeout: 240000 });
  const t2 = page.locator('[data-testid="table2"] tbody tr');
  await until(async () => (await t2.count()) === 3, 30000, 'three rows in Table 2');
  const rows = await t2.allTextContents();
  assert.match(rows[0], /^PD/, 'PD first, the baseline');
  assert.match(rows[0], /\+0\.0 %/, 'the baseline improves on itself by 0 %');
  assert.equal(await page.locator('[data-testid="table3"] tbody tr').count(), 3);
  assert.equal(await page.locator('[data-testid="tturn"] tbody tr').count(), 3);
  for (const c of ['fig8', 'fig7-x', 'fig7-y', 'fig7-theta', 'fig9-v', 'fig9-omega']) {
    await until(async () => (await points(c)) > 500, 20000, `${c} to plot every trial`);
  }
  const links = await page.locator('[data-testid="exports"] a').evaluateAll((as) => as.map((a) => a.getAttribute('href')));
  assert.ok(links.some((h) => h.includes('format=csv')) && links.some((h) => h.includes('format=mcap')), links.join(' '));
  assert.ok(!links.some((h) => h.includes('token=')), 'no token in a link');
  const unauthorized = await fetch(`${srv.base}${links.find((h) => h.includes('format=csv'))}`);
  assert.equal(unauthorized.status, 401, 'the link alone is not enough');
  // A click downloads the file with the token as a header.
  const [dl] = await Promise.all([page.waitForEvent('download'), page.locator('[data-testid="exports"] a[href*="format=csv"]').first().click()]);
  assert.match(readFileSync(await dl.path(), 'utf8'), /^seq,t,x,y/);
  await shot('compare');

  // Changing the baseline recomputes the improvements.
  const clf = await page.locator('#baseline option', { hasText: 'CLF' }).getAttribute('value');
  await page.selectOption('#baseline', clf);
  await until(async () => /^CLF.*\+0\.0 %/.test((await t2.allTextContents()).find((r) => r.startsWith('CLF'))), 10000, 'CLF as the baseline');
});

test('the trials list filters by controller and status', async () => {
  await page.goto(`${srv.base}/#/trials?controller=pd&status=completed`);
  const rows = page.locator('[data-testid="trials"] tbody tr');
  await until(async () => (await rows.count()) >= 1 && !(await rows.first().textContent()).includes('No trials'), 10000, 'completed PD trials');
  for (const r of await rows.allTextContents()) assert.match(r, /pd.*completed/);
  await page.selectOption('#filter-status', 'stopped');
  await until(async () => (await rows.allTextContents()).every((r) => /No trials|stopped/.test(r)), 10000, 'only stopped trials');
  await shot('trials');
});

test('the page raised no script errors and loaded nothing from another host', () => {
  assert.deepEqual(errors, []);
  assert.deepEqual(foreign, [], 'everything is bundled: no CDN');
});
