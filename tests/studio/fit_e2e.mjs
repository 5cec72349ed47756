// End-to-end test of "any car in" in the studio (headless Chromium via playwright-core,
// Debian's /usr/bin/chromium), run by tests/studio/test_studio_e2e.py against the real
// service and a real worker. Environment:
//
//   STUDIO_URL, STUDIO_API_KEY, STUDIO_SHOTS, STUDIO_WORK   as for e2e.mjs
//   STUDIO_FOREIGN   an OBJ car of another connectivity (a built-in car re-meshed, Z-up, mm)
//   STUDIO_BALL      an OBJ sphere (not a car: its fit is refused)
//   STUDIO_N_FAMILY  vertex count of the built-in family (what a fitted mesh has)
//
// The flow: upload the foreign car -> "will be fitted" before any line-up -> Fit ->
// the report panel shows the job's report, the view holds the fitted mesh (solid) and
// the original (wireframe, placed by the report's similarity), the toggle hides it ->
// Start line-up uses the fitted mesh (no second fit) -> Start line-up on a sphere fits
// it first, the fit is refused, its report and reason are shown and no line-up starts. Last stdout line: a JSON summary for pytest.

import fs from 'node:fs';
import path from 'node:path';
import { chromium } from 'playwright-core';

const env = (k) => {
  const v = process.env[k];
  if (v === undefined) throw new Error(`${k} is not set`);
  return v;
};
const URL_ = env('STUDIO_URL');
const KEY = env('STUDIO_API_KEY');
const FOREIGN = env('STUDIO_FOREIGN');
const BALL = env('STUDIO_BALL');
const SHOTS = env('STUDIO_SHOTS');
const WORK = env('STUDIO_WORK');
const N_FAMILY = Number(env('STUDIO_N_FAMILY'));
const JOB_TIMEOUT_MS = Number(process.env.STUDIO_JOB_TIMEOUT_MS || '150000');

const t0 = Date.now();
const log = (...a) => console.error(`[fit-e2e ${((Date.now() - t0) / 1000).toFixed(1)}s]`, ...a);
function check(cond, msg) {
  if (!cond) throw new Error(`assertion failed: ${msg}`);
}
const summary = { steps: [] };
const step = (name, extra = {}) => {
  summary.steps.push({ name, t: (Date.now() - t0) / 1000, ...extra });
  log(name, Object.keys(extra).length ? JSON.stringify(extra) : '');
};
const consoleErrors = [];

const profile = fs.mkdtempSync(path.join(WORK, 'chromium-profile-'));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: '/usr/bin/chromium',
  headless: true,
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
    '--no-first-run', '--disable-component-update', '--disable-sync'],
  viewport: { width: 1280, height: 800 },
  deviceScaleFactor: 1,
});

try {
  const page = context.pages()[0] || (await context.newPage());
  page.setDefaultTimeout(20000);
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  page.on('pageerror', (e) => consoleErrors.push(`pageerror: ${e.message}`));
  const choosers = [];
  page.on('filechooser', (fc) => choosers.push(fc));
  const stats = () => page.evaluate(() => window.__studio.stats());
  const viewMeshes = () => page.evaluate(() => window.__studio.viewMeshes());
  /** GET from the API with the tab's key: the numbers the page must agree with. */
  const apiGet = (p) => page.evaluate(async ([u, key]) => {
    const r = await fetch(new URL(u, location.href), { headers: { Authorization: `Bearer ${key}` } });
    return r.json();
  }, [`../${p.replace(/^\//, '')}`, KEY]);
  async function tabTo(id, max = 60) {
    for (let i = 0; i < max; i++) {
      if ((await page.evaluate(() => document.activeElement && document.activeElement.id)) === id) return;
      await page.keyboard.press('Tab');
    }
    throw new Error(`Tab never reached #${id}`);
  }
  async function upload(file) {
    const n = choosers.length;
    await page.locator('#choose-files').focus();
    await page.keyboard.press('Enter');
    for (let i = 0; i < 100 && choosers.length === n; i++) await page.waitForTimeout(50);
    check(choosers.length === n + 1, 'Enter on "Choose files" opens the file dialog');
    await choosers[n].setFiles(file);
    const name = path.basename(file).replace(/\.[^.]+$/, '');
    await page.locator('#status', { hasText: `Uploaded ${path.basename(file)}` }).waitFor();
    await page.waitForFunction(
      (x) => document.getElementById('style-select').selectedOptions[0]?.textContent.startsWith(x), name);
    return page.locator('#style-select').inputValue();
  }
  const jobIds = async (kind) => (await stats()).jobs.filter((j) => kind === j.kind).map((j) => j.id);
  const waitNewJob = (kind, old) => page.waitForFunction(([k, ids]) => {
    const j = window.__studio.stats().jobs.find((x) => x.kind === k && !ids.includes(x.id));
    return j && ['succeeded', 'failed', 'canceled'].includes(j.status) ? j : null;
  }, [kind, old], { timeout: JOB_TIMEOUT_MS, polling: 250 }).then((h) => h.jsonValue());

  // ---------------------------------------------------------------- sign in, upload
  await page.goto(URL_);
  await page.waitForFunction(() => window.__studio !== undefined);
  await page.keyboard.type(KEY);
  await page.keyboard.press('Enter');
  await page.locator('#studio').waitFor({ state: 'visible' });
  await page.locator('#set-select option[value="builtin"]').waitFor({ state: 'attached' });
  const foreignId = await upload(FOREIGN);
  const foreign = await apiGet(`/v1/meshes/${foreignId}`);
  const set = await apiGet('/v1/prototype-sets/builtin');
  check(foreign.topology_id !== set.topology_id, 'the upload has another connectivity (API)');

  // "will be fitted", before any line-up or fit was asked for
  const note = page.locator('#style-fit');
  await page.locator('#style-fit[data-fit="will-be-fitted"]').waitFor();
  const noteText = await note.innerText();
  check(/^Will be fitted/.test(noteText), `the note says "will be fitted": ${noteText}`);
  check(!/error|mismatch/i.test(noteText), 'not shown as an error');
  const tag = page.locator(`#mesh-rows tr[data-mesh-id="${foreignId}"] .fit-tag`);
  check((await tag.textContent()).trim() === 'will be fitted', 'the mesh row is tagged "will be fitted"');
  check(await page.locator('#lineup-error').isHidden(), 'no error shown');
  check((await stats()).jobs.every((j) => !['fit', 'lineup'].includes(j.kind)), 'no fit or line-up asked for yet');
  check(await page.locator('#fit-style').isVisible(), 'the Fit button is offered');
  check((await page.locator('#fit-up').inputValue()) === 'auto'
    && (await page.locator('#fit-unit').inputValue()) === 'auto', 'axes and unit are detected by default');
  step('will be fitted', { note: noteText });

  // ---------------------------------------------------------------- fit (keyboard)
  await tabTo('fit-style');
  await page.keyboard.press('Enter');
  const fitJob = await waitNewJob('fit', []);
  check(fitJob.status === 'succeeded', `the fit job succeeded (${fitJob.status})`);
  check(fitJob.liveEvents > 0, 'the fit was followed on its event stream');
  await page.waitForFunction((id) => {
    const f = window.__studio.stats().fitShown;
    return f && f.jobId === id && f.original;
  }, fitJob.id, { timeout: 20000 });
  const job = await apiGet(`/v1/jobs/${fitJob.id}`);
  const report = job.result.extra.report;
  const fitted = await apiGet(`/v1/meshes/${job.result.extra.mesh_id}`);
  check(fitted.fitted_from === foreignId, 'the fitted mesh records its original');

  // the view: the fitted mesh solid (a member, the family's vertex count) and the
  // original as a wireframe ghost, with the upload's own vertex count
  const meshes = await viewMeshes();
  const members = meshes.filter((m) => m.role === 'member');
  const originals = meshes.filter((m) => m.role === 'original');
  check(members.length === 1 && originals.length === 1, `two meshes in the view: ${JSON.stringify(meshes)}`);
  check(members[0].vertices === N_FAMILY && !members[0].wireframe, 'the fitted mesh: solid, family connectivity');
  check(originals[0].vertices === foreign.n_vertices && originals[0].wireframe && originals[0].transparent,
    'the original: its own vertices, a see-through wireframe');
  // the similarity puts the original where the fit is: the two boxes agree to a few % of
  // the diagonal (the input came in Z-up millimetres, ~1000x larger, rotated)
  const [a, b] = [members[0].box, originals[0].box];
  const diag = Math.hypot(...a[1].map((x, i) => x - a[0][i]));
  const off = Math.max(...[0, 1].flatMap((k) => [0, 1, 2].map((i) => Math.abs(a[k][i] - b[k][i]))));
  check(off < 0.05 * diag, `the original lies on the fit (box corners ${off} apart, diagonal ${diag})`);

  // the report panel: the job's own numbers, formatted
  const cell = (key) => page.locator(`#fit-report-rows tr[data-key="${key}"] td`).innerText();
  const pct = async (key) => Number((await cell(key)).replace(/[^\d.eE-]+/g, ' ').trim().split(' ')[0]);
  const shown = {
    verdict: await cell('verdict'),
    chamfer: await pct('chamfer'),
    hausdorff: await pct('hausdorff'),
    normals: await cell('normal_deviation_deg'),
    flipped: Number(await cell('flipped_faces')),
    degenerate: Number(await cell('degenerate_faces')),
    unit: await cell('unit'),
    axes: await cell('axes'),
    seconds: await pct('seconds'),
  };
  check(shown.verdict === 'passed' && report.passed, `verdict ${shown.verdict}`);
  check(Math.abs(shown.chamfer - 100 * report.chamfer) <= 5e-4 + 1e-9, `Chamfer ${shown.chamfer} vs ${report.chamfer}`);
  check(Math.abs(shown.hausdorff - 100 * report.hausdorff) <= 5e-4 + 1e-9, `Hausdorff ${shown.hausdorff}`);
  check(shown.normals.startsWith(`${report.normal_deviation_deg.toFixed(2)}°`), `normals ${shown.normals}`);
  check(shown.flipped === report.flipped_faces && shown.degenerate === report.degenerate_faces, 'face counts');
  check(shown.unit.startsWith(report.unit) && shown.axes === `up ${report.up_axis}, forward ${report.forward_axis}`,
    `frame ${shown.unit} / ${shown.axes}`);
  check(Math.abs(shown.seconds - report.seconds.total) <= 0.05 + 1e-9, `time ${shown.seconds}`);
  step('fit shown', { job: fitJob.id, shown });

  await page.evaluate(() => window.scrollTo(0, 0));
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  fs.mkdirSync(SHOTS, { recursive: true });
  await page.screenshot({ path: path.join(SHOTS, 'studio-fit.png') });

  // the toggle hides and shows the original (Space on the checkbox)
  await tabTo('show-original');
  await page.keyboard.press('Space');
  check((await viewMeshes()).find((m) => m.role === 'original').visible === false, 'toggle off hides the original');
  await page.keyboard.press('Space');
  check((await viewMeshes()).find((m) => m.role === 'original').visible === true, 'toggle on shows it again');

  // ---------------------------------------------------------------- the line-up reuses it
  await page.locator('#style-fit[data-fit="fitted"]').waitFor();
  check((await page.locator('#style-select').inputValue()) === foreignId, 'the original stays the picked style');
  const fitsBefore = await jobIds('fit');
  await page.locator('#start-lineup').focus(); // back up the page: the form is above the panel
  await page.keyboard.press('Enter');
  const lineup = await waitNewJob('lineup', []);
  check(lineup.status === 'succeeded', `the line-up succeeded (${lineup.status})`);
  const lineupJob = await apiGet(`/v1/jobs/${lineup.id}`);
  check(lineupJob.params.style_mesh === fitted.id, 'the line-up got the fitted mesh as its style');
  check((await jobIds('fit')).length === fitsBefore.length, 'no second fit');
  await page.waitForFunction((id) => window.__studio.stats().shownJob === id
    && window.__studio.members().length === 5, lineup.id, { timeout: 20000 });
  step('line-up of the fitted style', { job: lineup.id });

  // ---------------------------------------------------------------- a refused fit
  const ballId = await upload(BALL);
  await page.locator('#style-fit[data-fit="will-be-fitted"]').waitFor();
  // Start line-up without a fit first: the studio fits it first (a fit job), and the
  // refused fit stops there (its report shown, no line-up spent on it)
  const fitsNow = await jobIds('fit');
  const lineupsNow = await jobIds('lineup');
  // the frame override, with the keyboard: up axis z (auto -> x -> y -> z)
  check(await page.locator('#fit-options').isVisible(), 'the axis / unit overrides are offered');
  await tabTo('fit-up', 80);
  for (let i = 0; i < 3; i++) await page.keyboard.press('ArrowDown');
  check((await page.locator('#fit-up').inputValue()) === 'z', 'up axis z picked');
  await tabTo('start-lineup', 80);
  await page.keyboard.press('Enter');
  const refused = await waitNewJob('fit', fitsNow);
  check(refused.status === 'failed', `the sphere's fit failed (${refused.status})`);
  await page.locator('#fit-panel[data-verdict="refused"]').waitFor();
  const rjob = await apiGet(`/v1/jobs/${refused.id}`);
  check(rjob.error.code === 'fit-quality-too-low', `refused with fit-quality-too-low (${rjob.error.code})`);
  check(rjob.params.up_axis === 'z' && rjob.params.unit === 'auto', 'the override went with the fit');
  const reasons = await page.locator('#fit-reasons li').allInnerTexts();
  check(reasons.length === rjob.error.report.reasons.length && reasons[0] === rjob.error.report.reasons[0],
    `the reasons are shown: ${reasons}`);
  const problem = await page.locator('#fit-problem').innerText();
  check(problem.includes('fit-quality-too-low'), `the problem code is shown: ${problem}`);
  const priorShown = Number((await cell('prior_chamfer')).split(' ')[0]);
  check(Math.abs(priorShown - 100 * rjob.error.report.prior_chamfer) <= 5e-4 + 1e-9, 'the refused report\'s numbers');
  await page.locator('#status', { hasText: 'No line-up' }).waitFor();
  check((await jobIds('lineup')).length === lineupsNow.length, 'no line-up was started for it');
  check(ballId !== foreignId, 'two uploads');
  await page.locator('#fit-panel').scrollIntoViewIfNeeded();
  await page.screenshot({ path: path.join(SHOTS, 'studio-fit-refused.png') });
  step('refused fit', { job: refused.id, reasons });

  check(consoleErrors.length === 0, `no console errors: ${JSON.stringify(consoleErrors)}`);
  summary.ok = true;
  summary.report = report;
  summary.shown = shown;
  summary.fitJob = fitJob.id;
  summary.seconds = (Date.now() - t0) / 1000;
} catch (err) {
  summary.ok = false;
  summary.error = String(err && err.stack ? err.stack : err);
  summary.consoleErrors = consoleErrors;
  try {
    const p = context.pages()[0];
    if (p) {
      summary.page = {
        status: await p.locator('#status').innerText(),
        jobs: (await p.locator('#job-list').innerText()).replace(/\s+/g, ' ').slice(0, 1500),
        note: await p.locator('#style-fit').innerText(),
      };
      await p.screenshot({ path: path.join(WORK, 'fit-failure.png'), fullPage: true });
    }
  } catch {
    /* the failure itself is what matters */
  }
} finally {
  await context.close();
  fs.rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(summary));
process.exit(summary.ok ? 0 : 1);
