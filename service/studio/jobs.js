// The jobs panel: one row per job (kind, status badge, progress bar and stage, problem
// details, actions), newest first; active jobs are followed live on their event stream
// (GET /v1/jobs/{id}/events) until they end, polled only if a stream fails; submitting
// a job (line-up, stylization) goes through here so every job shows up in the list.

import { ApiError, itemsOf } from './api.js';
import { $, announce, button, saveBlob, shortId, showProblem } from './dom.js';
import { optionsLabel } from './fitoptions.js';
import { api, hooks, state } from './state.js';

/** polling period of the fallback (a job whose event stream failed) */
const POLL_MS = 400;
/** live streams at once: each holds one of the browser's ~6 HTTP/1.1 connections */
const MAX_STREAMS = 3;
export const TERMINAL = new Set(['succeeded', 'failed', 'canceled']);

export function describeJob(job) {
  const p = job.params || {};
  if (job.kind === 'lineup') {
    const style = state.meshes.find((m) => m.id === p.style_mesh);
    return `Line-up · ${style ? style.name : shortId(p.style_mesh || '')} on ${p.prototype_set || 'prototypes'} (${p.method || 'spectral'})`;
  }
  if (job.kind === 'stylization') {
    // params.style is a built-in solid or "mesh" (an uploaded style mesh)
    const style = p.style === 'mesh' ? 'mesh style' : `${p.style || 'cube'} style`;
    const extra = [p.layer, p.iterations ? `${p.iterations} it.` : ''].filter(Boolean).join(', ');
    return `Stylization · ${style}${extra ? ` (${extra})` : ''}`;
  }
  if (job.kind === 'fit') {
    const m = state.meshes.find((x) => x.id === p.mesh_id);
    // the options tell two fits of one mesh apart (template, axes, unit, landmarks)
    const asked = optionsLabel(p);
    return `Fit · ${m ? m.name : shortId(p.mesh_id || job.id)} onto ${p.prototype_set || 'builtin'}${asked ? ` (${asked})` : ''}`;
  }
  if (job.kind === 'basis') {
    const m = state.meshes.find((x) => x.id === (p.mesh || p.mesh_id));
    return `Basis · ${m ? m.name : shortId(p.mesh || p.mesh_id || job.id)}${p.k ? ` (k = ${p.k})` : ''}`;
  }
  return `${job.kind} · ${shortId(job.id)}`;
}

function jobItem(job) {
  let entry = state.jobs.get(job.id);
  if (!entry) {
    const el = $('job-template').content.firstElementChild.cloneNode(true);
    el.dataset.jobId = job.id;
    entry = { job: { ...job, status: null }, el, losses: [], fresh: true };
    state.jobs.set(job.id, entry);
    $('job-list').prepend(el);
  }
  return entry;
}

export function renderJob(job) {
  const entry = jobItem(job);
  const prevStatus = entry.job.status;
  const fresh = entry.fresh;
  entry.fresh = false;
  entry.job = job;
  const { el } = entry;
  el.dataset.status = job.status;
  el.querySelector('.job-kind').textContent = describeJob(job);
  const badge = el.querySelector('.badge');
  badge.textContent = job.status;
  badge.className = `badge ${job.status}`;
  const bar = el.querySelector('progress');
  bar.value = job.status === 'succeeded' ? 1 : Number(job.progress || 0);
  bar.setAttribute('aria-label', `${describeJob(job)}: ${Math.round(bar.value * 100)} %`);
  const secs = job.started_at && job.finished_at
    ? ` in ${((Date.parse(job.finished_at) - Date.parse(job.started_at)) / 1000).toFixed(1)} s`
    : '';
  el.querySelector('.job-stage').textContent =
    `${job.stage || job.status}${job.status === 'running' ? ` · ${Math.round(bar.value * 100)} %` : ''}` +
    `${job.status === 'succeeded' ? secs : ''}${job.cache_hit ? ' · cached' : ''}`;
  showProblem(el.querySelector('.job-problem'), job.error ? { problem: job.error } : null);

  // what the job's own panel adds (the loss curve of a stylization: neural.js)
  const extra = hooks.renderJob[job.kind];
  if (extra) extra(entry, prevStatus);

  // Buttons are rebuilt only when the status changes, so focus is not lost while polling.
  if (prevStatus !== job.status || !el.querySelector('.job-actions').childElementCount) {
    renderJobActions(entry);
  }
  if (!fresh && prevStatus !== job.status && TERMINAL.has(job.status)) {
    announce(`${describeJob(job)}: ${job.status}${job.error ? ` (${job.error.detail})` : ''}.`);
  }
  return entry;
}

function renderJobActions(entry) {
  const { job, el } = entry;
  const box = el.querySelector('.job-actions');
  const hadFocus = box.contains(document.activeElement) ? document.activeElement.textContent : null;
  box.replaceChildren();
  const label = describeJob(job);
  if (!TERMINAL.has(job.status)) {
    box.append(button('Cancel', () => cancelJob(job.id), `Cancel ${label}`));
  }
  const result = job.result || {};
  if (job.status === 'succeeded' && result.glb) {
    if (['lineup', 'stylization', 'mix', 'fit'].includes(job.kind)) {
      box.append(button('View', () => hooks.openJob(job.id), `View ${label} in 3D`));
    }
    const what = job.kind === 'fit' ? 'Download fitted GLB' : 'Download line-up GLB';
    box.append(button(what, () => download(result.glb, `${job.kind}-${job.id}.glb`),
      `Download ${label} as one GLB`));
    for (const [name, url] of Object.entries(result.members || {})) {
      box.append(button(`${name}.glb`, () => download(url, `${name}-${job.id}.glb`),
        `Download member ${name} as GLB`));
    }
  }
  if (hadFocus) {
    const again = [...box.querySelectorAll('button')].find((b) => b.textContent === hadFocus);
    if (again) again.focus();
  }
}

async function download(url, filename) {
  try {
    const { buffer, type } = await api.bytes(url);
    await saveBlob(buffer, filename, type);
    announce(`Downloaded ${filename} (${(buffer.byteLength / 1024).toFixed(0)} KiB).`);
  } catch (err) {
    announce(`Download failed: ${err.message}`);
  }
}

async function cancelJob(id) {
  try {
    await api.json('DELETE', `/v1/jobs/${encodeURIComponent(id)}`);
    renderJob(await api.get(`/v1/jobs/${encodeURIComponent(id)}`));
  } catch (err) {
    announce(`Cancel failed: ${err.message}`);
  }
}

export async function refreshJobs() {
  const answer = await api.get('/v1/jobs', { limit: 20 });
  const jobs = itemsOf(answer, 'jobs');
  // oldest first, because renderJob prepends
  for (const job of [...jobs].reverse()) renderJob(job);
  ensurePolling();
}

/** The full job once it ended (events carry only the moving parts), then its onDone. */
async function finish(e) {
  const job = await api.get(`/v1/jobs/${encodeURIComponent(e.job.id)}`);
  renderJob(job);
  if (TERMINAL.has(job.status) && e.onDone) {
    const done = e.onDone;
    e.onDone = null;
    await done(job);
  }
  return job;
}

/** Follow one job's event stream; on failure the job falls back to polling. */
function follow(e) {
  if (e.stream || e.streamFailed) return;
  if ([...state.jobs.values()].filter((x) => x.stream).length >= MAX_STREAMS) {
    e.streamFailed = true; // polled instead: keep connections for the page's requests
    startFallbackPolling();
    return;
  }
  e.stream = new AbortController();
  api.events(`/v1/jobs/${encodeURIComponent(e.job.id)}/events`, (_name, data) => {
    // the terminal state is rendered by finish() from the full job (result links), so
    // the panels that react to "now succeeded" (the loss curve, the viewer) see it whole
    e.liveEvents = (e.liveEvents || 0) + 1;
    if (!TERMINAL.has(data.status)) renderJob({ ...e.job, ...data });
  }, e.stream.signal).then(async () => {
    e.stream = null;
    const job = await finish(e);
    if (!TERMINAL.has(job.status)) follow(e); // closed early (a proxy, a restart): again
  }).catch((err) => {
    e.stream = null;
    if (err && err.name === 'AbortError') return;
    if (err instanceof ApiError && err.status === 404) {
      e.job = { ...e.job, status: 'failed', error: err.problem };
      renderJob(e.job);
      return;
    }
    e.streamFailed = true;
    startFallbackPolling();
  });
}

/** Follow every active job live (the name is kept from the polling days). */
export function ensurePolling() {
  for (const e of state.jobs.values()) {
    if (!TERMINAL.has(e.job.status)) follow(e);
  }
}

function startFallbackPolling() {
  if (state.poll.timer) return;
  state.poll.timer = setInterval(pollActive, POLL_MS);
}

export function stopPolling() {
  clearInterval(state.poll.timer);
  state.poll.timer = null;
  for (const e of state.jobs.values()) {
    if (e.stream) e.stream.abort();
    e.stream = null;
  }
}

async function pollActive() {
  if (state.poll.busy) return;
  const active = [...state.jobs.values()].filter(
    (e) => e.streamFailed && !TERMINAL.has(e.job.status));
  if (!active.length) {
    stopPolling();
    return;
  }
  state.poll.busy = true;
  try {
    await Promise.all(active.map(async (e) => {
      try {
        await finish(e);
      } catch (err) {
        if (err instanceof ApiError && err.status === 404) {
          e.job = { ...e.job, status: 'failed', error: err.problem };
          renderJob(e.job);
        }
      }
    }));
  } finally {
    state.poll.busy = false;
  }
}

/**
 * Submit a job, list it and follow it; once it succeeded it opens in the view.
 * @param {string} path
 * @param {object} body
 * @param {HTMLElement} errorEl where a refused submission's problem goes
 * @param {((job: object) => any) | null} after called with the ended job (any end)
 */
export async function submitJob(path, body, errorEl, after = null) {
  showProblem(errorEl, null);
  try {
    const job = await api.post(path, body);
    const entry = renderJob(job);
    announce(`${describeJob(job)}: ${job.status}${job.cache_hit ? ' (cached result)' : ''}.`);
    const done = async (j) => {
      if (j.status === 'succeeded') await hooks.openJob(j.id);
      if (after) await after(j);
    };
    if (TERMINAL.has(job.status)) {
      await done(job); // answered from the cache: nothing to wait for
    } else {
      entry.onDone = done;
      ensurePolling();
    }
    return job;
  } catch (err) {
    showProblem(errorEl, err);
    announce(`Could not start the job: ${err.message}`);
    return null;
  }
}
