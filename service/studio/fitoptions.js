// The fit's options as the studio's form holds them, and the body of POST
// /v1/meshes/{id}/fit made from them. Pure functions (no DOM), so node tests them
// against the API's own validation (tests/studio/unit.mjs, test_studio_units.py).
//
// The options are service.models.FitCreate's: up_axis and forward_axis (lineup.fit.frame
// Axis: auto or a signed axis), unit (lineup.fit.frame Unit), template (a member of the
// prototype set; the API's default is the set's first member) and landmarks (template
// vertex index -> a point in the mesh's own coordinates, at most 200; docs/fit.md).

/** lineup.fit.frame.Axis */
export const AXES = ['auto', 'x', 'y', 'z', '-x', '-y', '-z'];
/** lineup.fit.frame.Unit */
export const UNITS = ['auto', 'm', 'dm', 'cm', 'mm', 'inch'];
/** FitCreate.landmarks max_length */
export const MAX_LANDMARKS = 200;

/**
 * Parse the landmarks field. Empty text (or {}) is "no landmarks" (the API's default).
 * Stricter than the API where the API would coerce: a coordinate must be a JSON
 * number, not a numeric string, and finite (JSON.parse turns 1e999 into Infinity).
 * @param {string} text JSON: {"<template vertex index>": [x, y, z], ...}
 * @param {number|null} nVertices the template's vertex count (null: not known here,
 *   the API checks the indices)
 * @returns {{landmarks: Object<string, number[]>|null, error: string|null}}
 */
export function parseLandmarks(text, nVertices = null) {
  const src = String(text || '').trim();
  if (!src) return { landmarks: null, error: null };
  let value;
  try {
    value = JSON.parse(src);
  } catch (err) {
    return { landmarks: null, error: `Landmarks: not JSON (${err.message}).` };
  }
  if (value === null || typeof value !== 'object' || Array.isArray(value)) {
    return { landmarks: null, error: 'Landmarks: a JSON object is expected, {"<template vertex>": [x, y, z], …}.' };
  }
  const entries = Object.entries(value);
  if (!entries.length) return { landmarks: null, error: null };
  if (entries.length > MAX_LANDMARKS) {
    return { landmarks: null, error: `Landmarks: ${entries.length} given, at most ${MAX_LANDMARKS}.` };
  }
  const out = {};
  for (const [key, point] of entries) {
    if (!/^\d+$/.test(key)) {
      return { landmarks: null, error: `Landmarks: "${key}" is not a template vertex index (0, 1, 2, …).` };
    }
    const index = Number(key);
    if (nVertices !== null && index >= nVertices) {
      return { landmarks: null, error: `Landmarks: vertex ${index} is not a vertex of the template (0..${nVertices - 1}).` };
    }
    if (!Array.isArray(point) || point.length !== 3
        || !point.every((x) => typeof x === 'number' && Number.isFinite(x))) {
      return { landmarks: null, error: `Landmarks: vertex ${index} needs a point of 3 finite numbers [x, y, z] in the mesh's own coordinates.` };
    }
    out[String(index)] = point;
  }
  return { landmarks: out, error: null };
}

/**
 * The request body of a fit.
 * @param {{set: string, template: string, up: string, forward: string, unit: string,
 *   landmarks: object|null}} o
 */
export function fitBody(o) {
  const body = {
    prototype_set: o.set,
    template: o.template || undefined,
    up_axis: o.up,
    forward_axis: o.forward,
    unit: o.unit,
  };
  if (o.landmarks) body.landmarks = o.landmarks;
  return body;
}

/**
 * What a fit was asked for, from its job's params (the route records the template it
 * resolved): the rows the Fit panel adds above the report.
 * @param {object|null} params a fit job's params
 * @returns {Array<[string, string, string]>} [key, label, text]
 */
export function optionRows(params) {
  if (!params) return [];
  const n = Object.keys(params.landmarks || {}).length;
  return [
    ['template', 'Template member', params.template || '–'],
    ['asked', 'Options asked', `up ${params.up_axis || 'auto'}, forward ${params.forward_axis || 'auto'}, `
      + `unit ${params.unit || 'auto'}, ${n ? `${n} landmark${n === 1 ? '' : 's'}` : 'no landmarks'}`],
  ];
}

/** A short label of a fit's options for the jobs list and the note ("sedan, up x, unit cm"). */
export function optionsLabel(params) {
  if (!params) return '';
  const parts = [params.template || ''];
  if (params.up_axis && params.up_axis !== 'auto') parts.push(`up ${params.up_axis}`);
  if (params.forward_axis && params.forward_axis !== 'auto') parts.push(`forward ${params.forward_axis}`);
  if (params.unit && params.unit !== 'auto') parts.push(`unit ${params.unit}`);
  const n = Object.keys(params.landmarks || {}).length;
  if (n) parts.push(`${n} landmark${n === 1 ? '' : 's'}`);
  return parts.filter(Boolean).join(', ');
}
