// Lineup Studio: the page's glue. Sign-in, meshes, line-up and stylization jobs, the 3D
// view and live band tuning, all through the public API (api.js), nothing private.
//
// Flow: sign in (key in sessionStorage) -> upload a style car -> Start line-up (POST
// /v1/lineups with the bands of the sliders) -> the job is polled (GET /v1/jobs/{id}) ->
// its GLB is loaded into the view -> moving a slider re-mixes every member through POST
// /v1/preview and writes the answer into the member's position buffer in place.

import { Api, ApiError, itemsOf, keyStore } from './api.js';
import { LineupViewer } from './viewer.js';
import { drawLossPlot, lossSeries, toSeries } from './plot.js';

const $ = (id) => document.getElementById(id);
/** job polling period; status reads are cheap, and the loss curve wants samples */
const POLL_MS = 400;
const TERMINAL = new Set(['succeeded', 'failed', 'canceled']);
/** Minimum time between two preview rounds: throttles a fast drag without lagging it. */
const PREVIEW_MIN_INTERVAL_MS = 60;

const api = new Api(new URL('../', document.baseURI).href, () => keyStore.get());

const state = {
  meshes: [],
  sets: [],
  /** id -> {job, el, losses: []} */
  jobs: new Map(),
  /** the line-up shown in the view: {jobId, style, method, members: [{name, meshId}], ready} */
  shown: null,
  /** modes the sliders reach: the prototype set's basis k (the server's default is 100) */
  basisK: 100,
  preview: { busy: false, dirty: false, rounds: 0, lastMs: null, lastServerMs: null, errors: 0 },
};
let viewer = null;
let pollTimer = null;

// ------------------------------------------------------------------ small helpers

function announce(text) {
  // Clear first so the same sentence twice is announced twice (a timer, not a frame:
  // frames stop in a background tab, the status must not).
  const el = $('status');
  el.textContent = '';
  setTimeout(() => {
    el.textContent = text;
  }, 30);
}

/** Render problem details (title, detail, code) into an element, or hide it. */
function showProblem(el, err) {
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

function shortId(id) {
  return id && id.length > 14 ? `${id.slice(0, 12)}…` : id;
}

function option(value, text) {
  const o = document.createElement('option');
  o.value = value;
  o.textContent = text;
  return o;
}

function button(text, onClick, label) {
  const b = document.createElement('button');
  b.type = 'button';
  b.textContent = text;
  if (label) b.setAttribute('aria-label', label);
  b.addEventListener('click', onClick);
  return b;
}

function decodeFloat32(b64) {
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  // little-endian float32, as the API documents; every browser three.js runs on is LE
  return new Float32Array(bytes.buffer);
}

async function saveBlob(buffer, filename, type) {
  const url = URL.createObjectURL(new Blob([buffer], { type: type || 'model/gltf-binary' }));
  const a = document.createElement('a');
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 30_000);
}

// ------------------------------------------------------------------ sign-in

async function signIn(key, { quiet = false } = {}) {
  const prev = keyStore.get();
  keyStore.set(key);
  try {
    await api.get('/v1/meshes', { limit: 1 });
  } catch (err) {
    if (prev && prev !== key) keyStore.set(prev);
    else keyStore.clear();
    if (!quiet) showProblem($('signin-error'), err);
    return false;
  }
  showProblem($('signin-error'), null);
  $('api-key').value = '';
  $('signin').hidden = true;
  $('studio').hidden = false;
  $('session').hidden = false;
  ensureViewer();
  $('choose-files').focus(); // the next step of the main flow
  announce('Signed in. Upload a style mesh or pick one, then start a line-up.');
  // meshes and sets first: the jobs list names meshes and sets by name
  const loaded = await Promise.allSettled([refreshMeshes(), refreshSets()]);
  loaded.concat(await Promise.allSettled([refreshJobs()])).forEach((r) => {
    if (r.status === 'rejected') announce(`Could not load the studio: ${r.reason.message}`);
  });
  return true;
}

function signOut() {
  keyStore.clear();
  stopPolling();
  clearTimeout(setsTimer);
  state.jobs.clear();
  state.shown = null;
  $('job-list').replaceChildren();
  if (viewer) viewer.clear();
  $('viewport-empty').hidden = false;
  setTuningEnabled(false);
  $('studio').hidden = true;
  $('session').hidden = true;
  $('signin').hidden = false;
  $('api-key').focus();
  announce('Signed out; the key was removed from this tab.');
}

// ------------------------------------------------------------------ meshes

async function refreshMeshes() {
  const answer = await api.get('/v1/meshes', { limit: 500, builtin: true });
  state.meshes = itemsOf(answer, 'meshes');
  renderMeshes();
}

function renderMeshes() {
  const rows = $('mesh-rows');
  rows.replaceChildren();
  const list = [...state.meshes].sort((a, b) => Number(a.builtin) - Number(b.builtin));
  if (!list.length) {
    const tr = document.createElement('tr');
    tr.innerHTML = '<td colspan="3" class="empty">No meshes yet.</td>';
    rows.append(tr);
  }
  for (const m of list) {
    const tr = document.createElement('tr');
    tr.dataset.meshId = m.id;
    const name = document.createElement('td');
    name.textContent = m.builtin ? `${m.name} (built-in)` : m.name;
    name.title = m.id;
    const nv = document.createElement('td');
    nv.className = 'num';
    nv.textContent = String(m.n_vertices);
    const topo = document.createElement('td');
    topo.className = 'topo';
    topo.textContent = m.topology_id;
    tr.append(name, nv, topo);
    rows.append(tr);
  }
  fillMeshSelect($('style-select'), list, 'Upload a style mesh first', $('style-select').value);
  fillMeshSelect($('neural-content'), list, 'No meshes yet', $('neural-content').value);
  // Uploaded meshes can be neural styles too (after the four built-in solids).
  const ns = $('neural-style');
  const keep = ns.value;
  for (const o of [...ns.options]) if (o.dataset.mesh) o.remove();
  for (const m of list.filter((x) => !x.builtin)) {
    const o = option(m.id, `Mesh: ${m.name}`);
    o.dataset.mesh = '1';
    ns.append(o);
  }
  if ([...ns.options].some((o) => o.value === keep)) ns.value = keep;
}

function fillMeshSelect(sel, list, emptyText, keep) {
  sel.replaceChildren();
  if (!list.length) {
    sel.append(option('', emptyText));
    return;
  }
  for (const m of list) {
    sel.append(option(m.id, `${m.name}${m.builtin ? ' (built-in)' : ''} · ${m.n_vertices} v`));
  }
  if (keep && list.some((m) => m.id === keep)) sel.value = keep;
  else {
    const firstUpload = list.find((m) => !m.builtin);
    sel.value = (firstUpload || list[0]).id;
  }
}

async function uploadFiles(files) {
  showProblem($('upload-error'), null);
  let last = null;
  for (const file of files) {
    announce(`Uploading ${file.name}…`);
    const form = new FormData();
    form.append('file', file, file.name);
    form.append('name', file.name.replace(/\.[^.]+$/, ''));
    try {
      last = await api.json('POST', '/v1/meshes', { body: form });
      announce(`Uploaded ${file.name}: ${last.n_vertices} vertices, topology ${last.topology_id}.`);
    } catch (err) {
      showProblem($('upload-error'), err);
      announce(`Upload of ${file.name} failed: ${err.message}`);
    }
  }
  await refreshMeshes();
  if (last) $('style-select').value = last.id;
}

// ------------------------------------------------------------------ prototype sets

const BASES_PENDING = new Set(['pending', 'queued', 'running']);
let setsTimer = null;

function setLabel(s) {
  const n = (s.members || []).length;
  const bases = s.basis_status === 'ready'
    ? `ready${s.basis_k ? `, k = ${s.basis_k}` : ''}`
    : BASES_PENDING.has(s.basis_status) ? 'bases computing…' : `bases ${s.basis_status}`;
  return `${s.name} (${n} cars, ${bases})`;
}

/**
 * Prototype sets and the state of their bases. While a set's bases are being computed
 * (the built-in set right after the service starts) it is re-read every 2 s, so the
 * label and the sliders' reach (the set's basis k) follow without a reload.
 */
async function refreshSets() {
  const before = new Map(state.sets.map((x) => [x.name, x.basis_status]));
  const answer = await api.get('/v1/prototype-sets');
  state.sets = itemsOf(answer, 'prototype_sets', 'sets');
  const sel = $('set-select');
  const keep = sel.value;
  const names = state.sets.map((x) => x.name);
  if (names.join('\n') === [...sel.options].map((o) => o.value).join('\n')) {
    // same sets: relabel in place (keeps the selection and a keyboard user's focus)
    state.sets.forEach((x, i) => { sel.options[i].textContent = setLabel(x); });
  } else {
    sel.replaceChildren(...state.sets.map((x) => option(x.name, setLabel(x))));
    const builtin = state.sets.find((x) => x.builtin) || state.sets[0];
    if (keep && names.includes(keep)) sel.value = keep;
    else if (builtin) sel.value = builtin.name;
  }
  for (const x of state.sets) {
    if (BASES_PENDING.has(before.get(x.name)) && x.basis_status === 'ready') {
      announce(`The bases of prototype set ${x.name} are ready (k = ${x.basis_k}).`);
    }
  }
  updateSliderRanges();
  clearTimeout(setsTimer);
  setsTimer = null;
  if (state.sets.some((x) => BASES_PENDING.has(x.basis_status)) && keyStore.get()) {
    setsTimer = setTimeout(() => refreshSets().catch(() => {}), 2000);
  }
}

function currentSet() {
  return state.sets.find((s) => s.name === $('set-select').value) || null;
}

// ------------------------------------------------------------------ bands

const SLIDERS = ['content-cut', 'style-lo', 'style-hi', 'ramp', 'style-gain'];

function updateSliderRanges() {
  // The sliders reach as far as the cached bases do (the set's basis k): a live re-mix
  // needs max(content cut-off, style band start, finite style band end) modes.
  const set = currentSet();
  const k = (set && set.basis_k) || 100;
  state.basisK = k;
  const hi = $('style-hi');
  const hiWasTop = hi.value === hi.max;
  for (const id of ['content-cut', 'style-lo']) $(id).max = String(k);
  hi.max = String(k + 1); // the last step means "to the top of the spectrum"
  if (hiWasTop) hi.value = hi.max;
  $('ramp').max = String(Math.max(1, Math.floor(k / 2)));
  syncOutputs();
}

function styleTop() {
  const hi = $('style-hi');
  return hi.value === hi.max;
}

function syncOutputs() {
  $('content-cut-out').value = $('content-cut').value;
  $('style-lo-out').value = $('style-lo').value;
  const hi = $('style-hi');
  $('style-hi-out').value = styleTop() ? 'top' : hi.value;
  hi.setAttribute('aria-valuetext', styleTop() ? 'top of the spectrum' : hi.value);
  $('ramp-out').value = $('ramp').value;
  $('style-gain-out').value = Number($('style-gain').value).toFixed(2);
}

/** The MixWeights of the sliders. The rightmost "to" position means the top of the spectrum. */
function currentWeights() {
  const lo = Number($('style-lo').value);
  return {
    content_band: [0, Math.max(1, Number($('content-cut').value))],
    style_band: [lo, styleTop() ? null : Math.max(Number($('style-hi').value), lo + 1)],
    ramp: Number($('ramp').value),
    style_gain: Number($('style-gain').value),
  };
}

function onSlider(ev) {
  // keep the style band non-empty: moving one end pushes the other
  const lo = $('style-lo');
  const hi = $('style-hi');
  if (!styleTop() && Number(hi.value) <= Number(lo.value)) {
    if (ev && ev.target === hi) lo.value = String(Math.max(0, Number(hi.value) - 1));
    else hi.value = String(Math.min(Number(hi.max), Number(lo.value) + 1));
  }
  // A ramp of width w centred on an edge e needs modes up to ceil(e + w/2)
  // (lineup.spectral.weights); keep that within the cached k so no move ends in a 409:
  // widening the ramp stops at the limit, moving an edge up narrows the ramp.
  const edges = [Number($('content-cut').value), Number(lo.value)];
  if (!styleTop()) edges.push(Number(hi.value));
  const room = 2 * (state.basisK - Math.max(...edges));
  const ramp = $('ramp');
  if (Number(ramp.value) > room) ramp.value = String(Math.max(0, room));
  syncOutputs();
  schedulePreview();
}

function resetBands() {
  // the paper's split: content = modes [0, 100), style = everything above
  $('content-cut').value = String(Math.min(100, state.basisK));
  $('style-lo').value = String(Math.min(100, state.basisK));
  $('style-hi').value = $('style-hi').max;
  $('ramp').value = '0';
  $('style-gain').value = '1';
  syncOutputs();
  schedulePreview();
}

function setTuningEnabled(on) {
  for (const id of ['heatmap', 'reset-bands']) $(id).disabled = !on;
}

// ------------------------------------------------------------------ live preview

let lastRoundAt = 0;

function schedulePreview() {
  const p = state.preview;
  if (!state.shown || !state.shown.ready) {
    p.dirty = Boolean(state.shown); // run once the bases are ready
    return;
  }
  if (p.busy) {
    p.dirty = true; // coalesce: one more round after the one in flight, with fresh values
    return;
  }
  const wait = Math.max(0, lastRoundAt + PREVIEW_MIN_INTERVAL_MS - performance.now());
  p.busy = true;
  setTimeout(runPreviewRound, wait);
}

async function runPreviewRound() {
  const p = state.preview;
  const shown = state.shown;
  if (!shown || !shown.ready) {
    p.busy = false; // signed out or another line-up opened since it was scheduled
    return;
  }
  p.dirty = false;
  lastRoundAt = performance.now();
  const weights = currentWeights();
  const t0 = performance.now();
  try {
    const answers = await Promise.all(
      shown.members.map((m) =>
        api.post('/v1/preview', { content: m.meshId, style: shown.style, method: shown.method, weights }),
      ),
    );
    if (state.shown !== shown) return; // another line-up was opened meanwhile
    answers.forEach((a, i) => viewer.setPositions(shown.members[i].name, decodeFloat32(a.positions)));
    p.rounds += 1;
    p.lastMs = performance.now() - t0;
    p.lastServerMs = Math.max(...answers.map((a) => a.server_ms || 0));
    showProblem($('preview-error'), null);
    caption();
  } catch (err) {
    p.errors += 1;
    showProblem($('preview-error'), err);
    if (err instanceof ApiError) announce(`Preview failed: ${err.message}`);
  } finally {
    p.busy = false;
    if (p.dirty) schedulePreview();
  }
}

function caption() {
  const s = state.shown;
  if (!s) {
    $('viewer-caption').textContent = '';
    return;
  }
  const names = s.members.map((m) => m.name).join(', ');
  const p = state.preview;
  const live = p.rounds
    ? ` · last re-mix ${p.lastMs.toFixed(0)} ms in the browser (server ${p.lastServerMs.toFixed(1)} ms per member)`
    : '';
  $('viewer-caption').textContent = `${s.members.length} members: ${names}${live}. Drag to orbit; with the view focused, arrow keys pan.`;
}

// ------------------------------------------------------------------ jobs

function describeJob(job) {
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

function renderJob(job) {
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

  if (job.kind === 'stylization') {
    drawLosses(entry, lossSeries(entry, job));
    // the live samples are throttled by the worker; once done, draw every iteration
    if (prevStatus !== job.status && job.status === 'succeeded' && job.result && job.result.losses_json) {
      api.get(job.result.losses_json).then((all) => {
        const first = Object.values(all || {}).find(Array.isArray);
        if (first) {
          entry.losses = toSeries(first);
          drawLosses(entry, entry.losses);
        }
      }).catch(() => {});
    }
  }

  // Buttons are rebuilt only when the status changes, so focus is not lost while polling.
  if (prevStatus !== job.status || !el.querySelector('.job-actions').childElementCount) {
    renderJobActions(entry);
  }
  if (!fresh && prevStatus !== job.status && TERMINAL.has(job.status)) {
    announce(`${describeJob(job)}: ${job.status}${job.error ? ` (${job.error.detail})` : ''}.`);
  }
  return entry;
}

function drawLosses(entry, series) {
  if (!series.length) return;
  if (!TERMINAL.has(entry.job.status)) entry.livePoints = Math.max(entry.livePoints || 0, series.length);
  const canvas = entry.el.querySelector('.loss-plot');
  canvas.hidden = false;
  canvas.setAttribute('role', 'img');
  const last = series[series.length - 1];
  canvas.setAttribute('aria-label',
    `Loss curve: ${series.length} points, loss ${last.total.toPrecision(4)} at iteration ${last.iteration}`);
  drawLossPlot(canvas, series);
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
    if (job.kind === 'lineup' || job.kind === 'stylization' || job.kind === 'mix') {
      box.append(button('View', () => openJob(job.id), `View ${label} in 3D`));
    }
    box.append(button('Download line-up GLB', () => download(result.glb, `${job.kind}-${job.id}.glb`),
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

async function refreshJobs() {
  const answer = await api.get('/v1/jobs', { limit: 20 });
  const jobs = itemsOf(answer, 'jobs');
  // oldest first, because renderJob prepends
  for (const job of [...jobs].reverse()) renderJob(job);
  ensurePolling();
}

function ensurePolling() {
  if (pollTimer) return;
  pollTimer = setInterval(pollActive, POLL_MS);
}

function stopPolling() {
  clearInterval(pollTimer);
  pollTimer = null;
}

let polling = false;
async function pollActive() {
  if (polling) return;
  const active = [...state.jobs.values()].filter((e) => !TERMINAL.has(e.job.status));
  if (!active.length) {
    stopPolling();
    return;
  }
  polling = true;
  try {
    await Promise.all(active.map(async (e) => {
      try {
        const job = await api.get(`/v1/jobs/${encodeURIComponent(e.job.id)}`);
        renderJob(job);
        if (TERMINAL.has(job.status) && e.onDone) {
          const done = e.onDone;
          e.onDone = null;
          await done(job);
        }
      } catch (err) {
        if (err instanceof ApiError && err.status === 404) {
          e.job = { ...e.job, status: 'failed', error: err.problem };
          renderJob(e.job);
        }
      }
    }));
  } finally {
    polling = false;
  }
}

async function submitJob(path, body, errorEl) {
  showProblem(errorEl, null);
  try {
    const job = await api.post(path, body);
    const entry = renderJob(job);
    announce(`${describeJob(job)}: ${job.status}${job.cache_hit ? ' (cached result)' : ''}.`);
    const done = (j) => (j.status === 'succeeded' ? openJob(j.id) : null);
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

async function startLineup(ev) {
  ev.preventDefault();
  const style = $('style-select').value;
  if (!style) {
    showProblem($('lineup-error'), { problem: { title: 'No style mesh', detail: 'upload or pick a style mesh first' } });
    return;
  }
  await submitJob('/v1/lineups', {
    style,
    prototype_set: $('set-select').value || undefined,
    method: $('method-select').value,
    solver: $('solver-select').value,
    weights: currentWeights(),
  }, $('lineup-error'));
}

async function startStylization(ev) {
  ev.preventDefault();
  const overrides = {
    layer: $('neural-layer').value,
    iterations: Number($('neural-iterations').value),
    style_weight: Number($('neural-ls').value),
    reg_weight: Number($('neural-lr').value),
    target_faces: Number($('neural-faces').value),
  };
  await submitJob('/v1/stylizations', {
    content: $('neural-content').value,
    style: $('neural-style').value,
    overrides,
  }, $('neural-error'));
}

/** Members of a line-up job: name -> prototype mesh id (what /v1/preview mixes onto). */
function lineupMembers(job, names) {
  const p = job.params || {};
  // the API records the resolved members as params.prototype_meshes {member name: mesh id}
  const byName = new Map(Object.entries(p.prototype_meshes || {}));
  if (!byName.size) {
    const set = state.sets.find((s) => s.name === (p.prototype_set || 'builtin'));
    if (set) for (const m of set.members || []) byName.set(m.name, m.mesh_id);
  }
  return names.map((name) => ({ name, meshId: byName.get(name) || null }));
}

async function openJob(id) {
  const entry = state.jobs.get(id);
  if (!entry || !entry.job.result || !entry.job.result.glb) return;
  const job = entry.job;
  announce(`Loading ${describeJob(job)}…`);
  try {
    // the set's basis k is known once its bases are computed (often by this very job)
    await refreshSets().catch(() => {});
    const { buffer } = await api.bytes(job.result.glb);
    const names = await viewer.load(buffer);
    $('viewport-empty').hidden = true;
    $('viewport').setAttribute('aria-label',
      `3D view of ${describeJob(job)}: ${names.join(', ')}; arrow keys pan the camera`);
    for (const e of state.jobs.values()) e.el.classList.toggle('current', e.job.id === id);
    const members = lineupMembers(job, names);
    const method = (job.params || {}).method || 'spectral';
    const spectral = job.kind === 'lineup' && method !== 'mean' && members.every((m) => m.meshId);
    state.shown = spectral
      ? { jobId: id, style: job.params.style_mesh, method, members, ready: false }
      : null;
    state.preview.rounds = 0;
    state.preview.dirty = false;
    setTuningEnabled(false);
    $('heatmap').checked = false;
    if (state.shown) {
      caption();
      loadSources(state.shown); // for the heat-map; in the background
      prepareTuning(state.shown);
    } else {
      $('viewer-caption').textContent = `${names.length} member${names.length === 1 ? '' : 's'}: ${names.join(', ')}.`;
    }
    announce(`Showing ${describeJob(job)}: ${names.length} members (${names.join(', ')}).`);
  } catch (err) {
    announce(`Could not show the result: ${err.message}`);
  }
}

/**
 * Live tuning needs the style car's eigenbasis with as many modes as the sliders reach
 * (the prototypes' come from their prototype set). A line-up computes only what its own
 * bands need, so ask for the rest once: POST /v1/meshes/{id}/basis is answered from the
 * cache when it is there already.
 */
async function prepareTuning(shown) {
  const ready = () => {
    if (state.shown !== shown) return;
    shown.ready = true;
    setTuningEnabled(true);
    announce('Live tuning is ready: move a slider to re-mix the line-up.');
    caption();
    if (state.preview.dirty) schedulePreview();
  };
  if (shown.method === 'spectral-shared') {
    ready(); // only the prototypes' bases are used
    return;
  }
  const k = state.basisK;
  try {
    // a probe that needs k modes of both meshes: answered at once when they are cached
    await api.post('/v1/preview', {
      content: shown.members[0].meshId,
      style: shown.style,
      method: shown.method,
      weights: { content_band: [0, k], style_band: [k, null] },
    });
    ready();
    return;
  } catch (err) {
    if (!(err instanceof ApiError && err.code === 'bases-not-cached')) {
      showProblem($('preview-error'), err);
      return;
    }
  }
  try {
    const job = await api.post(`/v1/meshes/${encodeURIComponent(shown.style)}/basis`, { k });
    const entry = renderJob(job);
    if (job.status === 'succeeded') {
      ready();
      return;
    }
    entry.onDone = (j) => {
      if (j.status === 'succeeded') ready();
      else showProblem($('preview-error'), { problem: j.error || { title: 'Basis job ' + j.status, detail: 'live tuning is not available for this line-up' } });
    };
    ensurePolling();
    announce(`Preparing live tuning: computing the style basis (k = ${k})…`);
  } catch (err) {
    showProblem($('preview-error'), err);
  }
}

/** Download each prototype (vertex order kept) so the heat-map can show |member - prototype|. */
async function loadSources(shown) {
  await Promise.all(shown.members.map(async (m) => {
    try {
      const { buffer } = await api.bytes(`/v1/meshes/${encodeURIComponent(m.meshId)}/download`, { format: 'glb' });
      const xyz = await viewer.constructor.firstPositions(buffer);
      if (state.shown === shown) viewer.setSource(m.name, xyz);
    } catch (err) {
      console.warn(`no prototype for ${m.name}: ${err.message}`);
    }
  }));
}

// ------------------------------------------------------------------ wiring

function ensureViewer() {
  if (viewer) return;
  viewer = new LineupViewer($('viewport'));
  viewer.controls.listenToKeyEvents($('viewport'));
  if (!viewer.webgl) {
    $('viewport-empty').textContent = `WebGL is not available in this browser (${viewer.webglError}); the line-up can still be downloaded.`;
  }
}

function wireDropzone() {
  const zone = $('dropzone');
  const stop = (e) => {
    e.preventDefault();
    e.stopPropagation();
  };
  for (const t of ['dragenter', 'dragover']) {
    zone.addEventListener(t, (e) => {
      stop(e);
      zone.classList.add('over');
    });
  }
  for (const t of ['dragleave', 'drop']) {
    zone.addEventListener(t, (e) => {
      stop(e);
      zone.classList.remove('over');
    });
  }
  zone.addEventListener('drop', (e) => {
    const files = [...(e.dataTransfer ? e.dataTransfer.files : [])];
    if (files.length) uploadFiles(files);
  });
  // a file dropped next to the zone must not navigate the tab away from the studio
  window.addEventListener('dragover', (e) => e.preventDefault());
  window.addEventListener('drop', (e) => e.preventDefault());
}

function init() {
  $('signin-form').addEventListener('submit', (e) => {
    e.preventDefault();
    const key = $('api-key').value.trim();
    if (key) signIn(key);
  });
  $('sign-out').addEventListener('click', signOut);
  $('choose-files').addEventListener('click', () => $('file-input').click());
  $('file-input').addEventListener('change', (e) => {
    const files = [...e.target.files];
    e.target.value = '';
    if (files.length) uploadFiles(files);
  });
  wireDropzone();
  $('lineup-form').addEventListener('submit', startLineup);
  $('neural-form').addEventListener('submit', startStylization);
  $('set-select').addEventListener('change', updateSliderRanges);
  for (const id of SLIDERS) $(id).addEventListener('input', onSlider);
  $('tune-form').addEventListener('submit', (e) => e.preventDefault());
  $('reset-bands').addEventListener('click', resetBands);
  $('heatmap').addEventListener('change', (e) => {
    viewer.setHeatmap(e.target.checked);
    if (e.target.checked && !viewer.hasSources()) announce('The heat-map appears once the prototypes are loaded.');
  });
  $('refresh-jobs').addEventListener('click', () => refreshJobs().catch((err) => announce(err.message)));
  syncOutputs();
  const key = keyStore.get();
  if (key) signIn(key, { quiet: true });
  else $('api-key').focus();
}

// A read-only hook for tests and debugging: copies and summaries, never the live objects.
Object.defineProperty(window, '__studio', {
  value: Object.freeze({
    members: () => (viewer ? viewer.summary() : []),
    positions: (name) => (viewer ? viewer.positions(name) : null),
    sceneMeshCount: () => {
      let n = 0;
      if (viewer) viewer.scene.traverse((o) => { if (o.isMesh && o.userData.member) n += 1; });
      return n;
    },
    stats: () => ({
      previewRounds: state.preview.rounds,
      previewErrors: state.preview.errors,
      lastPreviewMs: state.preview.lastMs,
      lastServerMs: state.preview.lastServerMs,
      geometryUpdates: viewer ? viewer.updates : 0,
      heatmap: viewer ? viewer.heatmap : false,
      hasSources: viewer ? viewer.hasSources() : false,
      webgl: viewer ? viewer.webgl : null,
      shownJob: state.shown ? state.shown.jobId : null,
      jobs: [...state.jobs.values()].map((e) => ({
        id: e.job.id,
        kind: e.job.kind,
        status: e.job.status,
        lossPoints: e.losses.length, // points of the loss curve drawn now
        liveLossPoints: e.livePoints || 0, // most points drawn while the job was running
        cached: Boolean(e.job.cache_hit),
      })),
      previewBusy: state.preview.busy,
    }),
    weights: () => currentWeights(),
  }),
  writable: false,
  configurable: false,
});

init();
