// The original under a fit: the uploaded mesh drawn as a see-through wireframe ghost
// over the fitted template mesh (which the view shows solid, as a member). The original
// has its own connectivity and its own frame (say Z-up, millimetres), so unlike a
// stylization's ghost (viewer.setGhost: same vertices) it gets its own geometry and the
// fit's similarity p' = s R p + t as its matrix, which puts it where the fit saw it.

import * as THREE from 'three';
import { gltfLoader } from './gltf.js';
import { interiorGroups, similarityRows } from './fitreport.js';

/**
 * Add the original into the shown line-up group (cleared with it by viewer.clear()).
 * @param {import('./viewer.js').LineupViewer} viewer
 * @param {ArrayBuffer} glb the original (GET /v1/meshes/{id}/download?format=glb)
 * @param {object} transform the fit report's transform {rotation, scale, translation}
 * @param {string} name
 * @param {Array<[number, number]>|null} [interiorRanges] the faces the fit set aside as
 *   interior (report.interior.interior_ranges): drawn dimmed, in grey
 * @returns {Promise<THREE.Mesh|null>} null when another view was opened meanwhile
 */
export async function addOriginal(viewer, glb, transform, name, interiorRanges = null) {
  const group = viewer.lineup;
  if (!group) return null;
  const gltf = await gltfLoader().parseAsync(glb, '');
  let src = null;
  gltf.scene.traverse((o) => {
    if (o.isMesh && !src) src = o;
  });
  if (!src || viewer.lineup !== group) return null;
  const geom = src.geometry;
  const skin = new THREE.MeshBasicMaterial({
    color: 0xd9822b, wireframe: true, transparent: true, opacity: 0.35, depthWrite: false,
  });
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
    material = [skin, new THREE.MeshBasicMaterial({
      color: 0x8a8f98, wireframe: true, transparent: true, opacity: 0.12, depthWrite: false,
    })];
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

/** Every mesh in the view, with its role (test hook): member, original or style. */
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
      box: [box.min.toArray(), box.max.toArray()],
    });
  });
  return out;
}
