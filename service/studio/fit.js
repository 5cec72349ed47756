// Running fits: the Fit / Re-fit button of the line-up form with the fit options
// (POST /v1/meshes/{id}/fit, followed in the jobs list like every job, its progress
// under the button), the style a line-up gets (the fitted version of a "will be fitted"
// upload, fitted first when there is none, so the designer sees the fit before a
// line-up is spent on it and the line-up's live tuning has a style of the set's
// connectivity), and what a fit job adds to its row (a refused fit's report).
//
// A re-fit keeps the fit in use (in the view, and for line-ups) until the new one
// succeeded; then the new one replaces it in the view and becomes the one line-ups use
// (state.chosenFits). A refused re-fit leaves both alone and says why in the Fit panel.

import { $, announce, shortId, showProblem } from './dom.js';
import { fitBody, parseLandmarks } from './fitoptions.js';
import {
  fitKey, fitParamsOf, fitStatus, fittedVersion, renderFitNote, selectedSet, selectedStyle,
} from './fitstate.js';
import { FIT_REFUSED, hideAttempt, renderUseFit, showAttempt, showFit, showReport } from './fitview.js';
import { describeJob, submitJob } from './jobs.js';
import { refreshMeshes } from './meshes.js';
import { hooks, state } from './state.js';

/**
 * The fit options of the form as a request body; null (and the message shown by the
 * field) when the landmarks do not parse.
 * @param {object} set the prototype set
 */
function readFitOptions(set) {
  // "" is the default: no template in the request, the API takes the set's first member
  const template = $('fit-template').value;
  const used = template || ((set.members || [])[0] || {}).name || '';
  const member = (set.members || []).find((m) => m.name === used);
  const rec = member ? state.meshes.find((m) => m.id === member.mesh_id) : null;
  const field = $('fit-landmarks');
  const { landmarks, error } = parseLandmarks(field.value, rec ? rec.n_vertices : null);
  field.setAttribute('aria-invalid', String(Boolean(error)));
  if (error) {
    showProblem($('fit-options-error'), { problem: { title: 'Fit options', detail: error, code: 'invalid-landmarks' } });
    field.focus();
    announce(error);
    return null;
  }
  showProblem($('fit-options-error'), null);
  return fitBody({
    set: set.name,
    template,
    up: $('fit-up').value,
    forward: $('fit-forward').value,
    unit: $('fit-unit').value,
    landmarks,
  });
}

/** The running fit's progress under the Fit button (the job's progress and stage). */
function renderFitProgress(job) {
  const attempt = state.fitAttempt;
  if (!attempt || attempt.jobId !== job.id) return;
  const v = job.status === 'succeeded' ? 1 : Number(job.progress || 0);
  $('fit-progress-row').hidden = false;
  $('fit-progress').value = v;
  const keep = attempt.previousId ? ` The fit in use (${shortId(attempt.previousId)}) stays until this one succeeds.` : '';
  $('fit-progress-text').textContent = `${describeJob(job)}: ${job.stage || job.status} · ${Math.round(100 * v)} %.${keep}`;
  if (!attempt.progress.includes(v)) attempt.progress.push(v);
}

/**
 * Submit a fit of a mesh onto a set with the form's options; resolves with the fitted
 * mesh's id once the job succeeded (null when it was refused, failed, was canceled or
 * could not start; its report / problem is shown).
 * @param {object} mesh the original's record
 * @param {object} set the prototype set
 * @param {HTMLElement} [errorEl] where a refused submission's problem goes
 */
export function runFit(mesh, set, errorEl = $('fit-error')) {
  if (state.fitAttempt) {
    announce('A fit is running: wait for it to end (its progress is under the Fit button).');
    return Promise.resolve(null);
  }
  const body = readFitOptions(set);
  if (!body) return Promise.resolve(null);
  const key = fitKey(mesh.id, set);
  const previous = fittedVersion(mesh.id, set);
  const attempt = {
    jobId: null, key, meshId: mesh.id, setName: set.name, previousId: previous ? previous.id : null, progress: [],
  };
  let settle;
  attempt.done = new Promise((resolve) => { settle = resolve; });
  state.fitAttempt = attempt;
  hideAttempt();
  renderFitNote();

  const end = async (job) => {
    if (state.fitAttempt === attempt) state.fitAttempt = null;
    $('fit-progress-row').hidden = true;
    const extra = (job && job.result && job.result.extra) || {};
    const ok = Boolean(job && job.status === 'succeeded' && extra.mesh_id);
    const refused = Boolean(job && job.error && job.error.code === FIT_REFUSED);
    const outcome = ok ? 'succeeded' : refused ? 'refused' : job ? job.status : 'not started';
    const { done: _done, ...copy } = attempt;
    state.lastFitAttempt = { ...copy, status: job ? job.status : null, outcome, fittedId: ok ? extra.mesh_id : null };
    if (job) state.fitOutcomes.set(key, outcome);
    if (ok) {
      await refreshMeshes().catch(() => {}); // the fitted mesh is a new catalogue mesh
      state.chosenFits.set(key, extra.mesh_id); // line-ups use this one from now on
      hideAttempt();
      renderUseFit();
      announce(attempt.previousId === extra.mesh_id
        ? `Re-fit done: these options give the same fitted mesh as the fit in use (${shortId(extra.mesh_id)}).`
        : `Fit done: line-ups of ${mesh.name} now use the fitted mesh ${shortId(extra.mesh_id)}.`);
    } else if (job && attempt.previousId) {
      // the fit in use stays (view, report, line-ups); the attempt says why it did not
      showAttempt(job, attempt.previousId);
    } else if (job && refused && job.error.report) {
      showReport(job.error.report, { source: `${describeJob(job)}: refused`, problem: job.error, params: job.params });
    } else if (job && job.error) {
      showProblem(errorEl, { problem: job.error });
    }
    renderFitNote();
    settle(ok ? extra.mesh_id : null);
  };
  submitJob(`/v1/meshes/${encodeURIComponent(mesh.id)}/fit`, body, errorEl, end).then((job) => {
    if (!job) {
      end(null);
    } else if (state.fitAttempt === attempt && !attempt.jobId) {
      attempt.jobId = job.id;
      renderFitProgress(job);
    }
  });
  return attempt.done;
}

/**
 * The style id a line-up should get: the picked mesh when it mixes as it is, else its
 * fitted version in use (fitting it first). null when the fit failed (its report is shown).
 * @param {string} styleId
 */
export async function styleForLineup(styleId) {
  const set = selectedSet();
  const mesh = selectedStyle();
  if (!mesh || mesh.id !== styleId || !set) return styleId;
  const running = state.fitAttempt;
  if (running && running.key === fitKey(mesh.id, set)) {
    announce(`A fit of ${mesh.name} is running: the line-up starts when it has ended.`);
    await running.done; // then the fit in use, new or kept
  }
  const status = fitStatus(mesh, set);
  if (status === 'same') return styleId;
  if (status === 'fitted') {
    const f = fittedVersion(mesh.id, set);
    announce(`The line-up uses the fitted ${f.name} (${shortId(f.id)}).`);
    return f.id;
  }
  announce(`${mesh.name} has another connectivity than ${set.name}: fitting it first.`);
  return runFit(mesh, set, $('lineup-error'));
}

/** A fit job's result in the view (hooks.openJob of a fit job). */
export async function openFitJob(job) {
  const extra = (job.result && job.result.extra) || {};
  const p = job.params || {};
  await showFit({
    originalId: p.mesh_id, fittedId: extra.mesh_id, report: extra.report, jobId: job.id,
    params: p, setName: p.prototype_set || 'builtin',
  });
}

/**
 * Extra rendering of a fit job's row: the running fit's progress under the Fit button;
 * a refused fit that is not this tab's attempt (one listed at sign-in) shows its report
 * in the Fit panel (an attempt's end is shown by runFit, which knows what it replaces).
 */
function renderFitJob(entry, prevStatus) {
  const { job } = entry;
  if (state.fitAttempt && state.fitAttempt.jobId === job.id) {
    renderFitProgress(job);
    return;
  }
  if (job.status !== 'failed' || prevStatus === 'failed' || !job.error) return;
  if (job.error.code === FIT_REFUSED && job.error.report) {
    showReport(job.error.report, { source: `${describeJob(job)}: refused`, problem: job.error, params: job.params });
  }
}

async function onFitButton() {
  if (state.fitAttempt) {
    announce('A fit is running: wait for it to end (its progress is under the Fit button).');
    return;
  }
  showProblem($('fit-error'), null);
  const mesh = selectedStyle();
  const set = selectedSet();
  if (!mesh || !set) return;
  await runFit(mesh, set);
}

async function onShowFit() {
  const mesh = selectedStyle();
  const set = selectedSet();
  const f = mesh && set ? fittedVersion(mesh.id, set) : null;
  if (!f) return;
  await showFit({
    originalId: mesh.id, fittedId: f.id, report: f.fit_report || {}, params: fitParamsOf(f.id), setName: set.name,
  }).catch((err) => announce(`Could not show the fit: ${err.message}`));
}

export function wireFit() {
  hooks.renderJob.fit = renderFitJob;
  $('fit-style').addEventListener('click', onFitButton);
  $('show-fit').addEventListener('click', onShowFit);
  $('set-select').addEventListener('change', renderFitNote);
  $('fit-landmarks').addEventListener('input', () => {
    $('fit-landmarks').setAttribute('aria-invalid', 'false');
    showProblem($('fit-options-error'), null);
  });
}
