// Whether a mesh mixes with the selected prototype set as it is, "will be fitted" first
// (another connectivity: docs/fit.md), or already has a fitted version, read from what
// the API says of both: the mesh record's topology_id against the set's, and the
// records of fitted meshes (fitted_from = the original's id). Also writes that state
// into the note under the style select, the Fit / Re-fit buttons and the fit options'
// template select. Reads state.js only; no requests.

import { $, option, shortId } from './dom.js';
import { optionsLabel } from './fitoptions.js';
import { state } from './state.js';

/** The prototype set picked in the line-up form (null before the sets are loaded). */
export function selectedSet() {
  return state.sets.find((s) => s.name === $('set-select').value) || null;
}

/** The key of state.chosenFits / fitOutcomes: one original on one set. */
export const fitKey = (meshId, set) => `${meshId} ${set.name}`;

/**
 * The fitted version of a mesh a line-up uses with the set: the one chosen in this tab
 * (the last fit that succeeded, state.chosenFits) while it is in the catalogue, else the
 * newest fitted mesh of the original with the set's connectivity; null when none.
 * @param {string} meshId the original's id
 * @param {object|null} set
 */
export function fittedVersion(meshId, set) {
  if (!set) return null;
  const fits = (m) => m.fitted_from === meshId && m.topology_id === set.topology_id;
  const chosen = state.meshes.find((m) => m.id === state.chosenFits.get(fitKey(meshId, set)));
  if (chosen && fits(chosen)) return chosen;
  const hits = state.meshes.filter(fits);
  hits.sort((a, b) => String(b.created_at).localeCompare(String(a.created_at)));
  return hits[0] || null;
}

/**
 * The params of the newest succeeded fit job (of this tab's jobs list) that made a
 * fitted mesh: what it was asked for (template, axes, unit, landmarks); null if unknown.
 * @param {string} fittedId
 */
export function fitParamsOf(fittedId) {
  let best = null;
  for (const { job } of state.jobs.values()) {
    const extra = (job.result && job.result.extra) || {};
    if (job.kind !== 'fit' || job.status !== 'succeeded' || extra.mesh_id !== fittedId) continue;
    if (!best || String(job.created_at) > String(best.created_at)) best = job;
  }
  return best ? best.params || null : null;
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
 * The template select, by the API's rule (FitCreate.template): first "the default", the
 * value "" (no template in the request: the API takes the set's first member, named in
 * the option), then the set's other members, each asked for by name. The default stays
 * selected unless the user picked another member of the same set.
 * @param {object|null} set
 */
function renderTemplates(set) {
  const sel = $('fit-template');
  const names = set ? (set.members || []).map((m) => m.name) : [];
  if (sel.dataset.set === (set ? set.name : '') && sel.options.length === names.length) return;
  const keep = sel.value;
  sel.replaceChildren(...names.map((n, i) => (i
    ? option(n, n)
    : option('', `${n} (default)`))));
  sel.dataset.set = set ? set.name : '';
  if (names.slice(1).includes(keep)) sel.value = keep;
}

/**
 * The note under the style select, the Fit / Re-fit and Show the fit buttons and the fit
 * options: what a line-up will do with the picked style. Called whenever the meshes, the
 * sets, either select or a fit's outcome change.
 */
export function renderFitNote() {
  const note = $('style-fit');
  const btn = $('fit-style');
  const mesh = selectedStyle();
  const set = selectedSet();
  const status = fitStatus(mesh, set);
  note.dataset.fit = status;
  const fitting = status === 'will-be-fitted' || status === 'fitted';
  btn.hidden = !fitting;
  $('show-fit').hidden = status !== 'fitted';
  // the options matter when the detection got it wrong (a refused fit says so) and for
  // a re-fit with another template member, frame or landmarks
  $('fit-options').hidden = !fitting;
  renderTemplates(set);
  const outcome = mesh && set ? state.fitOutcomes.get(fitKey(mesh.id, set)) : undefined;
  // aria-disabled, not disabled: a disabled button drops the keyboard focus
  const busy = Boolean(state.fitAttempt);
  btn.setAttribute('aria-disabled', String(busy));
  delete note.dataset.fittedId;
  if (status === 'same') {
    note.textContent = `Same connectivity as ${set.name}: mixes as it is.`;
  } else if (status === 'will-be-fitted') {
    const how = { refused: 'was refused', canceled: 'was canceled' }[outcome] || outcome;
    const refused = outcome && outcome !== 'succeeded'
      ? ` The last fit ${how}: change the options and fit again.`
      : ' Fit it to check the fit and its report first; Start line-up fits it if you do not.';
    note.textContent = `Will be fitted: ${mesh.name} has another connectivity than ${set.name} `
      + `(topology ${shortId(mesh.topology_id)}, the set's ${shortId(set.topology_id)}).${refused}`;
    btn.textContent = outcome ? 'Re-fit with these options' : `Fit onto ${set.name}`;
  } else if (status === 'fitted') {
    const f = fittedVersion(mesh.id, set);
    const r = f.fit_report || {};
    const asked = optionsLabel(fitParamsOf(f.id));
    const chamfer = r.chamfer !== undefined ? `, Chamfer ${(100 * r.chamfer).toFixed(3)} %` : '';
    note.textContent = `Fitted: the line-up uses ${f.name} ${shortId(f.id)} (${set.name}'s connectivity`
      + `${asked ? `; ${asked}` : ''}${chamfer}).`;
    note.dataset.fittedId = f.id;
    btn.textContent = 'Re-fit with these options';
  } else {
    note.textContent = '';
  }
  if (busy) btn.textContent = 'Fitting…';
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
