// Test harness for the browser tests: starts aros-server with the demo
// fleet on a free loopback port and a fresh database, and Debian's
// chromium through playwright-core (Playwright cannot download a browser
// here). Everything runs on 127.0.0.1 and stops at the end.

import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync, existsSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';

const here = new URL('.', import.meta.url).pathname;
export const root = resolve(here, '..', '..');

export const TOKEN = 'aros_op_browser_test_token_0123456789';
export const ADMIN_PASSWORD = 'browser-test-admin-pw';

/** The aros-server binary: AROS_SERVER_BIN, else the debug build. */
function serverBin() {
  const bin = process.env.AROS_SERVER_BIN || join(root, 'target', 'debug', 'aros-server');
  if (!existsSync(bin)) throw new Error(`no aros-server at ${bin}: run \`cargo build -p aros-server\` first, or set AROS_SERVER_BIN`);
  return bin;
}

export async function startServer({ robots = 2, timeScale = 25 } = {}) {
  const dir = mkdtempSync(join(tmpdir(), 'aros-web-'));
  const child = spawn(
    serverBin(),
    ['--demo', '--demo-robots', String(robots), '--time-scale', String(timeScale), '--listen', '127.0.0.1:0', '--db', join(dir, 'aros.db')],
    {
      env: { ...process.env, AROS_ADMIN_TOKEN: TOKEN, AROS_ADMIN_PASSWORD: ADMIN_PASSWORD, AROS_WEB_DIR: join(root, 'web', 'dist') },
      stdio: ['ignore', 'pipe', 'pipe'],
    },
  );
  let out = '';
  const base = await new Promise((ok, fail) => {
    const timer = setTimeout(() => fail(new Error(`aros-server did not start in 60 s:\n${out}`)), 60000);
    const onData = (d) => {
      out += d;
      const m = /listening on (http:\/\/127\.0\.0\.1:\d+)/.exec(out);
      if (m && /demo fleet/.test(out)) {
        clearTimeout(timer);
        ok(m[1]);
      }
    };
    child.stdout.on('data', onData);
    child.stderr.on('data', (d) => (out += d));
    child.on('exit', (code) => fail(new Error(`aros-server exited with ${code}:\n${out}`)));
  });
  return {
    base,
    output: () => out,
    async api(method, path, body) {
      const res = await fetch(`${base}/api/v1${path}`, {
        method,
        headers: { Authorization: `Bearer ${TOKEN}`, 'Content-Type': 'application/json' },
        body: body ? JSON.stringify(body) : undefined,
      });
      return { status: res.status, body: await res.json().catch(() => null) };
    },
    async stop() {
      child.kill('SIGTERM');
      await new Promise((r) => (child.exitCode !== null ? r() : child.once('exit', r)));
      rmSync(dir, { recursive: true, force: true });
    },
  };
}

export async function launchBrowser() {
  const executablePath = process.env.CHROMIUM || '/usr/bin/chromium';
  if (!existsSync(executablePath)) throw new Error(`no chromium at ${executablePath}: apt-get install chromium (scripts/test.sh does)`);
  return chromium.launch({
    executablePath,
    headless: true,
    args: [
      '--no-sandbox',
      '--disable-gpu',
      '--disable-quic',
      '--no-first-run',
      '--disable-background-networking',
      '--disable-component-update',
      '--disable-sync',
    ],
  });
}

/** Signs `page` in through the form. */
export async function signIn(page, base, name = 'admin', password = ADMIN_PASSWORD) {
  await page.goto(`${base}/#/signin`);
  await page.fill('#name', name);
  await page.fill('#password', password);
  await page.click('#signin');
  await page.waitForURL(/#\/fleet/);
}

/** WCAG 2 contrast ratio of two CSS colours `rgb(r, g, b)`. */
export function contrast(a, b) {
  const lum = (c) => {
    const [r, g, bl] = c
      .match(/\d+(\.\d+)?/g)
      .slice(0, 3)
      .map(Number)
      .map((v) => v / 255)
      .map((v) => (v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4));
    return 0.2126 * r + 0.7152 * g + 0.0722 * bl;
  };
  const [hi, lo] = [lum(a), lum(b)].sort((x, y) => y - x);
  return (hi + 0.05) / (lo + 0.05);
}

/** Polls `fn` until it returns a truthy value, for at most `ms`. */
export async function until(fn, ms = 30000, what = 'condition') {
  const end = Date.now() + ms;
  let last;
  while (Date.now() < end) {
    try {
      last = await fn();
      if (last) return last;
    } catch (e) {
      last = e;
    }
    await new Promise((r) => setTimeout(r, 200));
  }
  throw new Error(`timed out after ${ms} ms waiting for ${what} (last: ${last})`);
}

/**
 * Records every REST call `page` makes to `/api/v1`: method, path, status,
 * the JSON it sent and the JSON it got. {@link checkApiCalls} then holds
 * them against the server's OpenAPI document, so the dashboard cannot
 * drift from the server's types. The live socket's messages are kept too
 * (`calls.live`, the first 5000), to be checked against `LiveEvent`.
 */
export function recordApiCalls(page) {
  const calls = [];
  const pending = [];
  calls.live = [];
  page.on('websocket', (ws) => {
    if (new URL(ws.url()).pathname !== '/api/v1/live') return;
    ws.on('framereceived', ({ payload }) => {
      if (typeof payload === 'string' && calls.live.length < 5000) calls.live.push(payload);
    });
  });
  page.on('response', (res) => {
    const req = res.request();
    const u = new URL(res.url());
    if (!u.pathname.startsWith('/api/v1/') || !['fetch', 'xhr'].includes(req.resourceType())) return;
    const type = res.headers()['content-type'] || '';
    pending.push(
      (async () => {
        let body;
        if (type.startsWith('application/json')) body = await res.json().catch(() => undefined);
        let sent;
        try {
          sent = req.postData() ? JSON.parse(req.postData()) : undefined;
        } catch {
          sent = undefined;
        }
        calls.push({ method: req.method().toLowerCase(), path: u.pathname, status: res.status(), type, sent, body });
      })(),
    );
  });
  calls.settled = () => Promise.all(pending);
  return calls;
}

/** `s` as a JSON pointer segment inside a URI fragment. */
const segment = (s) => encodeURIComponent(String(s).replace(/~/g, '~0').replace(/\//g, '~1'));

/**
 * The recorded calls that the OpenAPI document at `base` (a server's URL,
 * or the document itself) does not describe:
 * an unknown path or method, an undocumented status, a request body or a
 * JSON response that does not match its schema. Each is a line naming the
 * call and what is wrong.
 */
export async function checkApiCalls(base, calls) {
  await calls.settled();
  const { default: Ajv } = await import('ajv/dist/2020.js');
  const doc = typeof base === 'string' ? await (await fetch(`${base}/api/openapi.json`)).json() : base;
  const ajv = new Ajv({ strict: false, validateFormats: false, allErrors: false });
  ajv.addSchema({ ...doc, $id: 'openapi.json' });
  const templates = Object.keys(doc.paths).map((t) => ({
    t,
    re: new RegExp(`^${t.replace(/[.*+?^$()|[\]\\]/g, '\\$&').replace(/\\?\{[^}]+\\?\}/g, '[^/]+')}$`),
  }));
  const problems = [];
  const check = (pointer, value, what) => {
    const validate = ajv.compile({ $ref: `openapi.json#${pointer}` });
    if (!validate(value)) problems.push(`${what}: ${ajv.errorsText(validate.errors)}`);
  };
  for (const c of calls) {
    const name = `${c.method.toUpperCase()} ${c.path} → ${c.status}`;
    const found = templates.find(({ re }) => re.test(c.path));
    const op = found && doc.paths[found.t][c.method];
    if (!op) {
      problems.push(`${name}: no such operation in the OpenAPI document`);
      continue;
    }
    const at = `/paths/${segment(found.t)}/${c.method}`;
    if (c.sent !== undefined) {
      if (op.requestBody?.content?.['application/json']?.schema)
        check(`${at}/requestBody/content/${segment('application/json')}/schema`, c.sent, `${name}, request body`);
      else problems.push(`${name}: sends a JSON body the operation does not take`);
    }
    const resp = op.responses?.[String(c.status)];
    if (!resp) {
      problems.push(`${name}: status ${c.status} is not documented`);
      continue;
    }
    if (c.body !== undefined && c.type.startsWith('application/json')) {
      if (resp.content?.['application/json']?.schema)
        check(`${at}/responses/${c.status}/content/${segment('application/json')}/schema`, c.body, `${name}, response`);
      else problems.push(`${name}: returns JSON the document does not describe`);
    }
  }
  if (calls.live?.length) {
    const validate = ajv.compile({ $ref: 'openapi.json#/components/schemas/LiveEvent' });
    for (const text of calls.live) {
      let event;
      try {
        event = JSON.parse(text);
      } catch {
        problems.push(`live: a message that is not JSON: ${text.slice(0, 80)}`);
        continue;
      }
      if (!validate(event)) problems.push(`live ${event?.type} event: ${ajv.errorsText(validate.errors)}`);
    }
  }
  return problems;
}
