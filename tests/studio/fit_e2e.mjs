// End-to-end test of "any car in" in the studio (headless Chromium via playwright-core,
// Debian's /usr/bin/chromium), run by tests/studio/test_studio_e2e.py against the real
// service and a real worker. Environment:
//
//   STUDIO_URL, STUDIO_API_KEY, STUDIO_SHOTS, STUDIO_WORK   as for e2e.mjs
//   STUDIO_FOREIGN   an OBJ car of another connectivity (a built-in car re-meshed, Z-up, mm)
//   STUDIO_BALL      an OBJ sphere (not a car: its fit is refused)
//   STUDIO_N_FAMILY  vertex count of the built-in family (what a fitted mesh has)
//
// The flow: upload the foreign car -> "will be fitted" before any line-up -> the fit
// options: landmarks checked in the page (no job) -> Fit with a wrong up axis: refused
// -> Re-fit with the axis detected: the report panel shows the job's report, the view
// holds the fitted mesh (solid) and the original (wireframe, placed by the report's
// similarity), the toggle hides it -> Start line-up uses the fitted mesh (no second
// fit) -> Re-fit with another template member: the fit in use stays in view while it
// runs, its progress moves, then a new fitted mesh replaces it and the next line-up uses
// it -> a refused re-fit leaves the fit in use in view and in use -> the defaults again
// (answered from the cache: the first fitted mesh, an older record) -> the line-up uses
// that one -> a re-fit with an explicit unit (the report says it) -> an older fit made
// the one in use from the jobs list -> Start line-up on a sphere fits it first, the fit is refused, its report
// and reason are shown and no line-up starts. Last stdout line: a JSON summary for pytest.

import fs from 'node:fs';
import path from 'node:path';
import {
  env, finish, launchStudioBrowser, recordFailure, signIn, startRun, studioPage,
} from './harness.mjs';

const URL_ = env('STUDIO_URL');
const KEY = env('STUDIO_API_KEY');
const FOREIGN = env('STUDIO_FOREIGN');
const BALL = env('STUDIO_BALL');
const SHOTS = env('STUDIO_SHOTS');
const WORK = env('STUDIO_WORK');
const N_FAMILY = Number(env('STUDIO_N_FAMILY'));
const JOB_TIMEOUT_MS = Number(process.env.STUDIO_JOB_TIMEOUT_MS || '150000');

const { t0, log, summary, step, check } = startRun('fit-e2e');
const consoleErrors = [];

const { context, profile } = await launchStudioBrowser(WORK);

try {
  const page = await studioPage(context, consoleErrors);
  const choosers = [];
  page.on('filechooser', (fc) => choosers.push(fc));
  const stats = () => page.evaluate(() => window.__studio.stats());
  // the bodies of the fit requests the page sent (the template: only when one was picked)
  const fitBodies = [];
  page.on('request', (r) => {
    if (r.method() === 'POST' && /\/v1\/meshes\/[^/]+\/fit$/.test(new URL(r.url()).pathname)) {
      fitBodies.push(JSON.parse(r.postData() || '{}'));
    }
  });
  /** Whether the 3D view is wholly inside the window. */
  const viewInWindow = () => page.evaluate(() => {
    const r = document.getElementById('viewport').getBoundingClientRect();
    // (1 px: a scroll lands on whole pixels, the layout is in fractions of one)
    return { ok: r.top >= -1 && r.left >= -1 && r.bottom <= innerHeight + 1 && r.right <= innerWidth + 1,
      top: r.top, bottom: r.bottom, height: innerHeight, scrollY };
  });
  /** Every pair of the view's labels whose boxes overlap. */
  const labelOverlaps = () => page.evaluate(() => {
    const boxes = [...document.querySelectorAll('#viewport .member-label')]
      .filter((el) => el.style.display !== 'none' && el.getClientRects().length)
      .map((el) => ({ text: el.textContent, r: el.getBoundingClientRect() }));
    const pairs = [];
    for (let i = 0; i < boxes.length; i++) {
      for (let j = i + 1; j < boxes.length; j++) {
        const [a, b] = [boxes[i].r, boxes[j].r];
        if (a.left < b.right && b.left < a.right && a.top < b.bottom && b.top < a.bottom) pairs.push([boxes[i].text, boxes[j].text]);
      }
    }
    return { labels: boxes.map((x) => x.text), pairs };
  });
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
  await signIn(page, URL_, KEY);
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
  // the options' defaults are the API's: axes and unit detected, the set's first member
  // as the template (FitCreate), no landmarks
  const memberNames = set.members.map((m) => m.name);
  // the API's rule: no template in the request unless one is picked (the default, "",
  // names the set's first member), then the other members by name
  const templateOptions = await page.locator('#fit-template option').evaluateAll((os) => os.map((o) => [o.value, o.textContent]));
  check(JSON.stringify(templateOptions.map(([v]) => v)) === JSON.stringify(['', ...memberNames.slice(1)])
    && templateOptions[0][1] === `${memberNames[0]} (default)`,
  `the template select: the default (the set's first member), then the others: ${JSON.stringify(templateOptions)}`);
  for (const id of ['fit-up', 'fit-forward', 'fit-unit']) {
    check((await page.locator(`#${id}`).inputValue()) === 'auto', `#${id} detects by default`);
  }
  check((await page.locator('#fit-template').inputValue()) === '', 'the default template is selected');
  check((await page.locator('#fit-landmarks').inputValue()) === '', 'no landmarks by default');
  // every option has a label (an accessible name)
  for (const id of ['fit-up', 'fit-forward', 'fit-unit', 'fit-template', 'fit-landmarks']) {
    check((await page.locator(`label[for="${id}"]`).count()) === 1, `#${id} is labelled`);
  }
  step('will be fitted', { note: noteText });

  // ---------------------------------------------------------------- landmarks, checked in the page
  const fitButton = page.locator('#fit-style');
  const optionsError = page.locator('#fit-options-error');
  await page.locator('#fit-landmarks').fill('{"5": [1, 2]}');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  await optionsError.waitFor({ state: 'visible' });
  let msg = await optionsError.innerText();
  check(/vertex 5/.test(msg) && /3 finite numbers/.test(msg), `a point needs 3 numbers: ${msg}`);
  check((await page.locator('#fit-landmarks').getAttribute('aria-invalid')) === 'true', 'the field is marked invalid');
  check((await page.evaluate(() => document.activeElement.id)) === 'fit-landmarks', 'the focus goes to the field');
  await page.locator('#fit-landmarks').fill(`{"${N_FAMILY}": [0, 0, 0]}`);
  await fitButton.focus();
  await page.keyboard.press('Enter');
  await optionsError.locator(`text=0..${N_FAMILY - 1}`).waitFor();
  check((await jobIds('fit')).length === 0, 'no fit job for invalid landmarks');
  await page.locator('#fit-landmarks').fill('');
  await optionsError.waitFor({ state: 'hidden' });
  step('landmarks checked in the page');

  // ---------------------------------------------------------------- a wrong up axis: refused
  await page.locator('#fit-up').focus();
  await page.keyboard.press('ArrowDown'); // auto -> x (the car is Z-up)
  check((await page.locator('#fit-up').inputValue()) === 'x', 'up axis x picked');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  const refused0 = await waitNewJob('fit', []);
  check(refused0.status === 'failed', `the fit with up x failed (${refused0.status})`);
  const r0 = await apiGet(`/v1/jobs/${refused0.id}`);
  check(r0.error.code === 'fit-quality-too-low' && r0.params.up_axis === 'x', `refused, with up x (${r0.error.code})`);
  await page.locator('#fit-panel[data-verdict="refused"]').waitFor();
  const cell = (key) => page.locator(`#fit-report-rows tr[data-key="${key}"] td`).innerText();
  check((await cell('template')) === r0.params.template && r0.params.template === memberNames[0],
    'the panel names the template the API used (the default)');
  check(fitBodies.length === 1 && !('template' in fitBodies[0]), `the request named no template: ${JSON.stringify(fitBodies)}`);
  check((await cell('asked')).startsWith('up x, forward auto, unit auto'), `the options asked: ${await cell('asked')}`);
  check(await page.locator('#fit-attempt').isHidden(), 'no fit in use to keep');
  await page.locator('#fit-style', { hasText: 'Re-fit with these options' }).waitFor();
  check(/was refused/.test(await note.innerText()), 'the note says the fit was refused');
  step('refused with up x', { job: refused0.id });

  // ---------------------------------------------------------------- re-fit, axis detected
  await page.locator('#fit-up').focus();
  await page.keyboard.press('ArrowUp');
  check((await page.locator('#fit-up').inputValue()) === 'auto', 'up axis back to detect');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  const fitJob = await waitNewJob('fit', [refused0.id]);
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
  // the Fit button is far down the left column (the options above it): the page has
  // scrolled the view with the fit into the window
  const inView = await viewInWindow();
  check(inView.ok, `after Fit the view is in the window: ${JSON.stringify(inView)}`);
  step('fit shown', { job: fitJob.id, shown, inView });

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
  // the fitted style's long label ("style: ...-fitted") and the members': none overlap
  await page.locator('.style-label').waitFor({ timeout: 20000 });
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  const fittedLabels = await labelOverlaps();
  check(fittedLabels.labels.length === 6 && fittedLabels.pairs.length === 0, `labels of the fitted line-up: ${JSON.stringify(fittedLabels)}`);
  await page.screenshot({ path: path.join(SHOTS, 'studio-fit-lineup.png') }); // not in docs/img: to look at
  step('line-up of the fitted style', { job: lineup.id, labels: fittedLabels.labels });

  // ---------------------------------------------------------------- re-fit, another template
  const firstFitId = fitted.id;
  const inUseKey = `${foreignId} builtin`;
  await page.locator('#fit-template').focus();
  await page.keyboard.press('ArrowDown');
  const templateB = memberNames[1];
  check((await page.locator('#fit-template').inputValue()) === templateB, `template ${templateB} picked`);
  await page.locator('#show-fit').focus(); // the fit in use back into the view first
  await page.keyboard.press('Enter');
  await page.waitForFunction((id) => {
    const f = window.__studio.stats().fitShown;
    return f && f.fittedId === id && f.original;
  }, firstFitId);
  const fitsB = await jobIds('fit');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  await page.waitForFunction(() => (window.__studio.stats().fitAttempt || {}).jobId);
  const during = await stats();
  check(during.fitShown && during.fitShown.fittedId === firstFitId, 'the fit in use stays in the view while the re-fit runs');
  check(during.fitAttempt.previousId === firstFitId, 'the re-fit knows the fit it would replace');
  check(await page.locator('#fit-progress-row').isVisible(), 'the re-fit\'s progress is shown');
  const refit = await waitNewJob('fit', fitsB);
  check(refit.status === 'succeeded', `the re-fit succeeded (${refit.status})`);
  check(refit.liveEvents > 0 && !refit.cached, 'computed, followed live');
  await page.waitForFunction((id) => {
    const f = window.__studio.stats().fitShown;
    return f && f.jobId === id && f.original;
  }, refit.id, { timeout: 20000 });
  const refitJob = await apiGet(`/v1/jobs/${refit.id}`);
  const newFitId = refitJob.result.extra.mesh_id;
  const newFitted = await apiGet(`/v1/meshes/${newFitId}`);
  check(newFitId !== firstFitId, `a new fitted mesh (${newFitId} vs ${firstFitId})`);
  check(newFitted.fitted_from === foreignId && newFitted.topology_id === set.topology_id, 'fitted from the upload, the set\'s connectivity');
  check(refitJob.params.template === templateB && fitBodies[fitBodies.length - 1].template === templateB,
    `the job was asked for ${templateB}`);
  check((await cell('template')) === templateB, 'the report panel names the new template');
  check((await cell('asked')).startsWith('up auto, forward auto, unit auto'), 'and the options asked');
  const last = (await stats()).lastFitAttempt;
  check(last.jobId === refit.id && last.outcome === 'succeeded' && last.fittedId === newFitId, `the attempt ended: ${JSON.stringify(last)}`);
  check(last.progress.some((v) => v > 0 && v < 1), `its progress moved: ${last.progress}`);
  check(await page.locator('#fit-progress-row').isHidden(), 'the progress row is gone');
  const shownB = await viewMeshes();
  check(shownB.filter((m) => m.role === 'member').length === 1 && shownB.filter((m) => m.role === 'original').length === 1,
    'the view: the new fit and the original');
  await page.locator(`#style-fit[data-fitted-id="${newFitId}"]`).waitFor();
  check((await stats()).chosenFits[inUseKey] === newFitId, 'line-ups now use the new fit');
  check((await page.locator(`#job-list li[data-job-id="${refit.id}"] .job-kind`).innerText()).includes(templateB),
    'the jobs list tells the fits apart by their options');
  step('re-fit with another template', { job: refit.id, template: templateB, progress: last.progress });

  // the line-up uses the new fit
  const lineupsB = await jobIds('lineup');
  await page.locator('#start-lineup').focus();
  await page.keyboard.press('Enter');
  const lineupB = await waitNewJob('lineup', lineupsB);
  check(lineupB.status === 'succeeded', `the second line-up succeeded (${lineupB.status})`);
  check((await apiGet(`/v1/jobs/${lineupB.id}`)).params.style_mesh === newFitId, 'the line-up got the new fitted mesh');
  check((await jobIds('fit')).length === fitsB.length + 1, 'no fit for it');
  step('line-up of the re-fitted style', { job: lineupB.id });

  // ---------------------------------------------------------------- a refused re-fit keeps the fit in use
  await page.locator('#show-fit').focus();
  await page.keyboard.press('Enter');
  await page.waitForFunction((id) => {
    const f = window.__studio.stats().fitShown;
    return f && f.fittedId === id && f.original;
  }, newFitId);
  await page.locator('#fit-up').focus();
  await page.keyboard.press('ArrowDown'); // auto -> x, template B kept
  const fitsC = await jobIds('fit');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  const refusedC = await waitNewJob('fit', fitsC);
  check(refusedC.status === 'failed', `the re-fit with up x failed (${refusedC.status})`);
  const rC = await apiGet(`/v1/jobs/${refusedC.id}`);
  check(rC.error.code === 'fit-quality-too-low' && rC.params.up_axis === 'x' && rC.params.template === templateB,
    'refused, with what was asked');
  const attempt = page.locator('#fit-attempt[data-outcome="refused"]');
  await attempt.waitFor();
  check((await page.locator('#fit-attempt-problem').innerText()).includes('fit-quality-too-low'), 'the refusal\'s problem is shown');
  const attemptReasons = await page.locator('#fit-attempt-reasons li').allInnerTexts();
  check(attemptReasons.length === rC.error.report.reasons.length && attemptReasons[0] === rC.error.report.reasons[0],
    `its reasons: ${attemptReasons}`);
  const afterRefusal = await stats();
  check(afterRefusal.fitShown.fittedId === newFitId, 'the fit in use stays in the view');
  check(afterRefusal.chosenFits[inUseKey] === newFitId, 'and in use for line-ups');
  check((await page.locator('#fit-panel').getAttribute('data-verdict')) === 'passed'
    && (await cell('template')) === templateB, 'the panel\'s report is still the fit in view');
  await page.locator(`#style-fit[data-fitted-id="${newFitId}"]`).waitFor();
  await page.locator('#fit-panel').scrollIntoViewIfNeeded();
  await page.screenshot({ path: path.join(SHOTS, 'studio-refit-refused.png') });
  step('refused re-fit keeps the fit in use', { job: refusedC.id });

  // ---------------------------------------------------------------- the defaults again: an older fit
  await page.locator('#fit-up').focus();
  await page.keyboard.press('ArrowUp');
  await page.locator('#fit-template').focus();
  await page.keyboard.press('ArrowUp');
  check((await page.locator('#fit-template').inputValue()) === '', 'the default template again');
  const fitsD = await jobIds('fit');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  const again = await waitNewJob('fit', fitsD);
  check(again.status === 'succeeded', `the fit with the defaults succeeded (${again.status})`);
  const againJob = await apiGet(`/v1/jobs/${again.id}`);
  check(againJob.result.extra.mesh_id === firstFitId, 'the same options give the first fitted mesh');
  check(String(newFitted.created_at) > String(fitted.created_at), 'which is the older record (the newest is the template-B fit)');
  await page.locator(`#style-fit[data-fitted-id="${firstFitId}"]`).waitFor();
  check((await stats()).chosenFits[inUseKey] === firstFitId, 'line-ups use the fit chosen last, not the newest record');
  check(await page.locator('#fit-attempt').isHidden(), 'the refused attempt is cleared');
  const lineupsD = await jobIds('lineup');
  await page.locator('#start-lineup').focus();
  await page.keyboard.press('Enter');
  const lineupD = await waitNewJob('lineup', lineupsD);
  check(lineupD.status === 'succeeded', `the third line-up succeeded (${lineupD.status})`);
  check((await apiGet(`/v1/jobs/${lineupD.id}`)).params.style_mesh === firstFitId, 'the line-up got the fit chosen last');
  step('defaults again', { job: again.id, cached: again.cached, lineup: lineupD.id });

  // ---------------------------------------------------------------- re-fit, an explicit unit
  // the car is in millimetres; "cm" is a unit the fit must take as given (the scale is
  // the unit conversion only: lineup.fit.frame), so the report says cm, scale 0.01
  await page.locator('#fit-unit').focus();
  for (let i = 0; i < 3; i++) await page.keyboard.press('ArrowDown'); // auto -> m -> dm -> cm
  check((await page.locator('#fit-unit').inputValue()) === 'cm', 'unit cm picked');
  const fitsE = await jobIds('fit');
  const lineupsE = await jobIds('lineup');
  await fitButton.focus();
  await page.keyboard.press('Enter');
  // Start line-up while the re-fit runs: it waits for the re-fit and uses its result
  await page.waitForFunction(() => (window.__studio.stats().fitAttempt || {}).jobId);
  await page.locator('#start-lineup').focus();
  await page.keyboard.press('Enter');
  const unitFit = await waitNewJob('fit', fitsE);
  check(unitFit.status === 'succeeded', `the fit with unit cm succeeded (${unitFit.status})`);
  const lineupE = await waitNewJob('lineup', lineupsE);
  check(lineupE.status === 'succeeded', `the line-up started during the re-fit succeeded (${lineupE.status})`);
  const unitJob = await apiGet(`/v1/jobs/${unitFit.id}`);
  const unitFitId = unitJob.result.extra.mesh_id;
  check(![firstFitId, newFitId].includes(unitFitId), `another fitted mesh (${unitFitId})`);
  check(unitJob.params.unit === 'cm' && unitJob.result.extra.report.unit === 'cm', 'the job was given cm and its report says cm');
  const unitRow = page.locator('#fit-report-rows tr[data-key="unit"]');
  check((await unitRow.locator('th').innerText()) === 'Unit (given)' && (await cell('unit')) === 'cm (scale 0.01)',
    `the panel: ${await unitRow.innerText()}`);
  await page.locator(`#style-fit[data-fitted-id="${unitFitId}"]`).waitFor();
  check((await apiGet(`/v1/jobs/${lineupE.id}`)).params.style_mesh === unitFitId,
    'the line-up pressed during the re-fit got the re-fit\'s mesh');
  check(Date.parse((await apiGet(`/v1/jobs/${lineupE.id}`)).created_at) >= Date.parse(unitJob.finished_at),
    'and was posted after the re-fit ended');
  await page.locator('#fit-unit').focus();
  for (let i = 0; i < 3; i++) await page.keyboard.press('ArrowUp');
  check((await page.locator('#fit-unit').inputValue()) === 'auto', 'unit back to detect');
  step('re-fit with unit cm, a line-up pressed meanwhile', { job: unitFit.id, lineup: lineupE.id });

  // an older fit opened from the jobs list can be made the one in use
  await page.locator(`#job-list li[data-job-id="${refit.id}"] button`, { hasText: 'View' }).click();
  await page.waitForFunction((id) => {
    const f = window.__studio.stats().fitShown;
    return f && f.fittedId === id && f.original;
  }, newFitId);
  const useFit = page.locator('#use-fit');
  await useFit.waitFor({ state: 'visible' });
  await useFit.focus();
  await page.keyboard.press('Enter');
  await page.locator(`#style-fit[data-fitted-id="${newFitId}"]`).waitFor();
  check((await stats()).chosenFits[inUseKey] === newFitId && await useFit.isHidden(), 'the viewed fit is now in use');
  step('use an older fit');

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

  // on a phone, with the fit options shown (the sphere will be fitted): no sideways scroll
  check(await page.locator('#fit-options').isVisible(), 'the fit options are shown for the sphere');
  await page.setViewportSize({ width: 390, height: 844 });
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - document.documentElement.clientWidth);
  check(overflow <= 0, `no horizontal scroll at 390 px with the fit options (${overflow} px)`);
  step('390 px with the fit options');

  // on a phone, Show the fit (the foreign car picked again: its fit in use) from the
  // form above the view: the page scrolls the view with the fit into the window
  await page.locator('#style-select').selectOption(foreignId);
  await page.locator('#show-fit').waitFor({ state: 'visible' });
  await page.locator('#show-fit').focus();
  await page.keyboard.press('Enter');
  // (that fit is still the one in fitShown from before the sphere: wait for its end)
  await page.locator('#status', { hasText: 'Showing the fit of' }).waitFor();
  check((await stats()).fitShown.fittedId === newFitId, 'the fit in use is shown');
  const inViewPhone = await viewInWindow();
  check(inViewPhone.ok, `at 390x844 the view with the fit is in the window: ${JSON.stringify(inViewPhone)}`);
  step('390 px: the fit in view', { inView: inViewPhone });

  check(consoleErrors.length === 0, `no console errors: ${JSON.stringify(consoleErrors)}`);
  summary.ok = true;
  summary.report = report;
  summary.shown = shown;
  summary.fitJob = fitJob.id;
  summary.seconds = (Date.now() - t0) / 1000;
} catch (err) {
  await recordFailure(summary, context, err, path.join(WORK, 'fit-failure.png'),
    { note: '#style-fit' });
  summary.consoleErrors = consoleErrors;
  log('console errors', JSON.stringify(consoleErrors));
} finally {
  await finish(summary, context, profile);
}
