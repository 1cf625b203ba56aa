// Browser tests of the dashboard on a phone (390 × 844, touch), as an
// operator in the field uses it: the header stays one line, the latch
// banner stays on screen and is never covered however far the page
// scrolls, no page is wider than the screen, and when the server link
// drops every robot reads stale instead of online. Same server and browser
// as dashboard.test.mjs; screenshots with AROS_SCREENSHOTS=DIR, suffixed
// `-390`.

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';
import { launchBrowser, signIn, startServer, until, checkApiCalls, recordApiCalls } from './harness.mjs';

let srv;
let browser;
let page;
let calls;
let openapi;
const errors = [];
const shots = process.env.AROS_SCREENSHOTS;

async function shot(name) {
  if (!shots) return;
  mkdirSync(shots, { recursive: true });
  await page.waitForTimeout(400);
  await page.screenshot({ path: join(shots, `${name}-390.png`), fullPage: true });
}

/** How far the page is wider than the screen [px]; 0 when it fits. */
// Against the device's width: under mobile emulation `innerWidth` grows
// with a page that is too wide, so it cannot be the yardstick.
const PHONE_WIDTH = 390;
const overflow = () => page.evaluate((w) => document.documentElement.scrollWidth - w, PHONE_WIDTH);

before(async () => {
  srv = await startServer({ robots: 2, timeScale: 25 });
  browser = await launchBrowser();
  const context = await browser.newContext({ viewport: { width: 390, height: 844 }, isMobile: true, hasTouch: true, deviceScaleFactor: 2 });
  page = await context.newPage();
  calls = recordApiCalls(page);
  // The document is read now: a test below stops the server.
  openapi = await (await fetch(`${srv.base}/api/openapi.json`)).json();
  page.on('pageerror', (e) => errors.push(e.message));
  page.setDefaultTimeout(30000);
});

after(async () => {
  await browser?.close();
  await srv?.stop();
});

test('signed out on a phone: no e-stop button, the hardware e-stop hint, and a page that fits', async () => {
  await page.goto(srv.base);
  await page.locator('#name').waitFor();
  assert.ok(!(await page.locator('[data-testid="estop"]').isVisible()));
  assert.ok(await page.locator('[data-testid="no-estop"]').isVisible());
  assert.ok((await overflow()) <= 0, `signed-out page overflows by ${await overflow()} px`);
  await shot('signin');
});

test('signed in, the header is one line of at most 120 px with the e-stop on it, and every page fits the screen', async () => {
  await signIn(page, srv.base);
  await page.locator('[data-testid="robot-demo-1"]').getByText('online').waitFor();
  const bar = await page.locator('.bar-line').boundingBox();
  assert.ok(bar.height <= 120, `header ${bar.height} px tall`);
  const estop = await page.locator('[data-testid="estop"]').boundingBox();
  assert.ok(estop.y >= bar.y && estop.y + estop.height <= bar.y + bar.height + 1, 'the e-stop is on the header line');
  assert.ok(estop.x + estop.width <= 390, 'and on screen');
  await shot('fleet');
  for (const p of ['fleet', 'orchard', 'start', 'trials', 'simulate', 'audit']) {
    await page.goto(`${srv.base}/#/${p}`);
    await page.waitForTimeout(800);
    assert.ok((await overflow()) <= 0, `#/${p} is ${await overflow()} px wider than the phone`);
  }
});

test('on a phone the latch banner is an alert that stays on screen and uncovered as the page scrolls', async () => {
  await page.goto(`${srv.base}/#/simulate`);
  await page.locator('#sim-nmpc').waitFor();
  await page.click('[data-testid="estop"]');
  const banner = page.locator('[data-testid="latched"]');
  await banner.getByText('E-STOP LATCHED').waitFor();
  assert.equal(await banner.getAttribute('role'), 'alert');
  for (const y of [0, 600, 5000]) {
    await page.evaluate((to) => window.scrollTo(0, to), y);
    await page.waitForTimeout(200);
    const b = await banner.boundingBox();
    assert.ok(b.y >= 0 && b.y + 10 < 844, `banner on screen at scroll ${y}: y = ${b.y}`);
    const onTop = await banner.evaluate((el) => {
      const r = el.getBoundingClientRect();
      const hit = document.elementFromPoint(r.left + 20, r.top + Math.min(r.height / 2, 12));
      return el.contains(hit);
    });
    assert.ok(onTop, `nothing covers the banner at scroll ${y}`);
  }
  await shot('estop');
  const all = page.locator('[data-testid="release-all"]');
  await all.tap();
  await all.getByText('Confirm').waitFor();
  await all.tap();
  await until(async () => !(await banner.isVisible()), 10000, 'released');
});

test('a finished trial and its comparison fit the phone', async () => {
  const paths = (await srv.api('GET', '/paths')).body;
  const short = paths.find((p) => p.duration_s < 400).id;
  const r = await srv.api('POST', '/simulations', { path_id: short, controllers: ['pd', 'nmpc'] });
  assert.equal(r.status, 202);
  const ids = r.body.trial_ids;
  await until(
    async () => (await Promise.all(ids.map((id) => srv.api('GET', `/trials/${id}`)))).every((t) => t.body.status === 'completed'),
    120000,
    'simulations',
  );
  await page.goto(`${srv.base}/#/live/${ids[0]}`);
  await page.locator('[data-testid="replay"]').waitFor();
  assert.ok((await overflow()) <= 0, `the replay is ${await overflow()} px too wide`);
  // Swiped to the end and to the side, the header's E-STOP is still on
  // screen and is the element at its own centre.
  await page.evaluate(() => window.scrollTo(10000, document.documentElement.scrollHeight));
  await page.waitForTimeout(200);
  const onScreen = await page.evaluate(() => {
    const b = document.querySelector('[data-testid="estop"]').getBoundingClientRect();
    const hit = document.elementFromPoint(b.left + b.width / 2, b.top + b.height / 2);
    return b.left >= 0 && b.right <= window.visualViewport.width && b.top >= 0 && hit?.closest('[data-testid="estop"]') != null;
  });
  assert.ok(onScreen, 'the E-STOP is on screen and uncovered at the end of the replay page');
  await shot('replay');
  await page.goto(`${srv.base}/#/compare?ids=${ids.join(',')}`);
  await page.locator('[data-testid="table2"] tbody tr').first().waitFor();
  await page.waitForTimeout(800);
  assert.ok((await overflow()) <= 0, `the comparison is ${await overflow()} px too wide`);
  await shot('compare');
});

test('when the server goes away every robot reads stale, not online', async () => {
  await page.goto(`${srv.base}/#/fleet`);
  await page.locator('[data-testid="link-demo-1"]').getByText('online').waitFor();
  await srv.stop();
  srv = null;
  await page.locator('[data-testid="stale"]').getByText('stale').waitFor({ timeout: 15000 });
  for (const name of ['demo-1', 'demo-2']) {
    await until(async () => (await page.locator(`[data-testid="link-${name}"]`).textContent()) === 'stale', 10000, `${name} stale`);
  }
  assert.equal(await page.locator('[data-testid="stale"]').getAttribute('role'), 'status');
  await shot('stale');
});

test('the phone pages raised no script errors', () => {
  assert.deepEqual(
    errors.filter((e) => !/Failed to fetch|cannot reach/.test(e)),
    [],
  );
});

test('every REST call this page made is an operation of the OpenAPI document, with the documented status and bodies', async () => {
  const problems = await checkApiCalls(openapi, calls);
  assert.ok(calls.length > 20, `only ${calls.length} calls were recorded`);
  assert.deepEqual(problems, [], problems.join('\n'));
});
