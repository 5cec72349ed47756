// The fit's quality report as the studio shows it, and the similarity it carries as a
// 4x4 matrix. Pure functions (no DOM, no three.js), so node can test them against
// Python (tests/studio/unit.mjs).
//
// The report is lineup.fit.quality.FitReport.to_dict(): distances are fractions of the
// input's bounding-box diagonal, angles in degrees, the similarity maps the input's own
// coordinates into the template's frame, p' = scale * R p + t (lineup.fit.frame).

/** A fraction of the diagonal as a percentage with 3 decimals ("0.042 %"). */
export const percent = (x) => `${(100 * Number(x)).toFixed(3)} %`;

const degrees = (x) => `${Number(x).toFixed(2)}°`;

/** lineup.fit.noise.NOISE_WARN: the noise (fraction of the diagonal) above which the
 * fit's correspondence degrades. */
export const NOISE_WARN = 1e-3;

/**
 * The rows of the report panel: [key, label, text] in display order. Keys are the
 * report's own field names (the e2e test reads the cells by them).
 * @param {object} r the report
 * @param {object|null} [params] the fit job's params, when known: a unit or axis the
 *   fit was given is labelled "given", not "detected"
 * @returns {Array<[string, string, string]>}
 */
export function reportRows(r, params = null) {
  const given = (k) => Boolean(params && params[k] && params[k] !== 'auto');
  const axes = given('up_axis') || given('forward_axis')
    ? `Axes (${['up_axis', 'forward_axis'].map((k) => `${k.split('_')[0]} ${given(k) ? 'given' : 'detected'}`).join(', ')})`
    : 'Axes detected';
  const t = r.transform || {};
  const secs = r.seconds || {};
  const rows = [
    ['verdict', 'Verdict', r.passed ? 'passed' : 'refused (fit-quality-too-low)'],
    ['chamfer', 'Chamfer (of the diagonal)', percent(r.chamfer)],
    ['hausdorff', 'Hausdorff', percent(r.hausdorff)],
    ['normal_deviation_deg', 'Normal deviation, mean / p95',
      `${degrees(r.normal_deviation_deg)} / ${degrees(r.normal_deviation_p95_deg)}`],
    ['flipped_faces', 'Flipped triangles', String(r.flipped_faces)],
    ['degenerate_faces', 'Degenerate triangles', String(r.degenerate_faces)],
    ['prior_chamfer', 'Family prior, Chamfer', percent(r.prior_chamfer)],
    ['unit', given('unit') ? 'Unit (given)' : 'Unit detected', `${r.unit} (scale ${Number(Number(t.scale).toPrecision(4))})`],
    ['axes', axes, `up ${r.up_axis}, forward ${r.forward_axis}`],
    ['translation', 'Translation',
      (t.translation || []).map((x) => Number(x).toFixed(3)).join(', ')],
    ['vertices', 'Vertices, input → fitted', `${r.input_vertices} → ${r.template_vertices}`],
    ['seconds', 'Time', secs.total !== undefined ? `${Number(secs.total).toFixed(1)} s` : '–'],
  ];
  // the input's noise along its normals (lineup.fit.noise): above NOISE_WARN (0.1 % of
  // the diagonal) the fit smooths its copy of the input and is less exact, and the
  // panel says so
  if (r.input_noise !== undefined && r.input_noise !== null) {
    const noisy = Number(r.input_noise) > NOISE_WARN;
    const smoothed = r.input_denoised ? ', smoothed along the normals before the fit' : '';
    rows.push(['input_noise', 'Noise along the normals',
      `${percent(r.input_noise)}${noisy ? ` (noisy, a scan? the fit is less exact above 0.100 %${smoothed})` : ''}`]);
  }
  // the input stage (lineup.meshio.repair) and the outer skin (lineup.fit.outer): what
  // was mended and what was set aside as interior before fitting
  if (r.repair && r.repair.summary) rows.push(['repair', 'Repair', r.repair.summary]);
  if (r.interior && r.interior.summary) {
    rows.push(['interior', 'Interior set aside', interiorText(r.interior)]);
  }
  // template vertices with no input near them (a car without its wheels), placed by
  // the smooth extension of their surroundings (lineup.fit.extend)
  if (r.extended_vertices) {
    // the share of the fitted surface they hold (a scan without its underside: a third)
    const share = r.unsupported_share ? `, ${(100 * r.unsupported_share).toFixed(1)} % of the surface` : '';
    rows.push(['extended_vertices', 'Placed by extension',
      `${r.extended_vertices} of ${r.template_vertices} vertices (no input near them${share})`]);
  }
  // the family's own construction replayed on the input (lineup.fit.replay): null where
  // the family is not a subdivided cube cast onto each car
  const replayed = r.prior ? r.prior.replayed : null;
  if (replayed !== null && replayed !== undefined) {
    rows.push(['replayed', "Placed by the family's construction",
      `${(100 * Number(replayed)).toFixed(1)} % of the vertices`]);
  }
  // each ring of a ring family (the built-in one) brought to one cross-section on the
  // input (lineup.fit.rings): null where the members have no such rings
  const rings = r.prior ? r.prior.ring_planes : null;
  if (rings !== null && rings !== undefined) {
    rows.push(['ring_planes', 'Rings kept planar',
      `${(100 * Number(rings)).toFixed(1)} % of the vertices`]);
  }
  // each ring of a ring family over a tyre stood on the input's tyre (lineup.fit.tyres):
  // null where the members do not stand so or the input shows no tyres
  const tyres = r.prior ? r.prior.tyre_rings : null;
  if (tyres !== null && tyres !== undefined) {
    rows.push(['tyre_rings', 'Rings stood on the tyres',
      `${(100 * Number(tyres)).toFixed(1)} % of the vertices`]);
  }
  // a member-centred prior's axles moved onto the input's, read off its tyres or its
  // arch openings (lineup.fit.axles): null where either shows no axles
  const axles = r.landmarks ? r.landmarks.axles : null;
  if (axles && axles.moved) {
    const cm = (x) => `${(100 * Number(x)).toFixed(1)} cm`;
    rows.push(['axles', 'Wheelbase matched to the tyres',
      `front axle ${cm(axles.moved[0])}, rear ${cm(axles.moved[1])} (wheelbase ${(Number(axles.input.front) - Number(axles.input.rear)).toFixed(3)} m)`]);
  }
  // a tilted input levelled by its mirror plane and a pitch search (lineup.fit.frame)
  const pitch = r.landmarks ? r.landmarks.pitch_degrees : undefined;
  if (pitch !== undefined && pitch !== null) {
    rows.push(['pitch_degrees', 'Levelled (tilted input)', `pitch ${degrees(pitch)}`]);
  }
  return rows;
}

/**
 * The outer skin's report in one line: faces and area share set aside, the bodies
 * they came from (lineup.fit.outer.OuterReport).
 * @param {object} o the report's ``interior``
 * @returns {string}
 */
export function interiorText(o) {
  if (!o.interior_faces) return `none (${o.summary})`;
  const bodies = (o.bodies || []).filter((b) => b.interior_faces);
  const from = bodies.length
    ? `; from ${bodies.map((b) => `${b.body} ${b.interior_faces}/${b.faces}`).join(', ')}` : '';
  return `${o.interior_faces} of ${o.faces} faces (${(100 * Number(o.interior_area_fraction)).toFixed(1)} % of the area)${from}`;
}

/**
 * The geometry groups of the original under a fit, ``[start, count, material]`` in
 * index units (3 per triangle): material 1 on the faces the fit set aside as interior
 * (the report's ``interior.interior_ranges``, ``[start, stop)`` ranges of the input's
 * own faces), 0 on the rest. Ranges past ``nFaces`` are clipped.
 * @param {Array<[number, number]>|null|undefined} ranges
 * @param {number} nFaces
 * @returns {Array<[number, number, number]>}
 */
export function interiorGroups(ranges, nFaces) {
  const out = [];
  let at = 0;
  for (const [a, b] of ranges || []) {
    const s = Math.max(a, at);
    const e = Math.min(b, nFaces);
    if (e <= s) continue;
    if (s > at) out.push([3 * at, 3 * (s - at), 0]);
    out.push([3 * s, 3 * (e - s), 1]);
    at = e;
  }
  if (at < nFaces) out.push([3 * at, 3 * (nFaces - at), 0]);
  return out;
}

/**
 * The similarity of a fit report as a row-major 4x4 (THREE.Matrix4.set takes it in this
 * order): [[s R, t], [0, 1]].
 * @param {{rotation: number[][], scale: number, translation: number[]}} transform
 * @returns {number[]} 16 numbers, row by row
 */
export function similarityRows(transform) {
  const R = transform.rotation;
  const s = Number(transform.scale);
  const t = transform.translation;
  const out = [];
  for (let i = 0; i < 3; i++) out.push(s * R[i][0], s * R[i][1], s * R[i][2], Number(t[i]));
  out.push(0, 0, 0, 1);
  return out;
}

/** p' = s R p + t for flat xyz positions (what the matrix does; for the unit test). */
export function applySimilarity(transform, xyz) {
  const m = similarityRows(transform);
  const out = new Float64Array(xyz.length);
  for (let i = 0; i < xyz.length; i += 3) {
    for (let r = 0; r < 3; r++) {
      out[i + r] = m[4 * r] * xyz[i] + m[4 * r + 1] * xyz[i + 1] + m[4 * r + 2] * xyz[i + 2] + m[4 * r + 3];
    }
  }
  return out;
}
