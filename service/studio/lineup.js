// The line-up panel: the prototype sets and the state of their bases, Start line-up, and
// opening a finished job (line-up, stylization, mix) in the 3D view, after which a
// spectral line-up gets live tuning (preview.js).

import { itemsOf, keyStore } from './api.js';
import { $, announce, bringIntoView, option, shortId, showProblem } from './dom.js';
import { openFitJob, styleForLineup } from './fit.js';
import { renderFitNote } from './fitstate.js';
import { showReport } from './fitview.js';
import { describeJob, submitJob } from './jobs.js';
import { metricsLine } from './neural.js';
import {
  bandsForNewStyle, bandsFromJob, caption, currentWeights, loadSources, prepareTuning, setTuningEnabled,
  updateSliderRanges,
} from './preview.js';
import { api, state } from './state.js';

const BASES_PENDING = new Set(['pending', 'queued', 'running']);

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
export async function refreshSets() {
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
  updateSliderRanges(currentSet());
  renderFitNote();
  stopSetsRefresh();
  if (state.sets.some((x) => BASES_PENDING.has(x.basis_status)) && keyStore.get()) {
    state.setsTimer = setTimeout(() => refreshSets().catch(() => {}), 2000);
  }
}

function currentSet() {
  return state.sets.find((s) => s.name === $('set-select').value) || null;
}

export function stopSetsRefresh() {
  clearTimeout(state.setsTimer);
  state.setsTimer = null;
}

async function startLineup(ev) {
  ev.preventDefault();
  const picked = $('style-select').value;
  if (!picked) {
    showProblem($('lineup-error'), { problem: { title: 'No style mesh', detail: 'upload or pick a style mesh first' } });
    return;
  }
  // another connectivity than the set's: the fitted version (fitted first if need be)
  const style = await styleForLineup(picked);
  if (!style) {
    announce('No line-up: the style could not be fitted (see the Fit panel and the jobs list).');
    return;
  }
  await submitJob('/v1/lineups', {
    style,
    prototype_set: $('set-select').value || undefined,
    method: $('method-select').value,
    route: $('route-select').value,
    weights: currentWeights(), // what the form's bands note says
  }, $('lineup-error'));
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

export async function openJob(id) {
  const entry = state.jobs.get(id);
  if (!entry || !entry.job.result || !entry.job.result.glb) return;
  const job = entry.job;
  if (job.kind === 'fit') {
    await openFitJob(job).catch((err) => announce(`Could not show the fit: ${err.message}`));
    return;
  }
  announce(`Loading ${describeJob(job)}…`);
  try {
    // the set's basis k is known once its bases are computed (often by this very job)
    await refreshSets().catch(() => {});
    const { buffer } = await api.bytes(job.result.glb);
    const names = await state.viewer.load(buffer);
    state.fitShown = null;
    $('show-original').disabled = true; // no fit in the view any more
    $('show-interior-row').hidden = true;
    $('use-fit').hidden = true;
    $('viewport-empty').hidden = true;
    bringIntoView($('viewer'), $('viewport')); // Start line-up or View may be far down the page
    $('viewport').setAttribute('aria-label',
      `3D view of ${describeJob(job)}: ${names.join(', ')}; arrow keys pan the camera`);
    for (const e of state.jobs.values()) e.el.classList.toggle('current', e.job.id === id);
    const members = lineupMembers(job, names);
    const method = (job.params || {}).method || 'spectral';
    const spectral = job.kind === 'lineup' && method !== 'mean' && members.every((m) => m.meshId);
    state.shown = spectral
      ? { jobId: id, style: job.params.style_mesh, method, members, ready: false }
      : null;
    // the sliders show the bands this line-up was made with (read back from the job)
    if (spectral) bandsFromJob(job, `the shown line-up (${shortId(id)})`);
    state.preview.rounds = 0;
    state.preview.dirty = false;
    setTuningEnabled(false);
    $('heatmap').checked = false;
    const fitReport = ((job.result || {}).extra || {}).fit_report;
    if (fitReport) showReport(fitReport, { source: `the fit stage of ${describeJob(job)}` });
    const styleId = job.kind === 'lineup' ? (job.params || {}).style_mesh : null;
    if (styleId) showStyle(styleId); // beside its family; in the background
    if (state.shown) {
      caption();
      loadSources(state.shown); // for the heat-map; in the background
      prepareTuning(state.shown);
    } else if (job.kind === 'stylization') {
      showOverOriginal(job, names);
    } else {
      $('viewer-caption').textContent = `${names.length} member${names.length === 1 ? '' : 's'}: ${names.join(', ')}.`;
    }
    announce(`Showing ${describeJob(job)}: ${names.length} members (${names.join(', ')}).`);
  } catch (err) {
    announce(`Could not show the result: ${err.message}`);
  }
}

/**
 * A stylization's result over its original: the content mesh (same vertices, same
 * order) as a wireframe on each member, and the member's metrics in the caption.
 */
function showOverOriginal(job, names) {
  const p = job.params || {};
  const ids = Object.entries(p.content_meshes || {});
  const metrics = (job.result && job.result.metrics) || {};
  const pairs = names.map((name, i) => {
    // a single result GLB names its node after the mesh, a line-up after the member
    const hit = ids.find(([n]) => n === name) || (names.length === 1 ? ids[0] : ids[i]);
    return { name, meshId: hit ? hit[1] : null, key: hit ? hit[0] : name };
  });
  const lines = pairs.map((x) => `${x.name}: ${metricsLine(metrics[x.key])}`);
  const how = p.method === 'cubic' ? 'cubic stylization' : `neural (${p.preset || 'balanced'})`;
  $('viewer-caption').textContent = `${how}, over the original (wireframe). ${lines.join('; ')}`;
  for (const x of pairs) {
    if (!x.meshId) continue;
    api.bytes(`/v1/meshes/${encodeURIComponent(x.meshId)}/download`, { format: 'glb' })
      .then(({ buffer }) => state.viewer.constructor.firstPositions(buffer))
      .then((xyz) => {
        state.viewer.setGhost(x.name, xyz);
        state.viewer.setSource(x.name, xyz); // the heat-map shows how far each vertex moved
      })
      .catch((err) => console.warn(`no original for ${x.name}: ${err.message}`));
  }
}

async function showStyle(meshId) {
  try {
    const { buffer } = await api.bytes(`/v1/meshes/${encodeURIComponent(meshId)}/download`,
      { format: 'glb' });
    const m = state.meshes.find((x) => x.id === meshId);
    await state.viewer.addStyle(buffer, m ? m.name : shortId(meshId));
  } catch (err) {
    announce(`The style car could not be shown beside the line-up: ${err.message}`);
  }
}

/** Start line-up, and the sliders' reach following the selected prototype set. */
export function wireLineup() {
  $('lineup-form').addEventListener('submit', startLineup);
  $('set-select').addEventListener('change', () => updateSliderRanges(currentSet()));
  $('style-select').addEventListener('change', bandsForNewStyle);
}
