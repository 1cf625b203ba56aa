// Layout, touch and contrast properties of the dashboard, on every route in
// every state, at three sizes: a phone (390 × 844, touch, mobile
// emulation), a tablet (1024 × 768, touch) and a desktop (1440 × 900).
//
// After a swipe (or wheel) to the page's end and one to the side:
// - the header's E-STOP is inside the visible viewport and is the element
//   at its own centre;
// - the page is no wider than the device (`scrollWidth` against the
//   device's width: under mobile emulation `innerWidth` grows with a page
//   that is too wide, so it is not the yardstick);
// - the latch banner is at most 120 px tall on a phone, 8 robots latched;
// - every text shown has a contrast of at least 4.5:1 against what is
//   behind it, computed from the styles.
// The states: idle with a robot trial running, a viewer, 8 robots
// latched, and the server gone. And on the phone, one finger over the map
// scrolls the page while two fingers zoom it at equal scales.

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';
import { launchBrowser, signIn, startServer, until } from './harness.mjs';

const SIZES = [
  { name: 'phone', width: 390, height: 844, isMobile: true, hasTouch: true },
  { name: 'tablet', width: 1024, height: 768, isMobile: false, hasTouch: true },
  { name: 'desktop', width: 1440, height: 900, isMobile: false, hasTouch: false },
];
const VIEWER = { name: 'vic', password: 'vic-viewer-password' };
// AROS_SCREENSHOTS=DIR: every route on the tablet, idle, as `<page>-1024.png`
// (the desktop's and the phone's come from dashboard.test.mjs and field.test.mjs).
const shots = process.env.AROS_SCREENSHOTS;

let srv;
let browser;
const views = {}; // size name -> {operator, viewer} pages
let routes;
const errors = [];

before(async () => {
  srv = await startServer({ robots: 8, timeScale: 5 });
  browser = await launchBrowser();
  assert.equal((await srv.api('POST', '/operators', { name: VIEWER.name, role: 'viewer', password: VIEWER.password })).status, 201);
  const paths = (await srv.api('GET', '/paths')).body;
  const short = paths.find((p) => p.duration_s < 400) || paths[0];
  const longest = [...paths].sort((a, b) => b.duration_s - a.duration_s)[0];
  const sim = await srv.api('POST', '/simulations', { path_id: short.id, controllers: ['pd', 'clf'] });
  assert.equal(sim.status, 202, JSON.stringify(sim.body));
  const done = sim.body.trial_ids;
  await until(
    async () => (await Promise.all(done.map((id) => srv.api('GET', `/trials/${id}`)))).every((t) => t.body.status === 'completed'),
    120000,
    'simulations',
  );
  const robots = (await srv.api('GET', '/robots')).body;
  await until(async () => (await srv.api('GET', '/robots')).body.every((r) => r.link === 'online'), 30000, 'the demo fleet online');
  const running = await until(
    async () => {
      // Parked in the headland, away from the path's start: forced.
      const r = await srv.api('POST', '/trials', { robot_id: robots[robots.length - 1].id, path_id: longest.id, controller: 'pd', force: true });
      return r.status === 201 && r.body.id;
    },
    30000,
    'a robot trial',
  );
  routes = ['fleet', 'orchard', 'start', 'trials', 'simulate', 'audit', 'operators', `live/${running}`, `live/${done[0]}`, `compare?ids=${done.join(',')}`];
  for (const size of SIZES) {
    views[size.name] = {};
    for (const who of ['operator', 'viewer']) {
      const context = await browser.newContext({ viewport: { width: size.width, height: size.height }, isMobile: size.isMobile, hasTouch: size.hasTouch });
      const page = await context.newPage();
      page.setDefaultTimeout(30000);
      page.on('pageerror', (e) => errors.push(`${size.name} ${who}: ${e.message}`));
      if (who === 'operator') await signIn(page, srv.base);
      else await signIn(page, srv.base, VIEWER.name, VIEWER.password);
      views[size.name][who] = { page, cdp: await context.newCDPSession(page) };
    }
  }
});

after(async () => {
  await browser?.close();
  await srv?.stop();
});

/** Opens `route` by its address (a hash change once the server is gone:
 * the page that is loaded stays) and waits for it to draw. */
async function open(page, route, { gone = false } = {}) {
  if (gone) await page.evaluate((r) => (location.hash = `#/${r}`), route);
  else await page.goto(`${srv.base}/#/${route}`);
  const ready =
    route.startsWith('compare') && !gone ? '[data-testid="table2"] tbody tr' : route.startsWith('live/') && !gone ? '[data-testid="map"]' : '#view > *';
  await page.locator(ready).first().waitFor();
  await page.waitForTimeout(400);
}

/** One finger dragged by (dx, dy) from (x, y), as touch events. */
async function drag(cdp, x, y, dx, dy) {
  await cdp.send('Input.dispatchTouchEvent', { type: 'touchStart', touchPoints: [{ x, y }] });
  for (let i = 1; i <= 10; i++)
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: [{ x: x + (dx * i) / 10, y: y + (dy * i) / 10 }] });
  await cdp.send('Input.dispatchTouchEvent', { type: 'touchEnd', touchPoints: [] });
}

/** Swipes to the page's end and then to the side: finger drags on a touch
 * screen (until the page moves no more), the wheel with a mouse. */
async function swipe({ page, cdp }, size) {
  const at = () => page.evaluate(() => [window.scrollX, window.scrollY, window.visualViewport.offsetLeft, window.visualViewport.offsetTop].join());
  if (size.hasTouch) {
    // Most of the way at once, then the finger to the end and past it.
    await page.evaluate(() => window.scrollTo(0, document.documentElement.scrollHeight - 2 * window.innerHeight));
    const x = Math.round(size.width / 2);
    for (let i = 0, last = null; i < 6; i++) {
      await drag(cdp, x, Math.round(size.height * 0.8), 0, -Math.round(size.height * 0.6));
      const now = await at();
      if (now === last) break;
      last = now;
    }
    for (let i = 0, last = null; i < 3; i++) {
      await drag(cdp, Math.round(size.width * 0.9), Math.round(size.height * 0.5), -Math.round(size.width * 0.8), 0);
      const now = await at();
      if (now === last) break;
      last = now;
    }
  } else {
    await page.mouse.move(size.width / 2, size.height / 2);
    await page.mouse.wheel(0, 50000);
    await page.mouse.wheel(5000, 0);
  }
  await page.waitForTimeout(150);
}

/** What the checks read off the page, in its own coordinates. */
function measure() {
  const vv = window.visualViewport;
  const e = document.querySelector('[data-testid="estop"]');
  const b = e.getBoundingClientRect();
  const hit = document.elementFromPoint(b.left + b.width / 2, b.top + b.height / 2);
  const banner = document.querySelector('[data-testid="latched"]');
  const shown = getComputedStyle(e).display !== 'none';
  return {
    scrollWidth: document.documentElement.scrollWidth,
    shown,
    inView:
      b.left >= vv.offsetLeft - 0.5 && b.top >= vv.offsetTop - 0.5 && b.right <= vv.offsetLeft + vv.width + 0.5 && b.bottom <= vv.offsetTop + vv.height + 0.5,
    onTop: !!hit?.closest('[data-testid="estop"]'),
    banner: banner.hidden ? 0 : banner.getBoundingClientRect().height,
  };
}

/** Every visible text node whose contrast against its effective
 * background is below 4.5:1 (disabled controls are exempt, as in WCAG). */
function lowContrast() {
  const parse = (c) => {
    const m = /rgba?\(([^)]+)\)/.exec(c);
    if (!m) return { r: 0, g: 0, b: 0, a: 0 };
    const p = m[1]
      .split(/[\s,/]+/)
      .filter(Boolean)
      .map(Number);
    return { r: p[0], g: p[1], b: p[2], a: p.length > 3 ? p[3] : 1 };
  };
  const over = (top, below) => ({
    r: top.r * top.a + below.r * (1 - top.a),
    g: top.g * top.a + below.g * (1 - top.a),
    b: top.b * top.a + below.b * (1 - top.a),
    a: 1,
  });
  const background = (el) => {
    const layers = [];
    for (let x = el; x; x = x.parentElement) {
      const c = parse(getComputedStyle(x).backgroundColor);
      if (c.a > 0) layers.push(c);
      if (c.a >= 1) break;
    }
    return layers.reduceRight((acc, c) => over(c, acc), { r: 255, g: 255, b: 255, a: 1 });
  };
  const lum = ({ r, g, b }) =>
    [r, g, b]
      .map((v) => v / 255)
      .map((v) => (v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4))
      .reduce((a, v, i) => a + v * [0.2126, 0.7152, 0.0722][i], 0);
  const bad = [];
  const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let n = walk.nextNode(); n; n = walk.nextNode()) {
    const text = n.textContent.trim();
    const el = n.parentElement;
    if (!text || !el || el.closest('script, style, option, .visually-hidden, :disabled, [aria-disabled="true"]')) continue;
    if (!el.checkVisibility({ opacityProperty: true, visibilityProperty: true })) continue;
    const r = el.getBoundingClientRect();
    if (r.width === 0 || r.height === 0) continue;
    const bg = background(el);
    const fg = over(parse(getComputedStyle(el).color), bg);
    const [hi, lo] = [lum(fg), lum(bg)].sort((a, b) => b - a);
    const ratio = (hi + 0.05) / (lo + 0.05);
    if (ratio < 4.5) bad.push(`“${text.slice(0, 40)}” (${el.tagName.toLowerCase()}.${el.className}) ${ratio.toFixed(2)}:1`);
  }
  return bad;
}

/** All the checks on one page; `latched` expects the banner. */
async function check(view, size, what, { latched = false } = {}) {
  await swipe(view, size);
  const m = await view.page.evaluate(measure);
  assert.ok(m.shown, `${what}: the E-STOP is shown`);
  assert.ok(m.inView, `${what}: the E-STOP is inside the viewport after the swipes`);
  assert.ok(m.onTop, `${what}: nothing covers the E-STOP`);
  assert.ok(m.scrollWidth <= size.width, `${what}: the page is ${m.scrollWidth} px wide on a ${size.width} px screen`);
  if (latched) {
    assert.ok(m.banner > 0, `${what}: the latch banner shows`);
    if (size.name === 'phone') assert.ok(m.banner <= 120, `${what}: the latch banner is ${m.banner} px tall`);
  }
  const bad = await view.page.evaluate(lowContrast);
  assert.deepEqual(bad, [], `${what}: text below 4.5:1`);
}

async function everyRoute(who, state, opts = {}) {
  for (const size of SIZES) {
    const view = views[size.name][who];
    for (const route of routes) {
      await open(view.page, route, opts);
      if (shots && state === 'idle' && size.name === 'tablet') {
        mkdirSync(shots, { recursive: true });
        const name = route.startsWith('live/') ? (route === routes[7] ? 'live-trial' : 'replay') : route.split('?')[0];
        await view.page.screenshot({ path: join(shots, `${name}-1024.png`), fullPage: true });
      }
      await check(view, size, `${size.name} ${who} ${state} #/${route}`, opts);
    }
  }
}

test('idle, with a robot trial running: every route at every size keeps the E-STOP on screen, fits, and reads at 4.5:1', async () => {
  await everyRoute('operator', 'idle');
});

test('keyboard focus on a page link or More shows a ring the header does not clip', async () => {
  for (const size of SIZES) {
    const { page } = views[size.name].operator;
    await open(page, 'fleet');
    await page.evaluate(() => window.scrollTo(0, 0));
    // Tab from the brand into the nav: the first link takes focus.
    await page.focus('header .brand');
    await page.keyboard.press('Tab');
    const ring = await page.evaluate(() => {
      const el = document.activeElement;
      const cs = getComputedStyle(el);
      const r = el.getBoundingClientRect();
      const clip = el.closest('nav')?.getBoundingClientRect() || document.querySelector('.bar-line').getBoundingClientRect();
      const offset = parseFloat(cs.outlineOffset) || 0;
      const width = parseFloat(cs.outlineWidth) || 0;
      const out = Math.max(0, offset + width); // how far the ring reaches outside the element
      return {
        name: el.textContent.trim(),
        drawn: cs.outlineStyle !== 'none' && width > 0,
        inside: r.left - out >= clip.left - 0.5 && r.right + out <= clip.right + 0.5 && r.top - out >= clip.top - 0.5 && r.bottom + out <= clip.bottom + 0.5,
      };
    });
    assert.ok(ring.drawn, `${size.name}: “${ring.name}” shows a focus ring`);
    assert.ok(ring.inside, `${size.name}: the focus ring of “${ring.name}” lies inside what clips it`);
  }
});

test('a viewer: every route at every size', async () => {
  await everyRoute('viewer', 'viewer');
});

test('on a phone one finger over the map scrolls the page, and two fingers zoom it at equal scales', async () => {
  const { page, cdp } = views.phone.operator;
  await open(page, 'orchard');
  await page.evaluate(() => window.scrollTo(0, 0));
  const map = page.locator('[data-testid="map"]');
  await map.scrollIntoViewIfNeeded();
  await page.waitForTimeout(300);
  const box = await map.boundingBox();
  const x = Math.round(box.x + box.width / 2);
  const y = Math.round(box.y + box.height / 2);
  const scrollBefore = await page.evaluate(() => window.scrollY);
  const rangeBefore = await map.evaluate((c) => ({
    x: c.arosChart.scales.x.max - c.arosChart.scales.x.min,
    y: c.arosChart.scales.y.max - c.arosChart.scales.y.min,
  }));
  await drag(cdp, x, y, 0, -150);
  await page.waitForTimeout(200);
  const scrollAfter = await page.evaluate(() => window.scrollY);
  assert.ok(scrollAfter - scrollBefore >= 100, `a 150 px swipe over the map scrolled the page by ${scrollAfter - scrollBefore} px`);
  const rangeSwiped = await map.evaluate((c) => ({
    x: c.arosChart.scales.x.max - c.arosChart.scales.x.min,
    y: c.arosChart.scales.y.max - c.arosChart.scales.y.min,
  }));
  assert.deepEqual(rangeSwiped, rangeBefore, 'one finger neither pans nor zooms the map');
  // Two fingers side by side, spreading: a horizontal pinch, which the zoom
  // plugin applies to x alone; the map's y follows.
  const b2 = await map.boundingBox();
  const cx = b2.x + b2.width / 2;
  const cy = b2.y + b2.height / 2;
  const touch = (type, d) =>
    cdp.send('Input.dispatchTouchEvent', {
      type,
      touchPoints:
        type === 'touchEnd'
          ? []
          : [
              { x: cx - d, y: cy, id: 1 },
              { x: cx + d, y: cy, id: 2 },
            ],
    });
  await touch('touchStart', 20);
  for (let d = 24; d <= 120; d += 8) await touch('touchMove', d);
  await touch('touchEnd', 0);
  await page.waitForTimeout(200);
  const after = await map.evaluate((c) => {
    const ch = c.arosChart;
    const a = ch.chartArea;
    return {
      x: ch.scales.x.max - ch.scales.x.min,
      sx: (ch.scales.x.max - ch.scales.x.min) / (a.right - a.left),
      sy: (ch.scales.y.max - ch.scales.y.min) / (a.bottom - a.top),
    };
  });
  assert.ok(after.x < rangeBefore.x / 1.5, `the pinch zoomed in: x range ${rangeBefore.x.toFixed(1)} → ${after.x.toFixed(1)} m`);
  assert.ok(Math.abs(after.sx / after.sy - 1) < 0.01, `equal scales after the pinch: ${after.sx.toFixed(4)} vs ${after.sy.toFixed(4)} m/px`);
});

test('8 robots latched: every route at every size, the banner one line on a phone', async () => {
  assert.equal((await srv.api('POST', '/estop')).status, 200);
  for (const size of SIZES) await views[size.name].operator.page.locator('[data-testid="latched"]').getByText('8').first().waitFor();
  await everyRoute('operator', 'latched', { latched: true });
});

test('the server gone: every route at every size still has the E-STOP on screen', async () => {
  await srv.stop();
  for (const size of SIZES) await views[size.name].operator.page.locator('[data-testid="stale"]').waitFor();
  await everyRoute('operator', 'gone', { gone: true, latched: true });
});

test('the pages raised no script errors', () => {
  assert.deepEqual(errors, []);
});
