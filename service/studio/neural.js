// The neural stylization panel: the form (content mesh, style, layer, iterations, working
// faces, λs, λr) and, in the stylization's row of the jobs list, its loss curve, drawn
// from the job's live `info` while it runs and from losses.json once it has succeeded.

import { $ } from './dom.js';
import { TERMINAL, submitJob } from './jobs.js';
import { drawLossPlot, lossSeries, toSeries } from './plot.js';
import { api } from './state.js';

export async function startStylization(ev) {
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

/** The stylization part of a job row (jobs.js calls it after the common part). */
export function renderStylization(entry, prevStatus) {
  const { job } = entry;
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

