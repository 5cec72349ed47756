// The loss curve of a running neural stylization: a tiny canvas plot, no chart library.
//
// A job reports its live state in `info` (lineup.neural.stylize progress callback:
// iteration and loss terms). Polling sees one snapshot per request, so the series is
// accumulated per job (keyed by iteration, so repeated snapshots do not duplicate points);
// when the job carries a whole list (`info.losses` / `info.history`) that list wins.

/** The total loss of one loss record, whatever the exact field name. */
function totalOf(rec) {
  if (typeof rec === 'number') return rec;
  if (!rec || typeof rec !== 'object') return NaN;
  for (const k of ['total', 'loss', 'total_loss']) {
    if (typeof rec[k] === 'number') return rec[k];
    if (rec[k] && typeof rec[k] === 'object' && typeof rec[k].total === 'number') return rec[k].total;
  }
  return NaN;
}

function iterationOf(rec, fallback) {
  if (rec && typeof rec === 'object') {
    for (const k of ['iteration', 'iter', 'step']) if (Number.isFinite(rec[k])) return rec[k];
  }
  return fallback;
}

/**
 * Update and return the loss series of a job entry: [{iteration, total}] sorted by iteration.
 * A job over several content meshes reports `info.member`; the series shown is the member
 * being optimised now (each member restarts at iteration 0).
 * @param {{losses: Array, lossMember?: string}} entry the studio's per-job state
 * @param {object} job the job as the API returned it
 */
export function lossSeries(entry, job) {
  const info = job.info || {};
  const list = info.losses || info.history || info.loss_history;
  if (Array.isArray(list) && list.length) {
    entry.losses = toSeries(list);
    return entry.losses;
  }
  const total = totalOf(info);
  const it = iterationOf(info, null);
  if (!Number.isFinite(total) || it === null) return entry.losses;
  const member = typeof info.member === 'string' ? info.member : '';
  if (entry.lossMember !== undefined && entry.lossMember !== member) entry.losses = [];
  entry.lossMember = member;
  if (!entry.losses.some((p) => p.iteration === it)) {
    entry.losses.push({ iteration: it, total });
    entry.losses.sort((a, b) => a.iteration - b.iteration);
  }
  return entry.losses;
}

/** [{iteration, total}] of a list of loss records (losses.json's per-member arrays). */
export function toSeries(list) {
  return list
    .map((r, i) => ({ iteration: iterationOf(r, i), total: totalOf(r) }))
    .filter((p) => Number.isFinite(p.total));
}

/**
 * Draw loss against iteration (log scale when it spans more than a decade).
 * @param {HTMLCanvasElement} canvas
 * @param {{iteration: number, total: number}[]} series
 */
export function drawLossPlot(canvas, series) {
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const w = canvas.clientWidth || canvas.width;
  const h = canvas.clientHeight || canvas.height;
  canvas.width = Math.round(w * dpr);
  canvas.height = Math.round(h * dpr);
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  if (!series.length) return;
  const pos = series.filter((p) => p.total > 0);
  const ys = series.map((p) => p.total);
  const lo = Math.min(...ys);
  const hi = Math.max(...ys);
  const log = pos.length === series.length && lo > 0 && hi / lo > 10;
  const f = (v) => (log ? Math.log10(v) : v);
  const y0 = f(lo);
  const y1 = f(hi) === y0 ? y0 + 1 : f(hi);
  const x0 = series[0].iteration;
  const x1 = series[series.length - 1].iteration === x0 ? x0 + 1 : series[series.length - 1].iteration;
  const pad = { l: 6, r: 6, t: 14, b: 6 };
  const X = (x) => pad.l + ((x - x0) / (x1 - x0)) * (w - pad.l - pad.r);
  const Y = (v) => h - pad.b - ((f(v) - y0) / (y1 - y0)) * (h - pad.t - pad.b);
  g.strokeStyle = '#d5d9e2';
  g.lineWidth = 1;
  g.strokeRect(0.5, 0.5, w - 1, h - 1);
  g.strokeStyle = '#1f5fbf';
  g.lineWidth = 1.6;
  g.beginPath();
  series.forEach((p, i) => (i ? g.lineTo(X(p.iteration), Y(p.total)) : g.moveTo(X(p.iteration), Y(p.total))));
  g.stroke();
  g.fillStyle = '#3a4150';
  g.font = '11px system-ui, sans-serif';
  const last = series[series.length - 1];
  g.fillText(`loss ${last.total.toPrecision(4)} @ ${last.iteration}${log ? ' (log)' : ''}`, pad.l, 11);
}
