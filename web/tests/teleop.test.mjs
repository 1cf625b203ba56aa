// Teleoperation from a real browser (Debian's chromium via playwright-core):
// an operator takes a robot with "Drive" on its card and drives it with the
// keyboard and the on-screen joystick; a second operator sees "driven by"
// and cannot take it; an e-stop zeroes the command while a key is held; a
// closed tab stops the robot and frees it. First on a simulated robot of
// the demo fleet; then, with AROS_DDS_PYTHON (scripts/test.sh sets it), on
// an Eclipse Cyclone DDS robot base (scripts/ros2_peer.py) behind a real
// `aros-agent run --robot ros2`, where the twists are timed at the base:
// p50/p99 from a key press in the browser to the base's /cmd_vel, and a
// closed tab's stop within 300 ms, and the e-stop's zero while a key is held. On a phone-sized screen the drive page
// is saved as a screenshot with AROS_SCREENSHOTS=DIR (drive-390.png).

import { after, before, test } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdirSync, mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { createInterface } from 'node:readline';
import { launchBrowser, root, signIn, startServer, until } from './harness.mjs';

let srv;
let browser;
const errors = [];
const shots = process.env.AROS_SCREENSHOTS;
const PASSWORD = 'teleop-test-password';

before(async () => {
  srv = await startServer({ robots: 2, timeScale: 25 });
  browser = await launchBrowser();
  for (const name of ['vera', 'otto']) {
    const r = await srv.api('POST', '/operators', { name, role: 'operator', password: PASSWORD });
    assert.equal(r.status, 201, JSON.stringify(r.body));
  }
});

after(async () => {
  await browser?.close();
  await srv?.stop();
});

/** A signed-in operator's page at `width` px. */
async function operatorPage(name, width = 1280) {
  const context = await browser.newContext({ viewport: { width, height: 900 }, hasTouch: width < 500 });
  const page = await context.newPage();
  page.on('pageerror', (e) => errors.push(`${name}: ${e.message}`));
  page.setDefaultTimeout(30000);
  await signIn(page, srv.base, name, PASSWORD);
  return page;
}

const robot = async (id) => (await srv.api('GET', `/robots/${id}`)).body;
/** The twist the robot's agent sends its motors (its live status). */
const motors = async (id) => (await robot(id)).status?.command || [0, 0];

test('keyboard and joystick drive a simulated robot; one driver; the e-stop and a closed tab stop it', async () => {
  const vera = await operatorPage('vera');
  await until(async () => (await robot(1)).status?.sensing?.sigma_xy_m < 0.5, 60000, 'demo-1 localized');
  await vera.click('[data-testid="drive-demo-1"]');
  await vera.waitForURL(/#\/drive\/1/);
  await until(async () => /You drive demo-1/.test(await vera.textContent('[data-testid="lease"]')), 10000, 'the lease');
  const before = (await robot(1)).status;

  // Keyboard: ArrowUp held drives forward, within the 0.6 m/s cap.
  await vera.keyboard.down('ArrowUp');
  await until(async () => (await motors(1))[0] > 0.3, 10000, 'the keyboard command at the robot');
  assert.ok((await motors(1))[0] <= 0.6 + 1e-9);
  await vera.keyboard.up('ArrowUp');
  await until(async () => (await motors(1))[0] === 0, 5000, 'zero after the key is released');
  const after1 = (await robot(1)).status;
  assert.ok(Math.hypot(after1.x - before.x, after1.y - before.y) > 0.1, `the robot moved: ${JSON.stringify([before, after1])}`);

  // The joystick: dragged to its left edge it turns counter-clockwise.
  const pad = await vera.locator('[data-testid="joystick"]').boundingBox();
  const [cx, cy] = [pad.x + pad.width / 2, pad.y + pad.height / 2];
  await vera.mouse.move(cx, cy);
  await vera.mouse.down();
  await vera.mouse.move(pad.x + 2, cy, { steps: 5 });
  await until(async () => (await motors(1))[1] > 0.3, 10000, 'the joystick turn at the robot');
  const [v, w] = await motors(1);
  assert.ok(Math.abs(v) < 0.05 && w <= 0.8 + 1e-9, `a turn on the spot within 0.8 rad/s: ${v}, ${w}`);
  await vera.mouse.up();
  await until(async () => (await motors(1))[1] === 0, 5000, 'zero once the knob is let go');

  // A second operator sees who drives, has no Drive, and is refused.
  const otto = await operatorPage('otto');
  await until(async () => (await otto.textContent('[data-testid="driver-demo-1"]')) === 'driven by vera', 10000, 'driven by vera on the card');
  assert.equal(await otto.isVisible('[data-testid="drive-demo-1"]'), false);
  assert.equal(await otto.isVisible('[data-testid="drive-demo-2"]'), true, 'demo-2 is free to drive');
  await otto.goto(`${srv.base}/#/drive/1`);
  await until(async () => /driven by vera/.test(await otto.textContent('[data-testid="lease"]')), 10000, "otto's refusal");
  await otto.goto(`${srv.base}/#/fleet`);

  // An e-stop while vera holds ArrowUp: the command is zero, and stays zero.
  await vera.bringToFront();
  await vera.keyboard.down('ArrowUp');
  await until(async () => (await motors(1))[0] > 0.2, 10000, 'driving again');
  await otto.click('[data-testid="estop"]');
  await until(async () => (await robot(1)).estop && (await motors(1))[0] === 0, 5000, 'the e-stop zeroes the command');
  await vera.waitForTimeout(600);
  assert.deepEqual(await motors(1), [0, 0], 'still zero while the key is held');
  await vera.keyboard.up('ArrowUp');
  assert.equal((await srv.api('POST', '/release')).status, 200);
  await until(async () => !(await robot(1)).estop, 5000, 'released');

  // The tab closes while driving: the robot stops and the lease is free.
  await vera.keyboard.down('ArrowUp');
  await until(async () => (await motors(1))[0] > 0.2, 10000, 'driving before the close');
  await vera.context().close();
  await until(async () => (await motors(1))[0] === 0 && !(await robot(1)).driver, 3000, 'stopped and free after the tab closed');
  const audit = (await srv.api('GET', '/audit')).body.map((e) => `${e.action} ${e.actor}`);
  for (const a of ['teleop_take vera', 'teleop_release vera']) assert.ok(audit.includes(a), `${a} in ${audit.slice(0, 12)}`);

  // Otto can now drive it; on a phone the page is joystick first.
  const phone = await operatorPage('otto', 390);
  await phone.goto(`${srv.base}/#/drive/1`);
  await until(async () => /You drive demo-1/.test(await phone.textContent('[data-testid="lease"]')), 10000, "otto's lease");
  const box = await phone.locator('[data-testid="joystick"]').boundingBox();
  assert.ok(box.width >= 200 && box.x >= 0 && box.x + box.width <= 390, `the joystick fits the phone: ${JSON.stringify(box)}`);
  // Pushed forward and a little left, as a thumb drives.
  await phone.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await phone.mouse.down();
  await phone.mouse.move(box.x + box.width * 0.4, box.y + box.height * 0.12, { steps: 4 });
  await until(async () => (await motors(1))[0] > 0.2, 10000, 'the phone drives');
  if (shots) {
    mkdirSync(shots, { recursive: true });
    await phone.screenshot({ path: join(shots, 'drive-390.png'), fullPage: true });
  }
  await phone.mouse.up();
  await phone.click('[data-testid="drive-release"]');
  await until(async () => !(await robot(1)).driver, 5000, 'released by leaving the page');
  await phone.context().close();
  await otto.context().close();
  assert.deepEqual(errors, []);
});

/** Lines of JSON a child prints, kept as they come. */
function jsonLines(child) {
  const lines = [];
  createInterface({ input: child.stdout }).on('line', (l) => {
    try {
      lines.push(JSON.parse(l));
    } catch {
      /* not a JSON line */
    }
  });
  return lines;
}

const quantile = (xs, q) => {
  const s = [...xs].sort((a, b) => a - b);
  return s[Math.min(s.length - 1, Math.floor(q * s.length))];
};

test(
  'on a Cyclone DDS base: key press to /cmd_vel p50/p99, and a closed tab stops the base within 300 ms',
  { skip: !process.env.AROS_DDS_PYTHON && 'needs AROS_DDS_PYTHON (scripts/test.sh)' },
  async () => {
    const dir = mkdtempSync(join(tmpdir(), 'aros-teleop-dds-'));
    const domain = String(200 + (process.pid % 30));
    const reg = await srv.api('POST', '/robots', { name: 'field-base' });
    assert.equal(reg.status, 201);
    const base = spawn(process.env.AROS_DDS_PYTHON, [join(root, 'scripts', 'ros2_peer.py'), 'base', '--domain', domain, '--start', '0', '0', '0'], {
      stdio: ['pipe', 'pipe', 'inherit'],
    });
    const log = jsonLines(base);
    const agent = spawn(
      process.env.AROS_AGENT_BIN || join(root, 'target', 'debug', 'aros-agent'),
      ['run', '--robot', 'ros2', '--name', 'field-base', '--server', srv.base, '--spool', join(dir, 'spool')],
      { env: { ...process.env, AROS_ROBOT_TOKEN: reg.body.token, ROS_DOMAIN_ID: domain, RUST_LOG: 'warn' }, stdio: ['ignore', 'ignore', 'inherit'] },
    );
    try {
      await until(() => log.some((l) => l.ready), 30000, 'the base');
      await until(async () => (await robot(reg.body.id)).link === 'online', 30000, 'the agent online');
      const vera = await operatorPage('vera');
      await vera.goto(`${srv.base}/#/drive/${reg.body.id}`);
      await until(async () => /You drive field-base/.test(await vera.textContent('[data-testid="lease"]')), 10000, 'the lease');
      await vera.evaluate(() => {
        window.presses = [];
        addEventListener('keydown', (e) => e.code === 'ArrowUp' && !e.repeat && window.presses.push(performance.timeOrigin + e.timeStamp), true);
      });
      const latencies = [];
      for (let i = 0; i < 30; i++) {
        const seen = log.length;
        await vera.keyboard.down('ArrowUp');
        await until(() => log.slice(seen).some((l) => l.cmd && l.cmd[0] > 0), 5000, `press ${i} at the base`);
        const pressed = (await vera.evaluate(() => window.presses))[i];
        const arrived = log.slice(seen).find((l) => l.cmd && l.cmd[0] > 0).wall * 1000;
        latencies.push(arrived - pressed);
        await vera.waitForTimeout(200);
        await vera.keyboard.up('ArrowUp');
        // Zero, then the agent lets go of the base (no /cmd_vel for a while).
        await until(() => log.slice(seen).some((l) => l.cmd && l.cmd[0] === 0), 5000, `zero after press ${i}`);
        await vera.waitForTimeout(1800);
      }
      const [p50, p99] = [quantile(latencies, 0.5), quantile(latencies, 0.99)];
      console.log(`key press → /cmd_vel at the base over ${latencies.length} presses: p50 ${p50.toFixed(1)} ms, p99 ${p99.toFixed(1)} ms`);
      assert.ok(
        latencies.every((l) => l > 0 && l < 1000),
        JSON.stringify(latencies),
      );

      // An e-stop while ArrowUp is held: the base gets zero, and nothing else while latched.
      await vera.keyboard.down('ArrowUp');
      await until(() => log.some((l, i) => i >= log.length - 5 && l.cmd && l.cmd[0] > 0.1), 5000, 'driving before the e-stop');
      assert.equal((await srv.api('POST', `/robots/${reg.body.id}/estop`)).status, 200);
      const latched = log.length;
      await until(() => log.slice(latched).some((l) => l.cmd && l.cmd[0] === 0), 3000, 'the e-stop at the base');
      const zeroAt = log.slice(latched).findIndex((l) => l.cmd && l.cmd[0] === 0) + latched;
      await vera.waitForTimeout(800);
      assert.ok(
        log.slice(zeroAt).every((l) => !l.cmd || (l.cmd[0] === 0 && l.cmd[1] === 0)),
        'only zeros while latched, the key still held',
      );
      await vera.keyboard.up('ArrowUp');
      assert.equal((await srv.api('POST', `/robots/${reg.body.id}/release`)).status, 200);

      // The tab closes while ArrowUp is held: the base's next zero comes within 300 ms.
      const released = log.length;
      await vera.keyboard.down('ArrowUp');
      await until(() => log.slice(released).some((l) => l.cmd && l.cmd[0] > 0.1), 5000, 'driving again before the close');
      const seen = log.length;
      const closed = Date.now();
      await vera.context().close();
      await until(() => log.slice(seen).some((l) => l.cmd && l.cmd[0] === 0), 3000, 'the base stopped');
      const stopped = log.slice(seen).find((l) => l.cmd && l.cmd[0] === 0).wall * 1000 - closed;
      console.log(`tab closed → zero /cmd_vel at the base: ${stopped.toFixed(1)} ms`);
      assert.ok(stopped < 300, `${stopped} ms`);
    } finally {
      agent.kill('SIGTERM');
      base.kill('SIGTERM');
      rmSync(dir, { recursive: true, force: true });
    }
  },
);
