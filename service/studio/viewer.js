// The 3D view of a line-up: three.js scene, GLB loading, labels, live vertex updates and
// the displacement heat-map. Knows nothing about the API (studio.js feeds it bytes and
// vertex arrays), so it can be reasoned about on its own.
//
// Why render on demand instead of a requestAnimationFrame loop: the studio is a tool that
// sits open for hours; a scene that only changes when the camera moves or a slider re-mixes
// a member should not burn a CPU core (and headless CI runs on software GL).

import * as THREE from 'three';
import { gltfLoader } from './gltf.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { CSS2DObject, CSS2DRenderer } from 'three/addons/renderers/CSS2DRenderer.js';
import { separate } from './labels.js';

// Viridis at 21 stops (matplotlib's perceptually uniform map, the one the GLB writer uses),
// sRGB; linear interpolation between them stays within 0.013 of the full map per channel
// (tests/studio/test_studio_units.py compares it with matplotlib).
const VIRIDIS = [
  [0.267, 0.005, 0.329], [0.280, 0.073, 0.397], [0.283, 0.141, 0.458],
  [0.273, 0.205, 0.502], [0.254, 0.265, 0.530], [0.230, 0.322, 0.546],
  [0.207, 0.372, 0.553], [0.184, 0.422, 0.557], [0.164, 0.471, 0.558],
  [0.145, 0.519, 0.557], [0.128, 0.567, 0.551], [0.119, 0.611, 0.539],
  [0.135, 0.659, 0.518], [0.186, 0.705, 0.485], [0.267, 0.749, 0.441],
  [0.369, 0.789, 0.383], [0.478, 0.821, 0.318], [0.606, 0.851, 0.237],
  [0.741, 0.873, 0.150], [0.876, 0.891, 0.095], [0.993, 0.906, 0.144],
];

/** sRGB colour of t in [0, 1] on viridis. */
export function viridis(t) {
  const x = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(x));
  const f = x - i;
  const a = VIRIDIS[i];
  const b = VIRIDIS[i + 1];
  return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])];
}

/** |p_i - q_i| per vertex of two flat xyz arrays of equal length. */
export function displacement(p, q) {
  const n = p.length / 3;
  const out = new Float32Array(n);
  for (let i = 0; i < n; i++) {
    const dx = p[3 * i] - q[3 * i];
    const dy = p[3 * i + 1] - q[3 * i + 1];
    const dz = p[3 * i + 2] - q[3 * i + 2];
    out[i] = Math.sqrt(dx * dx + dy * dy + dz * dz);
  }
  return out;
}

/** The q-quantile (0..1) of a numeric array (sorts a copy). */
function quantile(values, q) {
  if (!values.length) return 0;
  const s = Float32Array.from(values).sort();
  return s[Math.min(s.length - 1, Math.floor(q * (s.length - 1)))];
}

/**
 * A member's positions in mesh vertex order, spread onto the file's vertices: a GLB
 * that wears a texture is split at its UV seams (lineup/surface.py), file vertex j being
 * mesh vertex seam[j] (the `_LINEUP_VERTEX` attribute; three names it `_lineup_vertex`).
 * @param {ArrayLike<number>} xyz flat positions of the n mesh vertices
 * @param {ArrayLike<number> | null} seam mesh vertex of each file vertex, or null (no split)
 * @param {Float32Array} [out] the file's position array to fill
 * @returns {Float32Array}
 */
export function spread(xyz, seam, out) {
  if (!seam) {
    const o = out || new Float32Array(xyz.length);
    o.set(xyz);
    return o;
  }
  const o = out || new Float32Array(3 * seam.length);
  for (let j = 0; j < seam.length; j++) {
    const i = 3 * seam[j];
    o[3 * j] = xyz[i];
    o[3 * j + 1] = xyz[i + 1];
    o[3 * j + 2] = xyz[i + 2];
  }
  return o;
}

/**
 * One entry per member: GLTFLoader turns a glTF mesh of several primitives (a member
 * wearing several materials, one primitive per run of faces, lineup/gltf.py) into a
 * Group of Meshes on one vertex set; they become one geometry (the first primitive's
 * attributes) whose groups are the primitives, in order, with one material each.
 * @param {THREE.Mesh[]} meshes every Mesh of the scene, in traversal order
 */
function onePerMember(meshes) {
  const out = [];
  const seen = new Set();
  for (const o of meshes) {
    const g = o.parent;
    const prims = g && g.isGroup ? g.children.filter((c) => c.isMesh) : [];
    // ours: one vertex set for all primitives (shared, or -- Draco: one copy each -- the
    // same vertices in the same order, named by _LINEUP_VERTEX)
    const pos = o.geometry.getAttribute('position');
    const same = (p) => p.geometry.getAttribute('position') === pos || (
      p.geometry.getAttribute('position').count === pos.count
      && p.geometry.getAttribute('_lineup_vertex') && o.geometry.getAttribute('_lineup_vertex'));
    if (prims.length < 2 || !prims.every(same)) {
      out.push(o);
      continue;
    }
    if (seen.has(g)) continue;
    seen.add(g);
    const geometry = o.geometry.clone();
    geometry.clearGroups();
    const total = prims.reduce((k, p) => k + p.geometry.index.count, 0);
    const index = new Uint32Array(total);
    let start = 0;
    prims.forEach((p, k) => {
      index.set(p.geometry.index.array, start);
      geometry.addGroup(start, p.geometry.index.count, k);
      start += p.geometry.index.count;
    });
    geometry.setIndex(new THREE.BufferAttribute(index, 1));
    out.push({ geometry, material: prims.map((p) => p.material), name: g.name,
               userData: { ...g.userData }, matrix: g.matrix, matrixWorld: g.matrixWorld,
               parent: g.parent, isMerged: true });
  }
  return out;
}

/**
 * A mesh of a compressed GLB (meshopt's KHR_mesh_quantization: 16-bit positions under a
 * dequantizing child node, lineup/gltf_compression.py) as the plain file has it: float32
 * positions with that node's transform baked in, on the member node (its name, extras,
 * world matrix), so re-mixes write positions in the member's own coordinates. A plain
 * mesh is returned as it is.
 * @param {THREE.Mesh} src
 * @returns {{geometry: THREE.BufferGeometry, material: any, name: string, userData: object,
 *            matrixWorld: THREE.Matrix4}}
 */
function plainPositions(src) {
  const p = src.geometry.getAttribute('position');
  if (p.isBufferAttribute && !p.isInterleavedBufferAttribute && !p.normalized
      && p.array instanceof Float32Array) return src;
  const f = new Float32Array(3 * p.count);
  for (let i = 0; i < p.count; i++) {
    f[3 * i] = p.getX(i);
    f[3 * i + 1] = p.getY(i);
    f[3 * i + 2] = p.getZ(i);
  }
  const geometry = src.geometry.clone();
  geometry.setAttribute('position', new THREE.BufferAttribute(f, 3));
  geometry.deleteAttribute('normal');
  geometry.applyMatrix4(src.matrix);
  const member = src.parent && src.parent.type !== 'Scene' ? src.parent : src;
  return { geometry, material: src.material, name: member.name,
           userData: { ...member.userData, ...src.userData }, matrixWorld: member.matrixWorld };
}

/** The mesh vertex count of a seam map: its leading vertices are their own source. */
export function seamHead(seam) {
  let n = 0;
  while (n < seam.length && seam[n] === n) n++;
  return n;
}

const BODY = new THREE.Color(0x8f9bb0);
/** one paint per member (muted, distinguishable side by side; lineup/render.py's
 *  renders colour by part, which a line-up GLB does not carry) */
const STYLE_PAINT = new THREE.Color(0x3d4a63);
const MEMBER_PAINTS = [0x8f9bb0, 0xb08f8f, 0x8fb095, 0xb0a58f, 0x9f8fb0, 0x8fadb0]
  .map((c) => new THREE.Color(c));

export class LineupViewer {
  /**
   * @param {HTMLElement} container element that receives the WebGL canvas and the labels
   */
  constructor(container) {
    this.container = container;
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xf3f4f7);
    this.camera = new THREE.PerspectiveCamera(35, 1, 0.01, 1000);
    this.camera.position.set(4, 2.5, 6);

    this.webgl = true;
    try {
      this.renderer = new THREE.WebGLRenderer({ antialias: true });
    } catch (err) {
      // No WebGL (old GPU, locked-down browser): the scene graph still works, the page
      // says why nothing is drawn instead of throwing.
      this.webgl = false;
      this.renderer = null;
      this.webglError = String(err && err.message ? err.message : err);
    }
    if (this.renderer) {
      this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
      this.renderer.outputColorSpace = THREE.SRGBColorSpace;
      this.renderer.domElement.setAttribute('aria-hidden', 'true');
      container.appendChild(this.renderer.domElement);
    }
    this.labels = new CSS2DRenderer();
    this.labels.domElement.className = 'label-layer';
    container.appendChild(this.labels.domElement);

    // Soft lighting: a sky/ground hemisphere for the ambient gradient plus one warm key
    // light from the front-left-above and a weak cool fill, so the character lines of the
    // style read as shading.
    this.scene.add(new THREE.HemisphereLight(0xf4f7ff, 0x5f5648, 1.25));
    const key = new THREE.DirectionalLight(0xfff4e5, 2.6);
    key.position.set(-4, 6, 5);
    this.scene.add(key);
    const fill = new THREE.DirectionalLight(0xdde8ff, 0.6);
    fill.position.set(5, 2, -4);
    this.scene.add(fill);

    this.grid = new THREE.GridHelper(20, 40, 0xb9bdc7, 0xd9dce3);
    this.scene.add(this.grid);

    this.controls = new OrbitControls(this.camera, this.labels.domElement);
    this.controls.enableDamping = false;
    this.controls.addEventListener('change', () => this.requestRender());
    // once the user has moved the camera, a resize keeps their view instead of re-framing
    this.userMoved = false;
    this.controls.addEventListener('start', () => {
      this.userMoved = true;
    });

    /** @type {THREE.Group | null} */
    this.lineup = null;
    /** name -> {mesh, loaded: Float32Array, source: Float32Array|null, label} */
    this.members = new Map();
    this.heatmap = false;
    this.heatScale = 0;
    this.updates = 0; // number of in-place geometry updates (for the test hook)
    this._pending = false;

    this._resize = () => this.resize();
    new ResizeObserver(this._resize).observe(container);
    this.resize();
  }

  resize() {
    const w = Math.max(1, this.container.clientWidth);
    const h = Math.max(1, this.container.clientHeight);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    if (this.renderer) this.renderer.setSize(w, h, false);
    this.labels.setSize(w, h);
    if (this.lineup && !this.userMoved) this.frame();
    this.requestRender();
  }

  requestRender() {
    if (this._pending) return;
    this._pending = true;
    requestAnimationFrame(() => {
      this._pending = false;
      this.renderNow();
    });
  }

  renderNow() {
    if (this.renderer) this.renderer.render(this.scene, this.camera);
    this.labels.render(this.scene, this.camera);
    this.layoutLabels();
  }

  /**
   * Labels never overlap: CSS2DRenderer has just put each label above its car (it writes
   * every label's transform on each render); the ones that would cover another are moved
   * up or down (labels.js) by one more translation after it.
   */
  layoutLabels() {
    if (!this.lineup) return;
    const els = [];
    this.lineup.traverse((o) => {
      if (o.isCSS2DObject && o.element.style.display !== 'none' && o.element.isConnected) els.push(o.element);
    });
    if (els.length < 2) return;
    const rects = els.map((el) => el.getBoundingClientRect());
    const dy = separate(rects, this.container.getBoundingClientRect());
    els.forEach((el, i) => {
      if (dy[i]) el.style.transform += ` translateY(${dy[i].toFixed(1)}px)`;
    });
  }

  /** Remove the current line-up from the scene and free its GPU buffers. */
  clear() {
    if (!this.lineup) return;
    this.scene.remove(this.lineup);
    this.lineup.traverse((o) => {
      if (o.isMesh) {
        o.geometry.dispose();
        // a fit's original with interior set aside has two materials (ghost.js): an
        // array here once threw, so the next view (a line-up, another fit) never loaded
        for (const m of [].concat(o.material)) m.dispose();
      }
      if (o.isCSS2DObject) o.element.remove();
    });
    this.lineup = null;
    this.members.clear();
    this.requestRender();
  }

  /**
   * Show a line-up GLB (as produced by lineup.gltf.lineup_to_glb: one named node per member).
   * @param {ArrayBuffer} glb
   * @returns {Promise<string[]>} member names in file order
   */
  async load(glb) {
    const gltf = await gltfLoader().parseAsync(glb, '');
    this.clear();
    const group = new THREE.Group();
    group.name = 'lineup';
    group.userData = { ...(gltf.scene.userData || {}) };
    // GLTFLoader turns a node with one primitive into a Mesh named after the node.
    const meshes = [];
    gltf.scene.traverse((o) => {
      if (o.isMesh) meshes.push(o);
    });
    gltf.scene.updateMatrixWorld(true);
    for (const [index, found] of onePerMember(meshes).entries()) {
      const src = plainPositions(found);
      // a member that wears a base-colour texture keeps it (white paint under it)
      const own = Array.isArray(src.material) ? src.material : [src.material];
      const maps = own.map((mat) => (mat && mat.map) || null);
      const paint = maps.some(Boolean) ? 0xffffff : MEMBER_PAINTS[index % MEMBER_PAINTS.length];
      const materials = maps.map((map) => new THREE.MeshStandardMaterial({
        color: paint,
        map,
        roughness: 0.55,
        metalness: 0.15,
        vertexColors: false,
      }));
      const mesh = new THREE.Mesh(src.geometry,
                                  materials.length === 1 ? materials[0] : materials);
      const seamAttr = src.geometry.getAttribute('_lineup_vertex');
      const seam = seamAttr ? Int32Array.from(seamAttr.array, Math.round) : null;
      mesh.name = src.name;
      mesh.userData = { ...src.userData, member: true };
      src.matrixWorld.decompose(mesh.position, mesh.quaternion, mesh.scale);
      const pos = mesh.geometry.getAttribute('position');
      pos.setUsage(THREE.DynamicDrawUsage);
      if (!mesh.geometry.getAttribute('normal')) mesh.geometry.computeVertexNormals();
      // The file's own colours (displacement colours if the job wrote them) are replaced by
      // ours: one colour attribute we own and rewrite on every re-mix.
      const n = pos.count;
      mesh.geometry.setAttribute('color', new THREE.BufferAttribute(new Float32Array(3 * n), 3));
      mesh.geometry.computeBoundingBox();
      const box = mesh.geometry.boundingBox;
      const el = document.createElement('div');
      el.className = 'member-label';
      el.textContent = src.name;
      const label = new CSS2DObject(el);
      label.position.set(
        (box.min.x + box.max.x) / 2,
        box.max.y + 0.06 * (box.max.y - box.min.y),
        (box.min.z + box.max.z) / 2,
      );
      label.center.set(0.5, 1);
      mesh.add(label);
      group.add(mesh);
      this.members.set(src.name, {
        mesh,
        label,
        paint,
        seam,
        // in mesh vertex order (a seam-split file's leading vertices are the mesh's own)
        loaded: Float32Array.from(seam ? pos.array.subarray(0, 3 * seamHead(seam)) : pos.array),
        source: null,
      });
    }
    this.lineup = group;
    this.scene.add(group);
    this.heatScale = 0;
    this.userMoved = false;
    this.frame();
    this.applyHeatmap();
    this.requestRender();
    return [...this.members.keys()];
  }

  /**
   * Show the style car beside its family: to the left of the line-up, on the same
   * ground, in a paint of its own, labelled; not a member (previews never move it).
   * @param {ArrayBuffer} glb one mesh (GET /v1/meshes/{id}/download?format=glb)
   * @param {string} name
   */
  async addStyle(glb, name) {
    const group = this.lineup;
    if (!group) return;
    const gltf = await gltfLoader().parseAsync(glb, '');
    let src = null;
    gltf.scene.traverse((o) => {
      if (o.isMesh && !src) src = o;
    });
    if (!src || this.lineup !== group) return; // another line-up was opened meanwhile
    const family = new THREE.Box3().setFromObject(this.lineup);
    const mesh = new THREE.Mesh(src.geometry, new THREE.MeshStandardMaterial({
      color: STYLE_PAINT, roughness: 0.35, metalness: 0.35,
    }));
    mesh.name = `style ${name}`;
    mesh.userData = { style: true };
    if (!mesh.geometry.getAttribute('normal')) mesh.geometry.computeVertexNormals();
    mesh.geometry.computeBoundingBox();
    const own = mesh.geometry.boundingBox;
    const width = own.max.x - own.min.x;
    mesh.position.set(
      family.min.x - 0.6 * width - own.max.x, // a clear gap: it is not one of them
      family.min.y - own.min.y,
      (family.min.z + family.max.z) / 2 - (own.min.z + own.max.z) / 2,
    );
    const el = document.createElement('div');
    el.className = 'member-label style-label';
    el.textContent = `style: ${name}`;
    const label = new CSS2DObject(el);
    label.position.set((own.min.x + own.max.x) / 2, own.max.y + 0.06 * (own.max.y - own.min.y),
      (own.min.z + own.max.z) / 2);
    label.center.set(0.5, 1);
    mesh.add(label);
    this.lineup.add(mesh);
    if (!this.userMoved) this.frame();
    this.requestRender();
  }

  /**
   * Point the camera at the whole line-up from a front three-quarter view, as close as
   * fits: the distance is refined until the projected bounding box fills ~90 % of the
   * narrower screen dimension (a bounding-sphere fit leaves a wide row tiny).
   */
  frame() {
    if (!this.lineup) return;
    const box = new THREE.Box3().setFromObject(this.lineup);
    const size = box.getSize(new THREE.Vector3());
    const centre = box.getCenter(new THREE.Vector3());
    const corners = [];
    for (const x of [box.min.x, box.max.x]) {
      for (const y of [box.min.y, box.max.y]) {
        for (const z of [box.min.z, box.max.z]) corners.push(new THREE.Vector3(x, y, z));
      }
    }
    const dir = new THREE.Vector3(0.32, 0.34, 1).normalize();
    let dist = Math.max(1e-6, size.length());
    const v = new THREE.Vector3();
    for (let it = 0; it < 8; it++) {
      this.camera.position.copy(centre).addScaledVector(dir, dist);
      this.camera.near = dist / 100;
      this.camera.far = dist * 100;
      this.camera.lookAt(centre);
      this.camera.updateMatrixWorld();
      this.camera.updateProjectionMatrix();
      let extent = 0;
      for (const c of corners) {
        v.copy(c).project(this.camera);
        extent = v.z > 1 ? 10 : Math.max(extent, Math.abs(v.x), Math.abs(v.y));
      }
      dist *= Math.min(4, Math.max(0.25, extent / 0.9));
    }
    this.controls.target.copy(centre);
    this.controls.update();
    this.grid.position.y = box.min.y;
    this.grid.scale.setScalar(Math.max(size.x, size.z) / 8);
    this.requestRender();
  }

  /**
   * The vertices each member came from (its prototype), for the displacement heat-map.
   * @param {string} name
   * @param {Float32Array} xyz flat positions, same vertex order and count as the member
   */
  setSource(name, xyz) {
    const m = this.members.get(name);
    if (!m || xyz.length !== m.loaded.length) return false;
    m.source = xyz;
    if (this.heatmap) this.applyHeatmap();
    return true;
  }

  /**
   * Re-mix result for one member: overwrite its position buffer in place (no new geometry,
   * no re-upload of the index buffer) and recompute normals.
   * @param {string} name
   * @param {ArrayLike<number>} xyz flat positions (n*3)
   */
  setPositions(name, xyz) {
    const m = this.members.get(name);
    if (!m) return false;
    const attr = m.mesh.geometry.getAttribute('position');
    if (xyz.length !== m.loaded.length) {
      throw new Error(`member ${name}: got ${xyz.length / 3} vertices, has ${m.loaded.length / 3}`);
    }
    spread(xyz, m.seam, attr.array);
    attr.needsUpdate = true;
    m.mesh.geometry.computeVertexNormals();
    m.mesh.geometry.computeBoundingSphere();
    this.updates += 1;
    if (this.heatmap) this.colourMember(m);
    this.requestRender();
    return true;
  }

  /**
   * Show the original mesh a member was made from as a see-through wireframe over it
   * (stylizations: the result is on the original's own vertices, so the member's index
   * buffer draws the original too).
   * @param {string} name
   * @param {Float32Array} xyz flat positions, same vertex order and count as the member
   */
  setGhost(name, xyz) {
    const m = this.members.get(name);
    if (!m || xyz.length !== m.loaded.length) return false;
    if (m.ghost) {
      m.mesh.remove(m.ghost);
      m.ghost.geometry.dispose();
      m.ghost.material.dispose();
    }
    const geom = new THREE.BufferGeometry();
    geom.setAttribute('position', new THREE.BufferAttribute(spread(xyz, m.seam), 3));
    if (m.mesh.geometry.index) geom.setIndex(m.mesh.geometry.index.clone());
    const ghost = new THREE.Mesh(geom, new THREE.MeshBasicMaterial({
      color: 0x3b6fd8, wireframe: true, transparent: true, opacity: 0.18, depthWrite: false,
    }));
    ghost.name = `${name} (original)`;
    ghost.userData = { ghost: true };
    m.mesh.add(ghost);
    m.ghost = ghost;
    this.requestRender();
    return true;
  }

  /** Whether a member shows its original as a wireframe (test hook). */
  hasGhost(name) {
    const m = this.members.get(name);
    return Boolean(m && m.ghost);
  }

  /** Put every member back to the positions of the loaded GLB. */
  resetPositions() {
    for (const [name, m] of this.members) this.setPositions(name, m.loaded);
  }

  setHeatmap(on) {
    this.heatmap = Boolean(on);
    this.applyHeatmap();
  }

  /** Whether every member has its source vertices (needed for the heat-map). */
  hasSources() {
    return this.members.size > 0 && [...this.members.values()].every((m) => m.source);
  }

  applyHeatmap() {
    if (this.heatmap && this.hasSources() && !this.heatScale) {
      // One scale for the whole line-up, fixed while tuning, so colours compare between
      // members and a slider move shows as more or less colour: the 99th percentile of
      // the loaded line-up's displacement, as lineup.gltf does.
      let all = [];
      for (const m of this.members.values()) all = all.concat(Array.from(displacement(m.loaded, m.source)));
      this.heatScale = quantile(all, 0.99) || 1e-9;
    }
    for (const m of this.members.values()) this.colourMember(m);
    this.requestRender();
  }

  colourMember(m) {
    const on = this.heatmap && Boolean(m.source);
    const mats = Array.isArray(m.mesh.material) ? m.mesh.material : [m.mesh.material];
    for (const mat of mats) {
      if (mat.vertexColors !== on) {
        mat.vertexColors = on;
        mat.color.set(on ? 0xffffff : m.paint || BODY);
        mat.needsUpdate = true;
      }
    }
    if (!on) return;
    const pos = m.mesh.geometry.getAttribute('position').array;
    const d = displacement(pos.subarray(0, m.loaded.length), m.source);
    const col = m.mesh.geometry.getAttribute('color');
    const c = new THREE.Color();
    for (let j = 0; j < col.count; j++) {
      const [r, g, b] = viridis(d[m.seam ? m.seam[j] : j] / this.heatScale);
      c.setRGB(r, g, b, THREE.SRGBColorSpace); // stored linear, as three.js expects
      col.setXYZ(j, c.r, c.g, c.b);
    }
    col.needsUpdate = true;
  }

  /**
   * Positions of the first mesh of a GLB (a single-mesh download), in mesh vertex order.
   * @param {ArrayBuffer} glb
   * @returns {Promise<Float32Array>}
   */
  static async firstPositions(glb) {
    const gltf = await gltfLoader().parseAsync(glb, '');
    let found = null;
    gltf.scene.traverse((o) => {
      if (!found && o.isMesh) found = o;
    });
    if (!found) throw new Error('the GLB has no mesh');
    const pos = found.geometry.getAttribute('position').array;
    const seam = found.geometry.getAttribute('_lineup_vertex');
    // a seam-split file: its leading vertices are the mesh's own, in mesh order
    const xyz = Float32Array.from(seam ? pos.subarray(0, 3 * seamHead(seam.array)) : pos);
    found.geometry.dispose();
    return xyz;
  }

  /** Read-only summary of the scene graph (for the test hook and the caption). */
  summary() {
    const out = [];
    if (!this.lineup) return out;
    this.lineup.traverse((o) => {
      if (o.isMesh && o.userData.member) {
        const pos = o.geometry.getAttribute('position');
        out.push({
          name: o.name,
          vertices: pos.count,
          // same geometry uuid + higher version = the buffer was updated in place
          geometry: o.geometry.uuid,
          positionVersion: pos.version,
          vertexColors: Boolean(o.material.vertexColors),
          label: o.children.some((c) => c.isCSS2DObject),
          extras: JSON.parse(JSON.stringify(o.userData || {})),
        });
      }
    });
    return out;
  }

  /** A copy of a member's current position buffer. */
  positions(name) {
    const m = this.members.get(name);
    if (!m) return null;
    const pos = m.mesh.geometry.getAttribute('position').array;
    return Array.from(pos.subarray(0, m.loaded.length)); // mesh vertex order
  }
}
