// Parse GLB files with the studio's loader (service/studio/gltf.js) in node: for each
// file on argv, one JSON line with each mesh's vertex count and its positions' bounds
// (after the node transforms, as the studio shows them). Run by test_studio_units.py.
import { readFileSync } from 'node:fs';
import * as THREE from 'three';
import { gltfLoader } from '../../service/studio/gltf.js';

for (const path of process.argv.slice(2)) {
  const data = readFileSync(path);
  const buf = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  const gltf = await gltfLoader().parseAsync(buf, '');
  gltf.scene.updateMatrixWorld(true);
  const meshes = [];
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    const box = new THREE.Box3().setFromObject(o);
    meshes.push({ name: o.name, vertices: o.geometry.attributes.position.count,
                  uv: Boolean(o.geometry.attributes.uv), min: box.min.toArray(), max: box.max.toArray() });
  });
  console.log(JSON.stringify({ path, meshes }));
}
