// Showing a fit: the fitted template mesh solid in the 3D view with the original as a
// ghost over it (ghost.js), and the quality report in the Fit panel (fitreport.js). A
// fit comes from a fit job (result.extra: mesh_id, report), from a fitted mesh's record
// (fitted_from, fit_report) or from a line-up's fit stage (result.extra.fit_report); a
// refused fit (fit-quality-too-low) shows its report and reasons, not a generic error.

import { $, announce, showProblem } from './dom.js';
import { reportRows } from './fitreport.js';
import { addOriginal, setOriginalVisible } from './ghost.js';
import { api, state } from './state.js';

const glbOf = (id) => api.bytes(`/v1/meshes/${encodeURIComponent(id)}/download`, { format: 'glb' });
const nameOf = (id) => (state.meshes.find((m) => m.id === id) || { name: id }).name;

/**
 * The report into the Fit panel.
 * @param {object} report the fit report
 * @param {{source: string, problem?: object}} how what the report belongs to; a refused
 *   fit's problem details (shown with the report)
 */
export function showReport(report, { source, problem = null }) {
  const panel = $('fit-panel');
  panel.hidden = false;
  panel.dataset.verdict = report.passed ? 'passed' : 'refused';
  $('fit-source').textContent = source;
  const body = $('fit-report-rows');
  body.replaceChildren();
  for (const [key, label, text] of reportRows(report)) {
    const tr = document.createElement('tr');
    tr.dataset.key = key;
    const th = document.createElement('th');
    th.scope = 'row';
    th.textContent = label;
    const td = document.createElement('td');
    td.textContent = text;
    if (key === 'verdict') td.className = report.passed ? 'ok' : 'bad';
    tr.append(th, td);
    body.append(tr);
  }
  const reasons = $('fit-reasons');
  reasons.replaceChildren(...(report.reasons || []).map((r) => {
    const li = document.createElement('li');
    li.textContent = r;
    return li;
  }));
  reasons.hidden = !(report.reasons || []).length;
  showProblem($('fit-problem'), problem ? { problem } : null);
  $('show-original').disabled = true; // until a fit's original is in the view (showFit)
}

/**
 * A successful fit in the view: the fitted mesh (a member: solid, labelled) and the
 * original as a wireframe ghost placed by the report's similarity; the report beside.
 * @param {{originalId: string, fittedId: string, report: object, jobId?: string|null}} fit
 */
export async function showFit({ originalId, fittedId, report, jobId = null }) {
  const original = nameOf(originalId);
  // a fit job's new mesh may not be in the meshes list yet
  const fittedName = state.meshes.some((m) => m.id === fittedId)
    ? nameOf(fittedId) : (await api.get(`/v1/meshes/${encodeURIComponent(fittedId)}`)).name;
  showReport(report, { source: `${original} → ${fittedName}` });
  announce(`Loading the fit of ${original}…`);
  const { buffer } = await glbOf(fittedId);
  const names = await state.viewer.load(buffer);
  state.shown = null; // not a line-up: no live tuning
  state.fitShown = { jobId, originalId, fittedId, original: false };
  $('viewport-empty').hidden = true;
  $('viewport').setAttribute('aria-label',
    `3D view of the fit of ${original}: the fitted mesh, the original as a wireframe; arrow keys pan the camera`);
  for (const e of state.jobs.values()) e.el.classList.toggle('current', e.job.id === jobId);
  // the label says what the solid mesh is (the GLB's node name may carry a loader suffix)
  const member = state.viewer.members.get(names[0]);
  if (member) member.label.element.textContent = `fitted: ${fittedName}`;
  $('viewer-caption').textContent = `Fit of ${original}: ${fittedName} (solid, the family's `
    + `connectivity) over the original (orange wireframe), Chamfer ${(100 * report.chamfer).toFixed(3)} %.`;
  const shown = state.fitShown;
  try {
    const orig = await glbOf(originalId);
    const ghost = await addOriginal(state.viewer, orig.buffer, report.transform, original);
    if (ghost && state.fitShown === shown) {
      shown.original = true;
      setOriginalVisible(state.viewer, $('show-original').checked);
    }
  } catch (err) {
    announce(`The original could not be shown under the fit: ${err.message}`);
  }
  $('show-original').disabled = false;
  announce(`Showing the fit of ${original}: ${report.passed ? 'passed' : 'refused'}.`);
}

/** The toggle of the original ghost. */
export function wireFitView() {
  $('show-original').addEventListener('change', (e) => {
    if (state.viewer) setOriginalVisible(state.viewer, e.target.checked);
  });
}
