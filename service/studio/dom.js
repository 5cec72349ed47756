// Small DOM helpers every panel uses: element lookup, the status line, problem details,
// buttons and options, saving a download.

import { ApiError } from './api.js';

export const $ = (id) => document.getElementById(id);

/**
 * Scroll the page (as little as it takes) so the element is wholly in the window, when
 * it is not: what a button further down the page just put into the 3D view is seen.
 * With a second element (the part that must be seen): the first when it fits the
 * window, else that one.
 * @param {HTMLElement} el
 * @param {HTMLElement} [core]
 */
export function bringIntoView(el, core = el) {
  const target = el.getBoundingClientRect().height <= window.innerHeight ? el : core;
  const r = target.getBoundingClientRect();
  if (r.top >= 0 && r.bottom <= window.innerHeight && r.left >= 0 && r.right <= window.innerWidth) return;
  target.scrollIntoView({ block: 'nearest', inline: 'nearest' });
}

export function announce(text) {
  // Clear first so the same sentence twice is announced twice (a timer, not a frame:
  // frames stop in a background tab, the status must not).
  const el = $('status');
  el.textContent = '';
  setTimeout(() => {
    el.textContent = text;
  }, 30);
}

/** Render problem details (title, detail, code) into an element, or hide it. */
export function showProblem(el, err) {
  if (!err) {
    el.hidden = true;
    el.textContent = '';
    return;
  }
  const p = err instanceof ApiError ? err.problem : err.problem || {
    title: 'Error', detail: String(err && err.message ? err.message : err), code: 'client-error',
  };
  el.replaceChildren();
  const t = document.createElement('strong');
  t.textContent = `${p.title || 'Error'}${p.status ? ` (${p.status})` : ''}`;
  const d = document.createElement('span');
  d.textContent = p.detail || '';
  el.append(t, d);
  if (p.code) {
    const c = document.createElement('span');
    c.className = 'code';
    c.textContent = ` [${p.code}${p.kind ? `, ${p.kind}` : ''}]`;
    el.append(c);
  }
  if (Array.isArray(p.errors) && p.errors.length) {
    const ul = document.createElement('ul');
    for (const e of p.errors.slice(0, 5)) {
      const li = document.createElement('li');
      li.textContent = `${(e.loc || []).join('.')}: ${e.msg}`;
      ul.append(li);
    }
    el.append(ul);
  }
  el.hidden = false;
}

export function shortId(id) {
  return id && id.length > 14 ? `${id.slice(0, 12)}…` : id;
}

export function option(value, text) {
  const o = document.createElement('option');
  o.value = value;
  o.textContent = text;
  return o;
}

export function button(text, onClick, label) {
  const b = document.createElement('button');
  b.type = 'button';
  b.textContent = text;
  if (label) b.setAttribute('aria-label', label);
  b.addEventListener('click', onClick);
  return b;
}

export async function saveBlob(buffer, filename, type) {
  const url = URL.createObjectURL(new Blob([buffer], { type: type || 'model/gltf-binary' }));
  const a = document.createElement('a');
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 30_000);
}
