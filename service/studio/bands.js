// The bands a line-up is started with, as the sliders hold them: the defaults, a job's
// weights (params.weights) put back on the sliders, and the text the line-up form shows
// of what Start line-up will send. Pure (no DOM), so node tests it against the API's own
// MixWeights (tests/studio/unit.mjs, test_studio_units.py).
//
// Slider positions: {contentCut, styleLo, styleHi, ramp, styleGain}; styleHi null means
// "to the top of the spectrum" (the slider's last step). The sliders reach k modes (the
// prototype set's cached basis k).

/** the paper's split: content = modes [0, 100), style = everything above */
export const PAPER_SPLIT = 100;
/** the style-gain slider's range and step (index.html) */
const GAIN_MAX = 3;
const GAIN_STEP = 0.05;

/** Slider positions of the defaults for a set whose sliders reach k modes. */
export function defaultPositions(k) {
  const split = Math.min(PAPER_SPLIT, k);
  return { contentCut: split, styleLo: split, styleHi: null, ramp: 0, styleGain: 1 };
}

/** The MixWeights of slider positions (the request body's "weights"). */
export function weightsOf(pos) {
  const lo = pos.styleLo;
  return {
    content_band: [0, Math.max(1, pos.contentCut)],
    style_band: [lo, pos.styleHi === null ? null : Math.max(pos.styleHi, lo + 1)],
    ramp: pos.ramp,
    style_gain: pos.styleGain,
  };
}

/** Whether two slider positions send the same weights. */
export function samePositions(a, b) {
  return JSON.stringify(weightsOf(a)) === JSON.stringify(weightsOf(b));
}

const clamp = (x, lo, hi) => Math.min(hi, Math.max(lo, x));

/**
 * Slider positions of a job's weights (its params.weights, the API's MixWeights as JSON),
 * with what the sliders (k modes) cannot show: exact is false, and why says what, when
 * a band reaches past k, starts the content anywhere but 0, or uses what the sliders do
 * not have (a content gain, per-mode weight lists).
 * @param {object|null} w the job's weights (null/undefined: the API's defaults)
 * @param {number} k
 * @returns {{pos: object, exact: boolean, why: string[]}}
 */
export function positionsOf(w, k) {
  const weights = w || { content_band: [0, 100], style_band: [100, 3000] };
  const why = [];
  const [c0, c1] = weights.content_band || [0, 100];
  const [s0, s1] = weights.style_band || [100, 3000];
  if (c0 !== 0) why.push(`content band starts at ${c0}`);
  if (c1 > k) why.push(`content band ends at ${c1}, past k = ${k}`);
  if (s0 > k) why.push(`style band starts at ${s0}, past k = ${k}`);
  if (s1 !== null && s1 !== undefined && s1 > k) why.push(`style band ends at ${s1}, not the top`);
  const ramp = Number(weights.ramp || 0);
  if (ramp > Math.floor(k / 2)) why.push(`ramp ${ramp}`);
  const gain = weights.style_gain === undefined ? 1 : Number(weights.style_gain);
  if (gain > GAIN_MAX || Math.abs(gain / GAIN_STEP - Math.round(gain / GAIN_STEP)) > 1e-9) {
    why.push(`style gain ${gain}`);
  }
  if (weights.content_gain !== undefined && Number(weights.content_gain) !== 1) {
    why.push(`content gain ${weights.content_gain}`);
  }
  if (weights.content_weights || weights.style_weights) why.push('per-mode weights');
  const pos = {
    contentCut: clamp(c1, 1, k),
    styleLo: clamp(s0, 0, k),
    styleHi: s1 === null || s1 === undefined || s1 > k ? null : clamp(s1, 1, k),
    ramp: clamp(ramp, 0, Math.max(1, Math.floor(k / 2))),
    styleGain: clamp(Math.round(gain / GAIN_STEP) * GAIN_STEP, 0, GAIN_MAX),
  };
  return { pos, exact: !why.length, why };
}

/**
 * What a line-up's result says of bands that ended past the spectrum (its
 * result.extra.weights_clamped, {style_band: [60, 6082]}): "the style band ran as
 * [60, 6082), the top of the spectrum", or '' when none did (docs/api.md).
 * @param {object} job a line-up or mix job
 * @returns {string}
 */
export function clampedNote(job) {
  const clamped = ((job && job.result && job.result.extra) || {}).weights_clamped || {};
  const used = Object.entries(clamped).map(
    ([band, [lo, hi]]) => `the ${band.replace('_band', '')} band ran as [${lo}, ${hi})`);
  if (!used.length) return '';
  return `Past the spectrum: ${used.join(', ')}, the top of the spectrum.`;
}

/** "content [0, 20), style [20, top), ramp 0, style gain 1.50" (half-open bands). */
export function describeWeights(w) {
  const [c0, c1] = w.content_band;
  const [s0, s1] = w.style_band;
  const parts = [`content [${c0}, ${c1})`, `style [${s0}, ${s1 === null ? 'top' : s1})`,
    `ramp ${w.ramp}`, `style gain ${Number(w.style_gain).toFixed(2)}`];
  if (w.content_gain !== undefined && Number(w.content_gain) !== 1) {
    parts.push(`content gain ${Number(w.content_gain).toFixed(2)}`);
  }
  return parts.join(', ');
}

/**
 * What the line-up form says of the bands Start line-up sends.
 * @param {object} pos the sliders' positions
 * @param {number} k the sliders' reach
 * @param {{label: string}|null} from the line-up whose bands were put on the sliders
 * @returns {{state: 'default'|'tuned'|'job', text: string}}
 */
export function bandsNote(pos, k, from = null) {
  const what = describeWeights(weightsOf(pos));
  if (samePositions(pos, defaultPositions(k))) {
    const capped = k < PAPER_SPLIT ? `; the paper's split at mode ${PAPER_SPLIT}, within the set's k = ${k}` : '';
    return { state: 'default', text: `Bands: the defaults (${what}${capped}).` };
  }
  if (from) return { state: 'job', text: `Using the bands of ${from.label}: ${what}.` };
  return { state: 'tuned', text: `Using your tuned bands: ${what}.` };
}
