// Running fits: the Fit button of the line-up form (POST /v1/meshes/{id}/fit, followed
// in the jobs list like every job), the style a line-up gets (the fitted version of a
// "will be fitted" upload: fitted first when there is none, so the designer sees the fit
// before a line-up is spent on it and the line-up's live tuning has a style of the
// set's connectivity), and what a fit job adds to its row (a refused fit's report).

import { $, announce, showProblem } from './dom.js';
import { fitStatus, fittedVersion, renderFitNote, selectedSet, selectedStyle } from './fitstate.js';
import { showFit, showReport } from './fitview.js';
import { describeJob, submitJob } from './jobs.js';
import { refreshMeshes } from './meshes.js';
import { hooks } from './state.js';

const FIT_REFUSED = 'fit-quality-too-low';

/**
 * Submit a fit of a mesh onto a set; resolves with the fitted mesh's id once the job
 * succeeded (null when it failed, was canceled or could not start).
 * @param {object} mesh the original's record
 * @param {object} set the prototype set
 */
export function runFit(mesh, set) {
  return new Promise((resolve) => {
    // the axes and unit are detected from the shape unless the user overrides them
    const body = { prototype_set: set.name, up_axis: $('fit-up').value, unit: $('fit-unit').value };
    submitJob(`/v1/meshes/${encodeURIComponent(mesh.id)}/fit`, body,
      $('lineup-error'), async (job) => {
        const extra = (job.result && job.result.extra) || {};
        if (job.status !== 'succeeded' || !extra.mesh_id) return resolve(null);
        await refreshMeshes().catch(() => {}); // the fitted mesh is a new catalogue mesh
        return resolve(extra.mesh_id);
      }).then((job) => { if (!job) resolve(null); });
  });
}

/**
 * The style id a line-up should get: the picked mesh when it mixes as it is, else its
 * fitted version (fitting it first). null when the fit failed (its report is shown).
 * @param {string} styleId
 */
export async function styleForLineup(styleId) {
  const set = selectedSet();
  const mesh = selectedStyle();
  if (!mesh || mesh.id !== styleId || !set) return styleId;
  const status = fitStatus(mesh, set);
  if (status === 'same') return styleId;
  if (status === 'fitted') {
    const f = fittedVersion(mesh.id, set);
    announce(`The line-up uses the fitted ${f.name}.`);
    return f.id;
  }
  announce(`${mesh.name} has another connectivity than ${set.name}: fitting it first.`);
  return runFit(mesh, set);
}

/** A fit job's result in the view (hooks.openJob of a fit job). */
export async function openFitJob(job) {
  const extra = (job.result && job.result.extra) || {};
  const p = job.params || {};
  await showFit({ originalId: p.mesh_id, fittedId: extra.mesh_id, report: extra.report, jobId: job.id });
}

/** Extra rendering of a fit job's row: a refused fit shows its report in the Fit panel. */
function renderFitJob(entry, prevStatus) {
  const { job } = entry;
  if (job.status !== 'failed' || prevStatus === 'failed' || !job.error) return;
  if (job.error.code === FIT_REFUSED && job.error.report) {
    showReport(job.error.report, { source: `${describeJob(job)}: refused`, problem: job.error });
  }
}

async function onFitButton() {
  showProblem($('lineup-error'), null);
  const mesh = selectedStyle();
  const set = selectedSet();
  if (!mesh || !set) return;
  const f = fittedVersion(mesh.id, set);
  if (f) {
    await showFit({ originalId: mesh.id, fittedId: f.id, report: f.fit_report || {} })
      .catch((err) => announce(`Could not show the fit: ${err.message}`));
    return;
  }
  await runFit(mesh, set);
  renderFitNote();
}

export function wireFit() {
  hooks.renderJob.fit = renderFitJob;
  $('fit-style').addEventListener('click', onFitButton);
  $('set-select').addEventListener('change', renderFitNote);
}
