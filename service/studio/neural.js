// The stylization panel: the form (content mesh, method neural|cubic, style, preset,
// layer, iterations, working faces, λs, λr; cubic: λ) and, in the stylization's row of
// the jobs list, its loss curve, drawn from the job's live `info` while it runs and from
// losses.json once it has succeeded. The layer, λs and λr fields show the chosen preset's
// values and are sent only when the user changed them, so the preset decides otherwise.

import { $ } from './dom.js';
import { TERMINAL, submitJob } from './jobs.js';
import { drawLossPlot, lossSeries, toSeries } from './plot.js';
import { api } from './state.js';

/** The loss settings of lineup.neural.stylize.PRESETS, shown in the untouched fields. */
export const PRESETS = {
  balanced: { layer: 'L2', ls: 30, lr: 30000 },
  paper: { layer: 'L3', ls: 0.01, lr: 30000 },
};
const PRESET_FIELDS = { layer: 'neural-layer', ls: 'neural-ls', lr: 'neural-lr' };

function showPreset() {
  const preset = PRESETS[$('neural-preset').value] || PRESETS.balanced;
  for (const [key, id] of Object.entries(PRESET_FIELDS)) {
    if (!$(id).dataset.touched) $(id).value = String(preset[key]);
  }
}

function showMethod() {
  const cubic = $('neural-method').value === 'cubic';
  for (const el of document.querySelectorAll('#neural-form .neural-only')) el.hidden = cubic;
  for (const el of document.querySelectorAll('#neural-form .cubic-only')) el.hidden = !cubic;
  if (cubic) $('neural-style').value = 'cube';
  $('neural-style').disabled = cubic;
}

export function wireNeural() {
  for (const id of Object.values(PRESET_FIELDS)) {
    $(id).addEventListener('input', () => { $(id).dataset.touched = '1'; });
    $(id).addEventListener('change', () => { $(id).dataset.touched = '1'; });
  }
  $('neural-preset').addEventListener('change', showPreset);
  $('neural-method').addEventListener('change', showMethod);
  showPreset();
  showMethod();
}

export async function startStylization(ev) {
  ev.preventDefault();
  const method = $('neural-method').value;
  let overrides;
  if (method === 'cubic') {
    overrides = { cubeness: Number($('cubic-lambda').value) };
  } else {
    overrides = {
      preset: $('neural-preset').value,
      iterations: Number($('neural-iterations').value),
      target_faces: Number($('neural-faces').value),
    };
    if ($('neural-layer').dataset.touched) overrides.layer = $('neural-layer').value;
    if ($('neural-ls').dataset.touched) overrides.style_weight = Number($('neural-ls').value);
    if ($('neural-lr').dataset.touched) overrides.reg_weight = Number($('neural-lr').value);
  }
  await submitJob('/v1/stylizations', {
    content: $('neural-content').value,
    style: method === 'cubic' ? 'cube' : $('neural-style').value,
    method,
    overrides,
  }, $('neural-error'));
}

/** "cubeness 1.424 → 1.274 · Chamfer 0.011 · 0 flipped faces" for one member's metrics. */
export function metricsLine(m) {
  if (!m) return '';
  const f = (x, d) => (typeof x === 'number' ? x.toFixed(d) : '?');
  return `cubeness ${f(m.normal_l1_content, 3)} → ${f(m.normal_l1, 3)} · ` +
    `Chamfer ${f(m.chamfer, 4)} · ${m.flipped_faces ?? '?'} flipped faces · ` +
    `${m.output_vertices ?? '?'} vertices (its own)`;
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

