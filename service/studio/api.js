// A small client of the public Lineup API (the same routes any HTTP client uses).
// Every error answer of the API is RFC 9457 problem details; they are raised as ApiError
// carrying the problem object so the page can show title, detail and code verbatim.

const KEY_STORAGE = 'lineup.studio.apiKey';
/** a job's event stream silent this long is dead (the server's keep-alive: every 15 s) */
export const STREAM_IDLE_MS = 45_000;

/** The API key of this tab: sessionStorage only (gone when the tab closes, never in a URL). */
export const keyStore = {
  get() {
    try {
      return sessionStorage.getItem(KEY_STORAGE) || '';
    } catch {
      return '';
    }
  },
  set(key) {
    sessionStorage.setItem(KEY_STORAGE, key);
  },
  clear() {
    sessionStorage.removeItem(KEY_STORAGE);
  },
};

export class ApiError extends Error {
  /**
   * @param {object} problem RFC 9457 problem details (type, title, status, detail, code, ...)
   */
  constructor(problem) {
    super(problem.detail || problem.title || `HTTP ${problem.status}`);
    this.name = 'ApiError';
    this.problem = problem;
    this.status = problem.status;
    this.code = problem.code;
  }
}

/** Problem details of a failed response (a synthetic one when the body is not problem+json). */
async function problemOf(res) {
  const type = res.headers.get('content-type') || '';
  let body = null;
  try {
    body = type.includes('json') ? await res.json() : await res.text();
  } catch {
    body = null;
  }
  if (body && typeof body === 'object' && (body.title || body.detail)) {
    return { status: res.status, ...body };
  }
  return {
    type: 'about:blank',
    title: res.statusText || `HTTP ${res.status}`,
    status: res.status,
    detail: typeof body === 'string' && body ? body.slice(0, 300) : `HTTP ${res.status}`,
    code: 'http-' + res.status,
  };
}

export class Api {
  /**
   * @param {string} base URL of the service root (the API lives under base + 'v1/')
   * @param {() => string} getKey returns the current API key
   */
  constructor(base, getKey) {
    this.base = new URL(base, location.href);
    this.getKey = getKey;
  }

  url(path, query) {
    const u = new URL(path.replace(/^\//, ''), this.base);
    for (const [k, v] of Object.entries(query || {})) {
      if (v !== undefined && v !== null && v !== '') u.searchParams.set(k, String(v));
    }
    return u;
  }

  /**
   * One request; resolves to the Response when it is 2xx, throws ApiError otherwise.
   * @param {string} method
   * @param {string} path e.g. '/v1/meshes'
   * @param {{json?: any, body?: BodyInit, query?: object, headers?: object, signal?: AbortSignal}} opts
   */
  async request(method, path, opts = {}) {
    const headers = { Accept: 'application/json, application/problem+json', ...(opts.headers || {}) };
    const key = this.getKey();
    if (key) headers.Authorization = `Bearer ${key}`;
    let body = opts.body;
    if (opts.json !== undefined) {
      headers['Content-Type'] = 'application/json';
      body = JSON.stringify(opts.json);
    }
    let res;
    try {
      res = await fetch(this.url(path, opts.query), {
        method,
        headers,
        body,
        signal: opts.signal,
        credentials: 'omit',
        cache: 'no-store',
      });
    } catch (err) {
      if (err && err.name === 'AbortError') throw err;
      throw new ApiError({
        type: 'about:blank',
        title: 'Network error',
        status: 0,
        detail: `the service could not be reached (${err && err.message ? err.message : err})`,
        code: 'network-error',
      });
    }
    if (!res.ok) throw new ApiError(await problemOf(res));
    return res;
  }

  async json(method, path, opts) {
    const res = await this.request(method, path, opts);
    if (res.status === 204) return null;
    return res.json();
  }

  get(path, query) {
    return this.json('GET', path, { query });
  }

  post(path, json, headers) {
    return this.json('POST', path, { json, headers });
  }

  /**
   * Follow a Server-Sent Events stream (GET /v1/jobs/{id}/events). EventSource cannot
   * send the Authorization header, so this reads the fetch body and parses the event
   * stream format itself (fields "event", "data", "id"; comments are keep-alives).
   * Resolves when the server closes the stream (after a job's terminal event).
   * @param {string} path
   * @param {(event: string, data: any, id: string) => void} onEvent
   * The server writes a keep-alive comment at least every 15 s; a stream silent for
   * ``idleMs`` is taken as dead (a proxy or server that keeps the connection open but
   * stopped sending): it is cancelled and the promise rejects with code
   * ``stream-idle``, so the caller can fall back to polling instead of waiting forever.
   * @param {AbortSignal} [signal]
   * @param {number} [idleMs]
   */
  async events(path, onEvent, signal, idleMs = STREAM_IDLE_MS) {
    const res = await this.request('GET', path, { headers: { Accept: 'text/event-stream' }, signal });
    const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
    let buf = '';
    let ev = { event: 'message', data: [], id: '' };
    for (;;) {
      let timer;
      const idle = new Promise((_, reject) => {
        timer = setTimeout(() => reject(new ApiError({
          type: 'about:blank',
          title: 'Event stream idle',
          status: 0,
          detail: `no event or keep-alive for ${Math.round(idleMs / 1000)} s`,
          code: 'stream-idle',
        })), idleMs);
      });
      let chunk;
      try {
        chunk = await Promise.race([reader.read(), idle]);
      } catch (err) {
        reader.cancel().catch(() => {});
        throw err;
      } finally {
        clearTimeout(timer);
      }
      const { value, done } = chunk;
      if (done) return;
      buf += value;
      let nl;
      while ((nl = buf.indexOf('\n')) >= 0) {
        const line = buf.slice(0, nl).replace(/\r$/, '');
        buf = buf.slice(nl + 1);
        if (line === '') {
          if (ev.data.length) onEvent(ev.event, JSON.parse(ev.data.join('\n')), ev.id);
          ev = { event: 'message', data: [], id: ev.id };
        } else if (!line.startsWith(':')) {
          const i = line.indexOf(':');
          const field = i < 0 ? line : line.slice(0, i);
          const val = i < 0 ? '' : line.slice(i + 1).replace(/^ /, '');
          if (field === 'data') ev.data.push(val);
          else if (field === 'event') ev.event = val;
          else if (field === 'id') ev.id = val;
        }
      }
    }
  }

  async bytes(path, query) {
    const res = await this.request('GET', path, {
      query,
      headers: { Accept: 'model/gltf-binary, application/octet-stream, */*' },
    });
    return { buffer: await res.arrayBuffer(), type: res.headers.get('content-type') || '', res };
  }
}

/** Items of a list answer, whether it is a bare array or {items: [...]}-style. */
export function itemsOf(answer, ...keys) {
  if (Array.isArray(answer)) return answer;
  if (!answer || typeof answer !== 'object') return [];
  for (const k of [...keys, 'items', 'data', 'results']) {
    if (Array.isArray(answer[k])) return answer[k];
  }
  return [];
}
