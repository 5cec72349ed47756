// The studio's viewer (service/studio/viewer.js) on textured and compressed GLBs, in
// Chromium: a tiny static server gives the page the studio's own URLs (/studio/... and
// /studio/vendor/three/ from node_modules/three, as studio_mount.py serves them). For
// each GLB on argv: the member names, whether each wears its texture, its vertex
// counts (mesh and file), and a re-mix (every position x2) read back. One JSON line.
// Run by tests/studio/test_studio_textured.py.
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { launchStudioBrowser } from './harness.mjs';

const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const files = process.argv.slice(2);
const TYPES = { '.js': 'text/javascript', '.html': 'text/html', '.wasm': 'application/wasm',
                '.glb': 'model/gltf-binary' };
const PAGE = `<!doctype html><html><head><meta charset="utf-8"><script type="importmap">
{"imports": {"three": "./vendor/three/build/three.module.js",
             "three/addons/": "./vendor/three/examples/jsm/"}}</script></head>
<body><div id="view" style="width:640px;height:400px"></div><script type="module">
import { LineupViewer } from './viewer.js';
window.check = async (url) => {
  const v = new LineupViewer(document.getElementById('view'));
  let names;
  try {
    names = await v.load(await (await fetch(url)).arrayBuffer());
  } catch (e) {
    return { error: String(e && e.stack ? e.stack : (e && e.message) || JSON.stringify(e)) };
  }
  const out = [];
  for (const name of names) {
    const m = v.members.get(name);
    const mesh = v.positions(name);
    const file = m.mesh.geometry.getAttribute('position');
    v.setPositions(name, mesh.map((x) => 2 * x));
    const again = v.positions(name);
    const lo = [0, 1, 2].map((c) => Math.min(...mesh.filter((_, i) => i % 3 === c)));
    const hi = [0, 1, 2].map((c) => Math.max(...mesh.filter((_, i) => i % 3 === c)));
    out.push({ name, textured: Boolean(m.mesh.material.map), n: mesh.length / 3, lo, hi,
               at: m.mesh.position.toArray(),
               fileVertices: file.count, doubled: again.every((x, i) => x === 2 * mesh[i]),
               copiesFollow: m.seam ? Array.from(m.seam).every((s, j) =>
                 file.array[3 * j] === again[3 * s]) : null });
  }
  return out;
};
window.ready = true;
</script></body></html>`;

const server = http.createServer((req, res) => {
  const url = decodeURIComponent(req.url.split('?')[0]);
  let file = null;
  if (url === '/studio/page.html') {
    res.writeHead(200, { 'content-type': 'text/html' });
    return res.end(PAGE);
  }
  if (url.startsWith('/studio/vendor/three/')) file = path.join(REPO, 'node_modules/three', url.slice(21));
  else if (url.startsWith('/studio/')) file = path.join(REPO, 'service/studio', url.slice(8));
  else if (url.startsWith('/glb/')) file = files[Number(url.slice(5))];
  if (!file || !fs.existsSync(file)) {
    res.writeHead(404);
    return res.end();
  }
  res.writeHead(200, { 'content-type': TYPES[path.extname(file)] || 'application/octet-stream' });
  fs.createReadStream(file).pipe(res);
});
await new Promise((r) => server.listen(0, '127.0.0.1', r));
const base = `http://127.0.0.1:${server.address().port}`;
const work = fs.mkdtempSync(path.join(os.tmpdir(), 'lineup-viewer-'));
const { context } = await launchStudioBrowser(work);
const result = {};
try {
  const page = context.pages()[0] || (await context.newPage());
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(`${base}/studio/page.html`);
  await page.waitForFunction(() => window.ready === true, null, { timeout: 30000 });
  for (const [i, f] of files.entries()) {
    result[path.basename(f)] = await page.evaluate((u) => window.check(u), `${base}/glb/${i}`);
  }
  result.errors = errors;
} catch (err) {
  result.error = String(err && err.stack ? err.stack : err);
} finally {
  await context.close();
  server.close();
  fs.rmSync(work, { recursive: true, force: true });
}
console.log(JSON.stringify(result));
