// The dashboard's live picture of the fleet: robots from the REST API, kept
// current by the `/api/v1/live` WebSocket (link changes, status with pose,
// fix, errors, commands, solver time and progress, e-stops, trial states).
// Pages subscribe to changes and unsubscribe when they close. The socket
// reconnects with backoff, and the robot list is re-read after every
// reconnect so nothing missed while offline stays stale.

import { get, token } from './api.js';

const TRAIL_MAX = 4000;

export const store = {
  robots: new Map(), // id -> {id, name, link, estop, status}
  trails: new Map(), // robot id -> {trial_id, points: [{x, y}]}
  connected: false,
};

/** False for an agent that has not run its estimator yet: it reports
 * zeros at t = 0 and no trial. */
export const hasEstimate = (live) => !!live && (live.trial_id != null || live.t > 0);

const listeners = new Set();

/** Calls `fn(event)` on every live event (and {type:'refresh'} after a
 * reload of the robot list); returns the unsubscribe function. */
export function subscribe(fn) {
  listeners.add(fn);
  return () => listeners.delete(fn);
}

function emit(ev) {
  for (const f of listeners) {
    try {
      f(ev);
    } catch (e) {
      console.error('listener failed', e);
    }
  }
}

export async function refreshRobots() {
  const list = await get('/robots');
  store.robots = new Map(list.map((r) => [r.id, r]));
  for (const r of list) if (r.status) trail(r.id, r.status);
  emit({ type: 'refresh' });
  return list;
}

function trail(id, live) {
  let t = store.trails.get(id);
  if (!t || (live.trial_id != null && t.trial_id !== live.trial_id)) {
    t = { trial_id: live.trial_id ?? null, points: [] };
    store.trails.set(id, t);
  }
  if (live.trial_id == null) return;
  const last = t.points[t.points.length - 1];
  if (!last || last.x !== live.x || last.y !== live.y) t.points.push({ x: live.x, y: live.y });
  if (t.points.length > TRAIL_MAX) t.points.splice(0, t.points.length - TRAIL_MAX);
}

function apply(ev) {
  const r = store.robots.get(ev.robot_id);
  if (ev.type === 'status' && r) {
    r.status = ev.live;
    r.estop = ev.live.estop || r.estop;
    r.link = 'online';
    r.last_seen = Date.now() / 1000;
    trail(ev.robot_id, ev.live);
  } else if (ev.type === 'robot' && r) {
    r.link = ev.link;
  } else if (ev.type === 'estop' && r) {
    r.estop = ev.estop;
  } else if ((ev.type === 'robot' || ev.type === 'hello') && !r) {
    refreshRobots().catch(() => {});
  }
  emit(ev);
}

let socket = null;
let backoff = 500;

/** Opens the live stream (idempotent). */
export function connect() {
  if (socket || !token()) return;
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  const ws = new WebSocket(`${proto}://${location.host}/api/v1/live?token=${encodeURIComponent(token())}`);
  socket = ws;
  ws.onopen = () => {
    backoff = 500;
    store.connected = true;
    emit({ type: 'connection', connected: true });
    refreshRobots().catch(() => {});
  };
  ws.onmessage = (m) => {
    try {
      apply(JSON.parse(m.data));
    } catch (e) {
      console.error('bad live event', e);
    }
  };
  ws.onclose = () => {
    socket = null;
    store.connected = false;
    emit({ type: 'connection', connected: false });
    if (token()) setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 10000);
  };
}

export function disconnect() {
  const ws = socket;
  socket = null;
  if (ws) ws.close();
}
