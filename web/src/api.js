// The REST client. The browser session is an HttpOnly cookie that
// `POST /api/v1/session` sets (no script can read it, and no token lives in
// the page, its storage or any URL); every call sends it. Every failure
// becomes an ApiError with the server's message and, when the server names
// one, the request field it is about (`field`, e.g. "weights.q[0]").

/** A server message as a person reads it: the server quotes names the
 * way code does (`` `params`: parameter `k_px` must be … ``); the page says
 * “k_px” must be …, the request's own nesting left out. */
export function readable(message) {
  return String(message)
    .replace(/^`params`: parameter `([^`]*)`/, '“$1”')
    .replace(/^`params`: /, '')
    .replace(/`([^`]*)`/g, '“$1”');
}

export class ApiError extends Error {
  constructor(status, body) {
    super(readable(body?.message || `HTTP ${status}`));
    this.raw = body?.message || null;
    this.status = status;
    this.code = body?.error || 'error';
    this.field = body?.field || null;
  }
}

/** Listeners for a session the server no longer accepts (the app sends the user to sign in). */
const onUnauthorized = new Set();
export function whenUnauthorized(fn) {
  onUnauthorized.add(fn);
}

export async function api(method, path, body) {
  let res;
  try {
    res = await fetch(`/api/v1${path}`, {
      method,
      credentials: 'same-origin',
      // Every change is sent as JSON, with or without a body: the server
      // refuses a cookie-signed change of any other type (CSRF, with the
      // Origin the browser adds).
      headers: method !== 'GET' ? { 'Content-Type': 'application/json' } : {},
      body: body !== undefined ? JSON.stringify(body) : undefined,
    });
  } catch (e) {
    throw new ApiError(0, { error: 'network', message: `cannot reach the AROS server: ${e.message}` });
  }
  const text = await res.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = { message: text };
  }
  if (res.status === 401 && path !== '/session') onUnauthorized.forEach((f) => f());
  if (!res.ok) throw new ApiError(res.status, data);
  return data;
}

export const get = (p) => api('GET', p);
/** A POST; `b` is its JSON body, and without one nothing is sent (the
 * actions such as `/estop` take none: the OpenAPI check in the browser
 * tests holds every call to the document). */
export const post = (p, b) => api('POST', p, b);

/** Who is signed in ({name, role, expires_at}), or null. */
export let session = null;
const ROLES = ['viewer', 'operator', 'admin'];
/** Whether the signed-in person holds at least `role`. */
export const can = (role) => !!session && ROLES.indexOf(session.role) >= ROLES.indexOf(role);

export async function loadSession() {
  try {
    session = await api('GET', '/session');
  } catch (e) {
    if (e.status !== 401) throw e;
    session = null;
  }
  return session;
}

export async function signIn(name, password) {
  session = await api('POST', '/session', { name, password });
  return session;
}

export async function signOut() {
  try {
    await api('DELETE', '/session');
  } finally {
    session = null;
  }
}

export function forgetSession() {
  session = null;
}

/** A download link. The session cookie goes with it, and the server's
 * Content-Disposition names the file (`trial-<id>-<controller>.csv`). */
export function downloadLink(path, query, label) {
  return Object.assign(document.createElement('a'), {
    href: `/api/v1${path}?${new URLSearchParams(query)}`,
    textContent: label,
    download: '',
  });
}
