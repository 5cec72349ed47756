// Showing a fit: the fitted template mesh solid in the 3D view with the original as a
// ghost over it (ghost.js), and the quality report in the Fit panel (fitreport.js). A
// fit comes from a fit job (result.extra: mesh_id, report), from a fitted mesh's record
// (fitted_from, fit_report) or from a line-up's fit stage (result.extra.fit_report); a
// refused fit (fit-quality-too-low) shows its report and reasons, not a generic error.
// A re-fit that did not replace the fit in use (refused, failed, canceled) is shown
// under it ("Last re-fit"), so the report above stays the one of what the view shows.

import { $, announce, bringIntoView, shortId, showProblem } from './dom.js';
import { optionRows } from './fitoptions.js';
import { reportRows } from './fitreport.js';
import { fitKey, fittedVersion, renderFitNote } from './fitstate.js';
import { addOriginal, setInteriorVisible, setOriginalVisible } from './ghost.js';
import { describeJob } from './jobs.js';
import { api, state } from './state.js';

export const FIT_REFUSED = 'fit-quality-too-low';

const glbOf = (id) => api.bytes(`/v1/meshes/${encodeURIComponent(id)}/download`, { format: 'glb' });
const nameOf = (id) => (state.meshes.find((m) => m.id === id) || { name: id }).name;

/** Rows [key, label, text] into a tbody (the report's keys as data-key: the e2e reads them). */
function fillRows(body, rows, passed) {
  body.replaceChildren();
  for (const [key, label, text] of rows) {
    const tr = document.createElement('tr');
    tr.dataset.key = key;
    const th = document.createElement('th');
    th.scope = 'row';
    th.textContent = label;
    const td = document.createElement('td');
    td.textContent = text;
    if (key === 'verdict') td.className = passed ? 'ok' : 'bad';
    tr.append(th, td);
    body.append(tr);
  }
}

function fillReasons(list, reasons) {
  list.replaceChildren(...(reasons || []).map((r) => {
    const li = document.createElement('li');
    li.textContent = r;
    return li;
  }));
  list.hidden = !(reasons || []).length;
}

/**
 * The report into the Fit panel.
 * @param {object} report the fit report
 * @param {{source: string, problem?: object, params?: object|null}} how what the report
 *   belongs to; a refused fit's problem details (shown with the report); the fit job's
 *   params (what it was asked for: template, axes, unit, landmarks) when known
 */
export function showReport(report, { source, problem = null, params = null }) {
  const panel = $('fit-panel');
  panel.hidden = false;
  panel.dataset.verdict = report.passed ? 'passed' : 'refused';
  $('fit-source').textContent = source;
  fillRows($('fit-report-rows'), [...optionRows(params), ...reportRows(report, params)], report.passed);
  fillReasons($('fit-reasons'), report.reasons);
  showProblem($('fit-problem'), problem ? { problem } : null);
  $('show-original').disabled = true; // until a fit's original is in the view (showFit)
  $('show-interior-row').hidden = true; // until it is in the view with interior set aside
  $('use-fit').hidden = true;
}

/**
 * A re-fit that ended without replacing the fit in use: what it was asked, why it ended
 * (a refused fit's problem details, reasons and report), and that the fit in use stays.
 * @param {object} job the ended fit job
 * @param {string} inUseId the fitted mesh that stays in use
 */
export function showAttempt(job, inUseId) {
  $('fit-panel').hidden = false;
  $('fit-attempt').hidden = false;
  const report = (job.error && job.error.report) || null;
  const how = job.error && job.error.code === FIT_REFUSED ? 'refused' : job.status;
  $('fit-attempt').dataset.outcome = how;
  $('fit-attempt-text').textContent = `${describeJob(job)}: ${how}. Line-ups keep the fit in use, `
    + `${shortId(inUseId)}${state.fitShown && state.fitShown.fittedId === inUseId ? ', shown above' : ''}.`;
  showProblem($('fit-attempt-problem'), job.error ? { problem: job.error } : null);
  fillReasons($('fit-attempt-reasons'), report ? report.reasons : []);
  $('fit-attempt-details').hidden = !report;
  if (report) fillRows($('fit-attempt-rows'), [...optionRows(job.params), ...reportRows(report, job.params)], report.passed);
}

export function hideAttempt() {
  $('fit-attempt').hidden = true;
}

/** "Use this fit for line-ups" under a shown fit that is not the one in use. */
export function renderUseFit() {
  const shown = state.fitShown;
  const set = shown ? state.sets.find((s) => s.name === shown.setName) : null;
  const inUse = set ? fittedVersion(shown.originalId, set) : null;
  $('use-fit').hidden = !(shown && set && inUse && inUse.id !== shown.fittedId);
}

function useShownFit() {
  const shown = state.fitShown;
  const set = shown ? state.sets.find((s) => s.name === shown.setName) : null;
  if (!shown || !set) return;
  state.chosenFits.set(fitKey(shown.originalId, set), shown.fittedId);
  renderUseFit();
  renderFitNote();
  announce(`Line-ups now use the fitted mesh ${shortId(shown.fittedId)}.`);
}

/**
 * A successful fit in the view: the fitted mesh (a member: solid, labelled) and the
 * original as a wireframe ghost placed by the report's similarity; the report beside.
 * @param {{originalId: string, fittedId: string, report: object, jobId?: string|null,
 *   params?: object|null, setName?: string|null}} fit params: the fit job's (what it
 *   was asked); setName: the prototype set it was fitted onto
 */
export async function showFit({ originalId, fittedId, report, jobId = null, params = null, setName = null }) {
  const original = nameOf(originalId);
  // a fit job's new mesh may not be in the meshes list yet
  const fittedName = state.meshes.some((m) => m.id === fittedId)
    ? nameOf(fittedId) : (await api.get(`/v1/meshes/${encodeURIComponent(fittedId)}`)).name;
  showReport(report, { source: `${original} → ${fittedName} ${shortId(fittedId)}`, params });
  hideAttempt();
  announce(`Loading the fit of ${original}…`);
  const { buffer } = await glbOf(fittedId);
  const names = await state.viewer.load(buffer);
  state.shown = null; // not a line-up: no live tuning
  state.fitShown = { jobId, originalId, fittedId, setName, original: false };
  renderUseFit();
  $('viewport-empty').hidden = true;
  bringIntoView($('viewer'), $('viewport')); // the Fit button may be far down the page (the options)
  $('viewport').setAttribute('aria-label',
    `3D view of the fit of ${original}: the fitted mesh, the original as a wireframe; arrow keys pan the camera`);
  for (const e of state.jobs.values()) e.el.classList.toggle('current', e.job.id === jobId);
  // the label says what the solid mesh is (the GLB's node name may carry a loader suffix)
  const member = state.viewer.members.get(names[0]);
  if (member) member.label.element.textContent = `fitted: ${fittedName}`;
  $('viewer-caption').textContent = `Fit of ${original}: ${fittedName} (solid, the family's `
    + `connectivity) over the original (orange wireframe), Chamfer ${(100 * report.chamfer).toFixed(3)} %.`
    + (report.interior && report.interior.interior_faces
      ? ` The interior set aside (${report.interior.interior_faces} faces) shows through it in dark grey.` : '');
  const shown = state.fitShown;
  try {
    const orig = await glbOf(originalId);
    const ranges = report.interior ? report.interior.interior_ranges : null;
    const ghost = await addOriginal(state.viewer, orig.buffer, report.transform, original, ranges);
    if (ghost && state.fitShown === shown) {
      shown.original = true;
      setOriginalVisible(state.viewer, $('show-original').checked);
      setInteriorVisible(state.viewer, $('show-interior').checked);
      $('show-interior-row').hidden = !ghost.userData.dimmedFaces;
    }
  } catch (err) {
    announce(`The original could not be shown under the fit: ${err.message}`);
  }
  $('show-original').disabled = false;
  announce(`Showing the fit of ${original}: ${report.passed ? 'passed' : 'refused'}.`);
}

/** The toggle of the original ghost, and "Use this fit". */
export function wireFitView() {
  $('use-fit').addEventListener('click', useShownFit);
  $('show-original').addEventListener('change', (e) => {
    if (state.viewer) setOriginalVisible(state.viewer, e.target.checked);
  });
  $('show-interior').addEventListener('change', (e) => {
    if (state.viewer) setInteriorVisible(state.viewer, e.target.checked);
  });
}
