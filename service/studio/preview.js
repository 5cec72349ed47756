// Live band tuning: the sliders (content cut-off, style band, ramp, style gain) and the
// re-mix of every shown member through POST /v1/preview, written into the view's vertex
// buffers in place; the heat-map toggle; getting the bases ready that the sliders reach.

import { ApiError } from './api.js';
import { bandsNote, clampedNote, defaultPositions, positionsOf, weightsOf } from './bands.js';
import { $, announce, showProblem } from './dom.js';
import { ensurePolling, renderJob } from './jobs.js';
import { api, state } from './state.js';

/** Minimum time between two preview rounds: throttles a fast drag without lagging it. */
const PREVIEW_MIN_INTERVAL_MS = 60;

const SLIDERS = ['content-cut', 'style-lo', 'style-hi', 'ramp', 'style-gain'];

/** Fit the sliders to the cached bases of a prototype set (null: the server's default). */
export function updateSliderRanges(set) {
  // The sliders reach as far as the cached bases do (the set's basis k): a live re-mix
  // needs max(content cut-off, style band start, finite style band end) modes.
  const k = (set && set.basis_k) || 100;
  // the defaults stay the defaults of the new reach (not the old split, silently "tuned")
  const wasDefault = $('lineup-bands').dataset.bands === 'default';
  state.basisK = k;
  const hi = $('style-hi');
  const hiWasTop = hi.value === hi.max;
  for (const id of ['content-cut', 'style-lo']) $(id).max = String(k);
  hi.max = String(k + 1); // the last step means "to the top of the spectrum"
  if (hiWasTop) hi.value = hi.max;
  $('ramp').max = String(Math.max(1, Math.floor(k / 2)));
  if (wasDefault) setPositions(defaultPositions(k));
  syncOutputs();
}

function styleTop() {
  const hi = $('style-hi');
  return hi.value === hi.max;
}

export function syncOutputs() {
  $('content-cut-out').value = $('content-cut').value;
  $('style-lo-out').value = $('style-lo').value;
  const hi = $('style-hi');
  $('style-hi-out').value = styleTop() ? 'top' : hi.value;
  hi.setAttribute('aria-valuetext', styleTop() ? 'top of the spectrum' : hi.value);
  $('ramp-out').value = $('ramp').value;
  $('style-gain-out').value = Number($('style-gain').value).toFixed(2);
  renderBandsNote();
}

/** The sliders' positions (bands.js); styleHi null = the top of the spectrum. */
function positions() {
  return {
    contentCut: Number($('content-cut').value),
    styleLo: Number($('style-lo').value),
    styleHi: styleTop() ? null : Number($('style-hi').value),
    ramp: Number($('ramp').value),
    styleGain: Number($('style-gain').value),
  };
}

function setPositions(pos) {
  $('content-cut').value = String(pos.contentCut);
  $('style-lo').value = String(pos.styleLo);
  $('style-hi').value = pos.styleHi === null ? $('style-hi').max : String(pos.styleHi);
  $('ramp').value = String(pos.ramp);
  $('style-gain').value = String(pos.styleGain);
}

/** The MixWeights of the sliders: what Start line-up sends (and what a preview mixes). */
export function currentWeights() {
  return weightsOf(positions());
}

/**
 * The line-up form's note on the bands Start line-up will send: the defaults, the
 * bands of the line-up opened last, or "your tuned bands", with Reset to defaults.
 */
export function renderBandsNote() {
  const note = bandsNote(positions(), state.basisK, state.bandsFrom);
  const box = $('lineup-bands');
  box.dataset.bands = note.state;
  $('lineup-bands-text').textContent = note.text;
  $('bands-default').hidden = note.state === 'default';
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
  state.bandsFrom = null; // the user's own bands from now on
  $('bands-inexact').hidden = true;
  syncOutputs();
  schedulePreview();
}

/** The defaults (the paper's split within the set's k) on the sliders, and the view re-mixed. */
export function resetBands() {
  state.bandsFrom = null;
  $('bands-inexact').hidden = true;
  setPositions(defaultPositions(state.basisK));
  syncOutputs();
  schedulePreview();
}

/**
 * A new style mesh starts from the default bands: the ones tuned for another style are
 * not carried over into its line-up without a word.
 */
export function bandsForNewStyle() {
  if ($('lineup-bands').dataset.bands === 'default') return;
  resetBands();
  announce('Another style mesh: the bands are back to the defaults.');
}

/**
 * The bands a shown line-up was made with (its params.weights) on the sliders, so they
 * show what the view shows (after a reload too); no re-mix, the view is that job's GLB.
 * Bands the sliders cannot hold are said in the tuning panel.
 * @param {object} job a line-up job
 * @param {string} label how the form's note names it
 */
export function bandsFromJob(job, label) {
  const { pos, exact, why } = positionsOf((job.params || {}).weights, state.basisK);
  setPositions(pos);
  state.bandsFrom = { jobId: job.id, label };
  syncOutputs();
  const off = $('bands-inexact');
  const clamped = clampedNote(job); // the server's word on bands past the spectrum
  off.hidden = exact && !clamped;
  off.textContent = [exact ? '' : `The shown line-up used bands the sliders cannot show exactly (${why.join('; ')}); `
    + 'they are at the nearest positions, and a move re-mixes with what they show.', clamped]
    .filter(Boolean).join(' ');
}

export function setTuningEnabled(on) {
  for (const id of ['heatmap', 'reset-bands']) $(id).disabled = !on;
}

export function schedulePreview() {
  const p = state.preview;
  if (!state.shown || !state.shown.ready) {
    p.dirty = Boolean(state.shown); // run once the bases are ready
    return;
  }
  if (p.busy) {
    p.dirty = true; // coalesce: one more round after the one in flight, with fresh values
    return;
  }
  const wait = Math.max(0, p.lastRoundAt + PREVIEW_MIN_INTERVAL_MS - performance.now());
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
  p.lastRoundAt = performance.now();
  const weights = currentWeights();
  const t0 = performance.now();
  try {
    const answers = await Promise.all(
      shown.members.map((m) =>
        api.post('/v1/preview', { content: m.meshId, style: shown.style, method: shown.method, weights }),
      ),
    );
    if (state.shown !== shown) return; // another line-up was opened meanwhile
    answers.forEach((a, i) => state.viewer.setPositions(shown.members[i].name, decodeFloat32(a.positions)));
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

export function caption() {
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

/**
 * Live tuning needs the style car's eigenbasis with as many modes as the sliders reach
 * (the prototypes' come from their prototype set). A line-up computes only what its own
 * bands need, so ask for the rest once: POST /v1/meshes/{id}/basis is answered from the
 * cache when it is there already.
 */
export async function prepareTuning(shown) {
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
  let missing = null;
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
    missing = err.problem;
  }
  try {
    // the basis job the 409 names: its mesh, and its exact request (a large family's
    // mesh says which level: "fine" for a band to the top)
    const target = missing.mesh_id || shown.style;
    const request = missing.basis_request || { k };
    const job = await api.post(`/v1/meshes/${encodeURIComponent(target)}/basis`, request);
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
export async function loadSources(shown) {
  await Promise.all(shown.members.map(async (m) => {
    try {
      const { buffer } = await api.bytes(`/v1/meshes/${encodeURIComponent(m.meshId)}/download`, { format: 'glb' });
      const xyz = await state.viewer.constructor.firstPositions(buffer);
      if (state.shown === shown) state.viewer.setSource(m.name, xyz);
    } catch (err) {
      console.warn(`no prototype for ${m.name}: ${err.message}`);
    }
  }));
}

/** The API's positions: base64 of little-endian float32 xyz triples. */
function decodeFloat32(b64) {
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  // little-endian float32, as the API documents; every browser three.js runs on is LE
  return new Float32Array(bytes.buffer);
}

/** The sliders, Reset and the heat-map toggle. */
export function wirePreview() {
  for (const id of SLIDERS) $(id).addEventListener('input', onSlider);
  $('tune-form').addEventListener('submit', (e) => e.preventDefault());
  $('reset-bands').addEventListener('click', resetBands);
  $('bands-default').addEventListener('click', () => {
    resetBands();
    announce('The bands are back to the defaults.');
  });
  $('heatmap').addEventListener('change', (e) => {
    state.viewer.setHeatmap(e.target.checked);
    if (e.target.checked && !state.viewer.hasSources()) announce('The heat-map appears once the prototypes are loaded.');
  });
  syncOutputs();
}
