// End-to-end test of the interior a fit sets aside, as the studio draws it (headless
// Chromium via playwright-core, Debian's /usr/bin/chromium), run by
// tests/studio/test_studio_e2e.py against the real service and a real worker.
// Environment:
//
//   STUDIO_URL, STUDIO_API_KEY, STUDIO_SHOTS, STUDIO_WORK   as for e2e.mjs
//   STUDIO_ASSEMBLY  a GLB assembly: a car's shell in two bodies with an engine block
//                    between them in face order (each body its own node and material)
//   STUDIO_EXPECT    JSON, known from how the assembly was built: faces, interiorFaces,
//                    interiorRanges, groups (index units), areaFraction, interiorBox and
//                    skinBox (the engine's and the shell's bounds), bodies
//
// The flow: upload the assembly -> "will be fitted" -> Fit (keyboard) -> the job's
// report sets aside exactly the engine's faces -> the view's original (the ghost) is one
// mesh whose geometry groups are those faces on the second, dimmed material and the rest
// on the first, with the looks ghost.js gives them; the dimmed triangles lie where the
// engine is (so the download was drawn in the report's face order) and number the
// report's interior faces -> the panel and the caption say what was set aside -> it
// shows: hidden with its checkbox, the canvas changes, and only inside the engine's
// projected box -> "Show the fit" (the fitted mesh's record, not the job) draws the
// same groups.
// Last stdout line: a JSON summary for pytest.

import path from 'node:path';
import {
  env, finish, launchStudioBrowser, recordFailure, signIn, startRun, studioPage,
} from './harness.mjs';

const URL_ = env('STUDIO_URL');
const KEY = env('STUDIO_API_KEY');
const ASSEMBLY = env('STUDIO_ASSEMBLY');
const EXPECT = JSON.parse(env('STUDIO_EXPECT'));
const SHOTS = env('STUDIO_SHOTS');
const WORK = env('STUDIO_WORK');
const JOB_TIMEOUT_MS = Number(process.env.STUDIO_JOB_TIMEOUT_MS || '120000');

const { t0, log, summary, step, check } = startRun('interior-e2e');
const consoleErrors = [];
const same = (a, b) => JSON.stringify(a) === JSON.stringify(b);

const { context, profile } = await launchStudioBrowser(WORK);

try {
  const page = await studioPage(context, consoleErrors);
  const stats = () => page.evaluate(() => window.__studio.stats());
  const viewMeshes = () => page.evaluate(() => window.__studio.viewMeshes());
  const apiGet = (p) => page.evaluate(async ([u, key]) => {
    const r = await fetch(new URL(u, location.href), { headers: { Authorization: `Bearer ${key}` } });
    return r.json();
  }, [`../${p.replace(/^\//, '')}`, KEY]);
  const cell = (key) => page.locator(`#fit-report-rows tr[data-key="${key}"] td`).innerText();
  const shownWithOriginal = (pred) => page.waitForFunction(([jobId, fromRecord]) => {
    const f = window.__studio.stats().fitShown;
    return f && f.original && (fromRecord ? f.jobId === null : f.jobId === jobId);
  }, pred, { timeout: 20000 });

  // ---------------------------------------------------------------- sign in, upload
  await signIn(page, URL_, KEY);
  const chooser = page.waitForEvent('filechooser');
  await page.locator('#choose-files').focus();
  await page.keyboard.press('Enter');
  await (await chooser).setFiles(ASSEMBLY);
  await page.locator('#status', { hasText: `Uploaded ${path.basename(ASSEMBLY)}` }).waitFor();
  const name = path.basename(ASSEMBLY).replace(/\.[^.]+$/, '');
  await page.waitForFunction(
    (x) => document.getElementById('style-select').selectedOptions[0]?.textContent.startsWith(x), name);
  const meshId = await page.locator('#style-select').inputValue();
  const rec = await apiGet(`/v1/meshes/${meshId}`);
  check(rec.n_faces === EXPECT.faces, `the upload has the assembly's ${EXPECT.faces} faces (${rec.n_faces})`);
  // the original's download (what the ghost draws): its triangles per glTF primitive
  // (one per material run where the download wears materials, lineup/gltf.py; the
  // service's mesh download is the bare mesh, one primitive: recorded, not required)
  const primitives = await page.evaluate(async ([u, key]) => {
    const r = await fetch(new URL(u, location.href), { headers: { Authorization: `Bearer ${key}` } });
    const buf = await r.arrayBuffer();
    const n = new DataView(buf).getUint32(12, true); // chunk 0 (JSON) after the 12-byte header
    const doc = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 20, n)));
    return doc.meshes.flatMap((m) => m.primitives.map((p) => doc.accessors[p.indices].count / 3));
  }, [`../v1/meshes/${meshId}/download?format=glb`, KEY]);
  check(primitives.reduce((a, b) => a + b, 0) === EXPECT.faces,
    `the original downloads whole: ${JSON.stringify(primitives)} triangles per primitive`);
  await page.locator('#style-fit[data-fit="will-be-fitted"]').waitFor();
  step('uploaded', { meshId, faces: rec.n_faces, primitives });

  // ---------------------------------------------------------------- the fit, as a user runs it
  await page.locator('#fit-style').focus();
  await page.keyboard.press('Enter');
  const fitJob = await page.waitForFunction(() => {
    const j = window.__studio.stats().jobs.find((x) => x.kind === 'fit');
    return j && ['succeeded', 'failed', 'canceled'].includes(j.status) ? j : null;
  }, null, { timeout: JOB_TIMEOUT_MS, polling: 250 }).then((h) => h.jsonValue());
  check(fitJob.status === 'succeeded', `the fit job succeeded (${fitJob.status})`);
  await shownWithOriginal([fitJob.id, false]);
  const job = await apiGet(`/v1/jobs/${fitJob.id}`);
  const report = job.result.extra.report;
  const interior = report.interior;
  check(report.passed, 'the fit passed');
  check(interior.interior_faces === EXPECT.interiorFaces && interior.faces === EXPECT.faces,
    `the report sets aside the engine's ${EXPECT.interiorFaces} of ${EXPECT.faces} faces: ${interior.summary}`);
  check(same(interior.interior_ranges, EXPECT.interiorRanges) && interior.ranges_complete,
    `its ranges are the engine's faces: ${JSON.stringify(interior.interior_ranges)}`);
  check(Math.abs(interior.interior_area_fraction - EXPECT.areaFraction) < 1e-6,
    `area share ${interior.interior_area_fraction} vs ${EXPECT.areaFraction}`);
  step('fitted', { job: fitJob.id, ranges: interior.interior_ranges });

  // ---------------------------------------------------------------- the original in the view
  const looks = await page.evaluate(async () => {
    const g = await import(new URL('ghost.js', location.href).href);
    return { original: g.ORIGINAL_LOOK, interior: g.INTERIOR_LOOK };
  });
  check(looks.interior.opacity < looks.original.opacity, 'the interior\'s lines are fainter than the skin\'s');
  /** The original's groups and materials as drawn: the report's ranges, dimmed. */
  async function checkOriginal(label) {
    const meshes = await viewMeshes();
    const originals = meshes.filter((m) => m.role === 'original');
    check(originals.length === 1 && meshes.filter((m) => m.role === 'member').length === 1,
      `${label}: the fit and one original in the view: ${JSON.stringify(meshes.map((m) => [m.role, m.name]))}`);
    const o = originals[0];
    check(o.visible, `${label}: the original is shown`);
    check(same(o.groups, EXPECT.groups), `${label}: the original's groups ${JSON.stringify(o.groups)} `
      + `are the report's ranges (expected ${JSON.stringify(EXPECT.groups)})`);
    const [skin, dim] = o.materials;
    check(o.materials.length === 2, `${label}: two materials (${o.materials.length})`);
    const looksAs = (m, look) => m.color === look.color && m.opacity === look.opacity
      && m.depthTest === look.depthTest && m.wireframe && m.transparent;
    check(looksAs(skin, looks.original), `${label}: the skin's material: ${JSON.stringify(skin)}`);
    check(looksAs(dim, looks.interior), `${label}: the interior's material: ${JSON.stringify(dim)}`);
    // the interior lies inside the car, behind the solid fit from every side: drawn
    // depth-tested it would never show (measured: not one pixel of the view changed)
    check(dim.depthTest === false && skin.depthTest === true, `${label}: the interior is drawn through the fit`);
    const dimmed = o.groups.filter((g) => g[2] === 1).reduce((n, g) => n + g[1] / 3, 0);
    const total = o.groups.reduce((n, g) => n + g[1] / 3, 0);
    check(dimmed === interior.interior_faces && o.dimmedFaces === dimmed,
      `${label}: ${dimmed} dimmed triangles = the report's ${interior.interior_faces}`);
    check(total === EXPECT.faces, `${label}: the groups cover the ${EXPECT.faces} faces (${total})`);
    // where the dimmed triangles are: the engine block's box, in the upload's own
    // coordinates (float32 positions: 1e-5 of the diagonal); the rest spans the shell
    const tol = 1e-5 * EXPECT.diagonal;
    const near = (a, b) => a.every((c, k) => c.every((x, i) => Math.abs(x - b[k][i]) <= tol));
    const boxes = o.groupBoxes;
    const dimBoxes = boxes.filter((_, i) => o.groups[i][2] === 1);
    check(dimBoxes.length === 1 && near(dimBoxes[0], EXPECT.interiorBox),
      `${label}: the dimmed triangles are the engine's: ${JSON.stringify(dimBoxes)} vs ${JSON.stringify(EXPECT.interiorBox)}`);
    const skinBoxes = boxes.filter((_, i) => o.groups[i][2] === 0);
    const union = [0, 1].map((k) => [0, 1, 2].map((i) => (k ? Math.max : Math.min)(...skinBoxes.map((b) => b[k][i]))));
    check(near(union, EXPECT.skinBox), `${label}: the others span the shell: ${JSON.stringify(union)}`);
    return o;
  }
  const fromJob = await checkOriginal('the fit job');
  // what the page says: the panel's row and the caption
  const th = await page.locator('#fit-report-rows tr[data-key="interior"] th').innerText();
  const text = await cell('interior');
  const pct = (100 * EXPECT.areaFraction).toFixed(1);
  const bodies = EXPECT.bodies.filter((b) => b.interior_faces).map((b) => `${b.body} ${b.interior_faces}/${b.faces}`).join(', ');
  check(th === 'Interior set aside'
    && text === `${EXPECT.interiorFaces} of ${EXPECT.faces} faces (${pct} % of the area); from ${bodies}`,
  `the panel's row: ${th}: ${text}`);
  const caption = await page.locator('#viewer-caption').innerText();
  check(caption.includes(`The interior set aside (${EXPECT.interiorFaces} faces) shows through it in dark grey.`),
    `the caption: ${caption}`);
  await page.locator('#viewer').scrollIntoViewIfNeeded();
  await page.screenshot({ path: path.join(SHOTS, 'studio-fit-interior.png') });
  step('the interior dimmed in the view', { groups: fromJob.groups, panel: text });

  // ---------------------------------------------------------------- it shows (pixels)
  // The interior lies inside the car, behind the solid fit from every side: drawn, it
  // must change pixels of the view, and only where the engine block projects. Two
  // screenshots of the canvas, the interior shown and hidden with its checkbox
  // (keyboard), compared in the page; depth-tested, as before, not one pixel changed.
  const canvas = page.locator('#viewport canvas').first();
  const frames = () => page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  const interiorShown = (on) => page.waitForFunction((x) => {
    const o = window.__studio.viewMeshes().find((m) => m.role === 'original');
    return o && o.materials[1] && o.materials[1].visible === x;
  }, on);
  const shot = async () => { await frames(); return (await canvas.screenshot()).toString('base64'); };
  /** Pixels whose largest channel change exceeds 8 levels, their box, the largest change. */
  const compare = (a, b) => page.evaluate(async ([pa, pb]) => {
    const pixels = async (b64) => {
      const img = new Image();
      img.src = `data:image/png;base64,${b64}`;
      await img.decode();
      const c = document.createElement('canvas');
      [c.width, c.height] = [img.width, img.height];
      const g = c.getContext('2d');
      g.drawImage(img, 0, 0);
      return { w: img.width, d: g.getImageData(0, 0, img.width, img.height).data };
    };
    const [x, y] = [await pixels(pa), await pixels(pb)];
    let n = 0;
    let max = 0;
    const box = [[Infinity, Infinity], [-Infinity, -Infinity]];
    for (let i = 0; i < x.d.length; i += 4) {
      const d = Math.max(...[0, 1, 2].map((k) => Math.abs(x.d[i + k] - y.d[i + k])));
      max = Math.max(max, d);
      if (d <= 8) continue;
      n += 1;
      const [px, py] = [(i / 4) % x.w, Math.floor(i / 4 / x.w)];
      box[0] = [Math.min(box[0][0], px), Math.min(box[0][1], py)];
      box[1] = [Math.max(box[1][0], px + 1), Math.max(box[1][1], py + 1)];
    }
    return { changed: n, max, box };
  }, [a, b]);
  check(await page.locator('#show-interior-row').isVisible(), 'the interior\'s checkbox is offered');
  const withInterior = await shot();
  await page.locator('#show-interior').focus();
  await page.keyboard.press('Space');
  await interiorShown(false);
  const without = await shot();
  const seen = await compare(withInterior, without);
  const o = (await viewMeshes()).find((m) => m.role === 'original');
  const [engineOnScreen] = o.groupScreenBoxes.filter((_, i) => o.groups[i][2] === 1);
  // in whole pixels (box: [first, past-the-last)), and 1 px more for the antialiased
  // edge of a line that runs along the box's border
  const inside = seen.box[0].every((v, i) => v >= Math.floor(engineOnScreen[0][i]) - 1)
    && seen.box[1].every((v, i) => v <= Math.ceil(engineOnScreen[1][i]) + 1);
  // a channel changes by opacity x (paint - line colour): 0.3 x (>= 130 - 59) > 20 on
  // the lit paint; more than 8 levels on some pixels is the least to call it visible
  check(seen.changed > 0, `the interior changes pixels of the view: ${JSON.stringify(seen)}`);
  check(inside, `only where the engine projects: ${JSON.stringify(seen.box)} in ${JSON.stringify(engineOnScreen)}`);
  await page.keyboard.press('Space');
  await interiorShown(true);
  const back = await compare(withInterior, await shot());
  check(back.changed === 0, `shown again, the view is as before: ${JSON.stringify(back)}`);
  step('the interior shows through the fit', { pixels: seen, engineOnScreen });

  // ---------------------------------------------------------------- from the fitted mesh's record
  await page.locator('#show-fit').waitFor({ state: 'visible' });
  await page.locator('#show-fit').focus();
  await page.keyboard.press('Enter');
  await shownWithOriginal([null, true]);
  check((await stats()).fitShown.fittedId === job.result.extra.mesh_id, 'the fit in use is shown');
  await checkOriginal('"Show the fit"');
  check((await cell('interior')) === text, 'the panel says the same');
  step('"Show the fit" from the record');

  check(consoleErrors.length === 0, `no console errors: ${JSON.stringify(consoleErrors)}`);
  summary.ok = true;
  summary.report = { interior, passed: report.passed };
  summary.panel = text;
  summary.seconds = (Date.now() - t0) / 1000;
} catch (err) {
  await recordFailure(summary, context, err, path.join(WORK, 'interior-failure.png'),
    { note: '#style-fit', caption: '#viewer-caption' });
  summary.consoleErrors = consoleErrors;
  log('console errors', JSON.stringify(consoleErrors));
} finally {
  await finish(summary, context, profile);
}
