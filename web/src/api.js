// The REST client: every call carries the operator token, and every failure
// becomes an ApiError with the server's message and, when the server names
// one, the request field it is about (`field`, e.g. "params.weights.q").

const KEY = 'aros.operator_token';

export function token() {
  return localStorage.getItem(KEY) || '';
}

export function setToken(t) {
  if (t) localStorage.setItem(KEY, t);
  else localStorage.removeItem(KEY);
}

export class ApiError extends Error {
  constructor(status, body) {
    super(body?.message || `HTTP ${status}`);
    this.status = status;
    this.code = body?.error || 'error';
    this.field = body?.field || null;
  }
}

/** Listeners for a rejected token (the app sends the user to sign in). */
const onUnauthorized = new Set();
export function whenUnauthorized(fn) {
  onUnauthorized.add(fn);
}

export async function api(method, path, body, tok = token()) {
  let res;
  try {
    res = await fetch(`/api/v1${path}`, {
      method,
      headers: { Authorization: `Bearer ${tok}`, ...(body !== undefined ? { 'Content-Type': 'application/json' } : {}) },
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
  if (res.status === 401 && tok === token()) onUnauthorized.forEach((f) => f());
  if (!res.ok) throw new ApiError(res.status, data);
  return data;
}

export const get = (p) => api('GET', p);
export const post = (p, b = {}) => api('POST', p, b);

/** A download link. The server takes the token only as a header (a token
 * in a URL leaks into logs and history), so a click fetches the file with
 * it and saves the response; the link's own href names the resource. */
export function downloadLink(path, query, label) {
  const url = `/api/v1${path}?${new URLSearchParams(query)}`;
  const a = document.createElement('a');
  a.href = url;
  a.textContent = label;
  a.addEventListener('click', async (e) => {
    e.preventDefault();
    const res = await fetch(url, { headers: { Authorization: `Bearer ${token()}` } });
    if (!res.ok) {
      a.title = `download failed: HTTP ${res.status}`;
      return;
    }
    const name = `trial${path.match(/\d+/)?.[0] ?? ''}.${query.format || 'csv'}`;
    const blob = URL.createObjectURL(await res.blob());
    const save = Object.assign(document.createElement('a'), { href: blob, download: name });
    document.body.append(save);
    save.click();
    save.remove();
    setTimeout(() => URL.revokeObjectURL(blob), 10_000);
  });
  return a;
}
