// The original under a fit: the uploaded mesh drawn as a see-through wireframe ghost
// over the fitted template mesh (which the view shows solid, as a member). The original
// has its own connectivity and its own frame (say Z-up, millimetres), so unlike a
// stylization's ghost (viewer.setGhost: same vertices) it gets its own geometry and the
// fit's similarity p' = s R p + t as its matrix, which puts it where the fit saw it.

import * as THREE from 'three';
import { gltfLoader } from './gltf.js';
import { interiorGroups, similarityRows } from './fitreport.js';

/** How the original is drawn: an orange see-through wireframe over the solid fit
 * (depth-tested: the lines of its far side stay hidden behind the fit). */
export const ORIGINAL_LOOK = Object.freeze({ color: 0xd9822b, opacity: 0.35, depthTest: true });
/** Its faces the fit set aside as interior: a dark grey wireframe drawn *through* the
 * solid fit. Why not depth-tested: interior parts lie inside the car, so behind the
 * fitted surface from every side; depth-tested (as before, light grey at 0.12) the view
 * was pixel for pixel the one without them (tests/studio/interior_e2e.mjs, docs/fit.md).
 * Dark and at 0.3 opacity they read as parts inside, dimmer than the orange skin. */
export const INTERIOR_LOOK = Object.freeze({ color: 0x2f343b, opacity: 0.3, depthTest: false });

const ghostMaterial = ({ color, opacity, depthTest }) => new THREE.MeshBasicMaterial({
  color, wireframe: true, transparent: true, opacity, depthWrite: false, depthTest,
});

/**
 * Add the original into the shown line-up group (cleared with it by viewer.clear()).
 * @param {import('./viewer.js').LineupViewer} viewer
 * @param {ArrayBuffer} glb the original (GET /v1/meshes/{id}/download?format=glb)
 * @param {object} transform the fit report's transform {rotation, scale, translation}
 * @param {string} name
 * @param {Array<[number, number]>|null} [interiorRanges] the faces the fit set aside as
 *   interior (report.interior.interior_ranges): drawn in dark grey through the fit
 * @returns {Promise<THREE.Mesh|null>} null when another view was opened meanwhile
 */
export async function addOriginal(viewer, glb, transform, name, interiorRanges = null) {
  const group = viewer.lineup;
  if (!group) return null;
  const gltf = await gltfLoader().parseAsync(glb, '');
  const geom = originalGeometry(gltf.scene);
  if (!geom || viewer.lineup !== group) return null;
  const skin = ghostMaterial(ORIGINAL_LOOK);
  const nFaces = (geom.index ? geom.index.count : geom.getAttribute('position').count) / 3;
  const groups = interiorGroups(interiorRanges, nFaces);
  let material = skin;
  let dimmed = 0;
  if (groups.some((g) => g[2] === 1)) {
    geom.clearGroups();
    for (const [start, count, m] of groups) {
      geom.addGroup(start, count, m);
      if (m === 1) dimmed += count / 3;
    }
    material = [skin, ghostMaterial(INTERIOR_LOOK)];
  }
  const mesh = new THREE.Mesh(geom, material);
  mesh.name = `${name} (original)`;
  mesh.userData = { original: true, dimmedFaces: dimmed };
  mesh.matrixAutoUpdate = false;
  mesh.matrix.set(...similarityRows(transform));
  mesh.renderOrder = 1; // after the solid fit, so the lines stay visible on it
  group.add(mesh);
  viewer.requestRender();
  return mesh;
}

/**
 * The original's triangles as one geometry, in the stored mesh's face order.
 *
 * Why: a mesh with several materials downloads as one glTF mesh with a primitive per
 * material run, in face order (lineup/gltf.py), which three.js loads as one Mesh per
 * primitive; the fit report's interior ranges index the faces of all of them in turn,
 * so drawing only the first (as before) dimmed the wrong faces, or none. Each part's
 * node transform is applied (a quantized GLB's child node holds its dequantization).
 * @param {THREE.Object3D} scene the loaded glTF scene
 * @returns {THREE.BufferGeometry|null} positions and a triangle index; null: no mesh
 */
export function originalGeometry(scene) {
  scene.updateMatrixWorld(true);
  const parts = [];
  scene.traverse((o) => {
    if (o.isMesh) parts.push(o);
  });
  if (!parts.length) return null;
  let nv = 0;
  let ni = 0;
  for (const m of parts) {
    const n = m.geometry.getAttribute('position').count;
    nv += n;
    ni += m.geometry.index ? m.geometry.index.count : n;
  }
  const pos = new Float32Array(3 * nv);
  const index = new Uint32Array(ni);
  const v = new THREE.Vector3();
  let vo = 0;
  let io = 0;
  for (const m of parts) {
    const g = m.geometry;
    const p = g.getAttribute('position');
    for (let i = 0; i < p.count; i++) {
      v.fromBufferAttribute(p, i).applyMatrix4(m.matrixWorld);
      pos[3 * (vo + i)] = v.x;
      pos[3 * (vo + i) + 1] = v.y;
      pos[3 * (vo + i) + 2] = v.z;
    }
    const count = g.index ? g.index.count : p.count;
    for (let k = 0; k < count; k++) index[io + k] = vo + (g.index ? g.index.getX(k) : k);
    vo += p.count;
    io += count;
  }
  const out = new THREE.BufferGeometry();
  out.setAttribute('position', new THREE.BufferAttribute(pos, 3));
  out.setIndex(new THREE.BufferAttribute(index, 1));
  return out;
}

/** Show or hide the interior set aside of the shown fit's originals (their second
 * material: the skin stays as it is). */
export function setInteriorVisible(viewer, on) {
  if (!viewer.lineup) return;
  viewer.lineup.traverse((o) => {
    if (o.userData && o.userData.original && Array.isArray(o.material)) o.material[1].visible = Boolean(on);
  });
  viewer.requestRender();
}

/** Show or hide the originals of the shown fit. */
export function setOriginalVisible(viewer, on) {
  if (!viewer.lineup) return;
  viewer.lineup.traverse((o) => {
    if (o.userData && o.userData.original) o.visible = Boolean(on);
  });
  viewer.requestRender();
}

// the first material of a mesh (an original with interior set aside has two)
const mat = (o) => (Array.isArray(o.material) ? o.material[0] : o.material);

/** The box [min, max] of the corners of each group's triangles, in the geometry's own
 * coordinates (for an original: the uploaded mesh's frame, before the fit's similarity). */
function groupBoxes(geom) {
  const p = geom.getAttribute('position');
  const v = new THREE.Vector3();
  return geom.groups.map(({ start, count }) => {
    const box = new THREE.Box3();
    for (let k = start; k < start + count; k++) {
      box.expandByPoint(v.fromBufferAttribute(p, geom.index ? geom.index.getX(k) : k));
    }
    return [box.min.toArray(), box.max.toArray()];
  });
}

/** Each group's box projected into the view: [[left, top], [right, bottom]] in CSS
 * pixels of the canvas, the bounds of the 8 projected corners of the group's box (its
 * triangles project inside it while the box is in front of the camera). */
function groupScreenBoxes(o, viewer) {
  const el = viewer.renderer ? viewer.renderer.domElement : null;
  if (!el) return [];
  const { width, height } = el.getBoundingClientRect();
  const v = new THREE.Vector3();
  return groupBoxes(o.geometry).map(([lo, hi]) => {
    const xs = [];
    const ys = [];
    for (let c = 0; c < 8; c++) {
      v.set(c & 1 ? hi[0] : lo[0], c & 2 ? hi[1] : lo[1], c & 4 ? hi[2] : lo[2]);
      v.applyMatrix4(o.matrixWorld).project(viewer.camera);
      xs.push(((v.x + 1) / 2) * width);
      ys.push(((1 - v.y) / 2) * height);
    }
    return [[Math.min(...xs), Math.min(...ys)], [Math.max(...xs), Math.max(...ys)]];
  });
}

/** Every mesh in the view, with its role (test hook): member, original or style; its
 * geometry groups ``[start, count, materialIndex]`` (index units, 3 per triangle) and
 * its materials' look, so a test can see which faces are drawn how. */
export function viewMeshes(viewer) {
  const out = [];
  if (!viewer || !viewer.lineup) return out;
  viewer.lineup.traverse((o) => {
    if (!o.isMesh) return;
    const u = o.userData || {};
    const role = u.original ? 'original' : u.style ? 'style' : u.ghost ? 'ghost' : u.member ? 'member' : 'other';
    o.updateWorldMatrix(true, false);
    const box = new THREE.Box3().setFromObject(o);
    out.push({
      name: o.name,
      role,
      vertices: o.geometry.getAttribute('position').count,
      visible: o.visible,
      wireframe: Boolean(mat(o).wireframe),
      transparent: Boolean(mat(o).transparent),
      dimmedFaces: u.dimmedFaces || 0,
      groups: o.geometry.groups.map((g) => [g.start, g.count, g.materialIndex]),
      groupBoxes: groupBoxes(o.geometry),
      materials: (Array.isArray(o.material) ? o.material : [o.material]).map((m) => ({
        color: m.color ? m.color.getHex() : null, opacity: m.opacity,
        wireframe: Boolean(m.wireframe), transparent: Boolean(m.transparent), depthTest: m.depthTest,
        visible: m.visible,
      })),
      groupScreenBoxes: groupScreenBoxes(o, viewer),
      box: [box.min.toArray(), box.max.toArray()],
    });
  });
  return out;
}
