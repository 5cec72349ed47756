// The fit's original as the studio draws it (service/studio/ghost.js originalGeometry),
// in node: for each GLB on argv, one JSON line with the merged geometry's face count and
// the positions of every face's three corners in face order. Run by test_studio_units.py.
import { readFileSync } from 'node:fs';
import { gltfLoader } from '../../service/studio/gltf.js';
import { originalGeometry } from '../../service/studio/ghost.js';

for (const path of process.argv.slice(2)) {
  const data = readFileSync(path);
  const buf = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  const gltf = await gltfLoader().parseAsync(buf, '');
  const g = originalGeometry(gltf.scene);
  const p = g.getAttribute('position');
  const corners = [];
  for (let k = 0; k < g.index.count; k++) {
    const i = g.index.getX(k);
    corners.push([p.getX(i), p.getY(i), p.getZ(i)]);
  }
  let parts = 0;
  gltf.scene.traverse((o) => { if (o.isMesh) parts += 1; });
  console.log(JSON.stringify({ path, parts, faces: g.index.count / 3, corners }));
}
