// Whether a mesh mixes with the selected prototype set as it is, "will be fitted" first
// (another connectivity: docs/fit.md), or already has a fitted version, read from what
// the API says of both: the mesh record's topology_id against the set's, and the
// records of fitted meshes (fitted_from = the original's id). Also writes that state
// into the note under the style select. Reads state.js only; no requests.

import { $, shortId } from './dom.js';
import { state } from './state.js';

/** The prototype set picked in the line-up form (null before the sets are loaded). */
export function selectedSet() {
  return state.sets.find((s) => s.name === $('set-select').value) || null;
}

/**
 * The newest fitted version of a mesh that mixes with the set (same topology id), or null.
 * @param {string} meshId the original's id
 * @param {object|null} set
 */
export function fittedVersion(meshId, set) {
  if (!set) return null;
  const hits = state.meshes.filter((m) => m.fitted_from === meshId && m.topology_id === set.topology_id);
  hits.sort((a, b) => String(b.created_at).localeCompare(String(a.created_at)));
  return hits[0] || null;
}

/**
 * 'same' (mixes as it is), 'will-be-fitted' (another connectivity, no fit yet), 'fitted'
 * (another connectivity, a fitted version exists), or 'unknown' (no set loaded yet).
 * @param {object} mesh a mesh record
 * @param {object|null} set
 */
export function fitStatus(mesh, set) {
  if (!mesh || !set) return 'unknown';
  if (mesh.topology_id === set.topology_id) return 'same';
  return fittedVersion(mesh.id, set) ? 'fitted' : 'will-be-fitted';
}

/** The style mesh picked in the line-up form. */
export function selectedStyle() {
  return state.meshes.find((m) => m.id === $('style-select').value) || null;
}

/**
 * The note under the style select and the Fit button: what a line-up will do with the
 * picked style. Called whenever the meshes, the sets or either select change.
 */
export function renderFitNote() {
  const note = $('style-fit');
  const btn = $('fit-style');
  const mesh = selectedStyle();
  const set = selectedSet();
  const status = fitStatus(mesh, set);
  note.dataset.fit = status;
  btn.hidden = status === 'same' || status === 'unknown';
  // the frame overrides matter when the detection got it wrong (a refused fit says so)
  $('fit-options').hidden = status !== 'will-be-fitted';
  if (status === 'same') {
    note.textContent = `Same connectivity as ${set.name}: mixes as it is.`;
  } else if (status === 'will-be-fitted') {
    note.textContent = `Will be fitted: ${mesh.name} has another connectivity than ${set.name} `
      + `(topology ${shortId(mesh.topology_id)}, the set's ${shortId(set.topology_id)}). `
      + 'Fit it to check the fit and its report first; Start line-up fits it if you do not.';
    btn.textContent = `Fit onto ${set.name}`;
  } else if (status === 'fitted') {
    const f = fittedVersion(mesh.id, set);
    const r = f.fit_report || {};
    const chamfer = r.chamfer !== undefined ? `, Chamfer ${(100 * r.chamfer).toFixed(3)} %` : '';
    note.textContent = `Fitted: the line-up uses ${f.name} (${set.name}'s connectivity${chamfer}).`;
    btn.textContent = 'Show the fit';
  } else {
    note.textContent = '';
  }
  // the meshes table marks the rows the same way
  for (const tr of document.querySelectorAll('#mesh-rows tr[data-mesh-id]')) {
    const m = state.meshes.find((x) => x.id === tr.dataset.meshId);
    const tag = tr.querySelector('.fit-tag');
    if (!tag || !m) continue;
    const s = m.fitted_from ? 'fitted-mesh' : fitStatus(m, set);
    tag.dataset.fit = s;
    tag.textContent = { 'will-be-fitted': 'will be fitted', fitted: 'fitted', 'fitted-mesh': 'fit result' }[s] || '';
    tag.hidden = !tag.textContent;
  }
}
