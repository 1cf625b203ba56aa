// The dashboard's live picture of the fleet: robots from the REST API, kept
// current by the `/api/v1/live` WebSocket (link changes, status with pose,
// fix, errors, commands, solver time and progress, every stored 25 Hz
// sample of a running trial, e-stops, trial states). Pages subscribe to
// changes and unsubscribe when they close. The socket authenticates with
// the session cookie, reconnects with backoff, and the robot list is re-read
// after every reconnect so nothing missed while offline stays stale. A
// driver's twists go out on the same socket (`send`). While
// the link is down, `store.connected` is false and `staleSince` says since
// when: pages mark what they show as stale instead of "online". A `lagged`
// event (this dashboard fell behind and skipped events) re-reads the robots
// the same way.

import { get, session } from './api.js';

const TRAIL_MAX = 40000;
/** How long the server's latch event wins over the robot's statuses [ms]. */
const LATCH_EVENT_WINS_MS = 3000;

export const store = {
  robots: new Map(), // id -> {id, name, link, estop, status}
  trails: new Map(), // robot id -> {trial_id, points: [{x, y}]} at 25 Hz while a trial runs
  connected: false,
  /** Date.now() when the link to the server dropped; null while it is up. */
  staleSince: null,
  /** The server's storage faults by writer (`latches`, `telemetry`):
   * {fault, pending_latches} while it cannot store; absent while it can. */
  storage: {},
};

/** False for an agent that has not run its estimator yet: it reports
 * zeros at t = 0 and no trial. */
/** Whether a live status carries a pose worth showing: a trial's, or an
 * idle robot's once its estimate is within a metre (an agent just switched
 * on knows nothing until its first fix). */
export const hasEstimate = (live) => !!live && (live.trial_id != null || live.t > 0 || (live.sensing != null && live.sensing.sigma_xy_m <= 1));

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
  const asked = Date.now();
  const list = await get('/robots');
  for (const r of list) {
    // A latch event that came while the list was on its way is newer than
    // the list: a release seen live must not be undone by an older read.
    const old = store.robots.get(r.id);
    r.latchEventAt = old?.latchEventAt;
    if (old && old.latchEventAt >= asked) r.estop = old.estop;
  }
  store.robots = new Map(list.map((r) => [r.id, r]));
  for (const r of list) if (r.status) trail(r.id, r.status.trial_id, [{ x: r.status.x, y: r.status.y }]);
  emit({ type: 'refresh' });
  return list;
}

function trail(id, trialId, points) {
  let t = store.trails.get(id);
  if (!t || (trialId != null && t.trial_id !== trialId)) {
    t = { trial_id: trialId ?? null, points: [] };
    store.trails.set(id, t);
  }
  if (trialId == null) return;
  for (const p of points) {
    const last = t.points[t.points.length - 1];
    if (!last || last.x !== p.x || last.y !== p.y) t.points.push({ x: p.x, y: p.y });
  }
  if (t.points.length > TRAIL_MAX) t.points.splice(0, t.points.length - TRAIL_MAX);
}

function apply(ev) {
  const r = store.robots.get(ev.robot_id);
  if (ev.type === 'status' && r) {
    r.status = ev.live;
    // An agent that latched by itself says so in its status; but a status
    // sent before the agent heard of a release must not latch the robot
    // again on screen (and swap its row's button under the user's finger):
    // the server's latch events win for a while after each.
    if (ev.live.estop && !(Date.now() - (r.latchEventAt || 0) < LATCH_EVENT_WINS_MS)) r.estop = true;
    r.link = 'online';
    r.last_seen = Date.now() / 1000;
    // The trail comes from the 25 Hz samples; a status only starts it.
    if (!store.trails.get(ev.robot_id)?.points.length) trail(ev.robot_id, ev.live.trial_id, [{ x: ev.live.x, y: ev.live.y }]);
  } else if (ev.type === 'samples' && r) {
    trail(
      ev.robot_id,
      ev.trial_id,
      ev.samples.map((s) => ({ x: s.x_est, y: s.y_est })),
    );
  } else if (ev.type === 'robot' && r) {
    r.link = ev.link;
  } else if (ev.type === 'estop' && r) {
    r.estop = ev.estop;
    r.latchEventAt = Date.now();
  } else if (ev.type === 'teleop' && r) {
    // A lease taken or ended: every card says who drives.
    r.driver = ev.driver ? { name: ev.driver, since: Date.now() / 1000 } : undefined;
  } else if ((ev.type === 'robot' || ev.type === 'hello') && !r) {
    refreshRobots().catch(() => {});
  } else if (ev.type === 'lagged') {
    // Events were skipped (an e-stop among them, maybe): re-read the
    // state, and pages re-read theirs on the 'refresh' this emits.
    refreshRobots().catch(() => {});
  } else if (ev.type === 'storage') {
    if (ev.fault) store.storage[ev.part] = { fault: ev.fault, pending_latches: ev.pending_latches };
    else delete store.storage[ev.part];
  }
  emit(ev);
}

let socket = null;
let backoff = 500;
let retry = null;

function setConnected(up) {
  store.connected = up;
  store.staleSince = up ? null : (store.staleSince ?? Date.now());
  emit({ type: 'connection', connected: up });
}

/** Opens the live stream (idempotent). */
export function connect() {
  if (socket || !session) return;
  clearTimeout(retry);
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  const ws = new WebSocket(`${proto}://${location.host}/api/v1/live`);
  socket = ws;
  ws.onopen = () => {
    backoff = 500;
    setConnected(true);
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
    if (socket === ws) socket = null;
    setConnected(false);
    if (session) retry = setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 10000);
  };
}

/** Sends a message on the live socket (a driver's twist); false while it
 * is not open. */
export function send(msg) {
  if (!socket || socket.readyState !== WebSocket.OPEN) return false;
  socket.send(JSON.stringify(msg));
  return true;
}

export function disconnect() {
  const ws = socket;
  socket = null;
  clearTimeout(retry);
  if (ws) ws.close();
}

/** The link state to show for a robot: its own, or "stale" while the
 * dashboard's link to the server is down (what it last said may be old). */
export function linkState(r) {
  if (!store.connected && store.staleSince != null) return 'stale';
  return r.link;
}

/** Whether a stored path is a robot's planned approach to another path's
 * start (`POST /robots/{id}/go-to-start` names it so): not a path to run
 * trials or simulations on. */
export const isApproach = (path) => path.name.startsWith('approach of ');
