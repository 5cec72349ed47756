// End-to-end test of Lineup Studio in headless Chromium (Debian's /usr/bin/chromium,
// driven by playwright-core; no browser download). Run by tests/studio/test_studio_e2e.py,
// which starts the real service and a real Celery worker and passes, in the environment:
//
//   STUDIO_URL      e.g. http://127.0.0.1:PORT/studio/
//   STUDIO_API_KEY  a key of the service
//   STUDIO_STYLE    path of a style car OBJ to upload
//   STUDIO_SHOTS    folder for studio-lineup.png / studio-mobile.png (a temporary one;
//                   scripts/refresh_screenshots.sh copies them into docs/img/)
//   STUDIO_WORK     scratch folder (downloads, browser profile)
//   STUDIO_ROUTE    line-up route to pick (auto | exact | fast)
//
// The main path is driven with the keyboard only (Tab / Enter / Space / arrow keys); mouse
// or direct element actions are used nowhere on that path. The last stdout line is a JSON
// summary the pytest side checks further (GLB validation, image sizes).

import fs from 'node:fs';
import path from 'node:path';
import { env, finish, launchStudioBrowser, recordFailure, startRun } from './harness.mjs';

const URL_ = env('STUDIO_URL');
const KEY = env('STUDIO_API_KEY');
const STYLE = env('STUDIO_STYLE');
const SHOTS = env('STUDIO_SHOTS');
const WORK = env('STUDIO_WORK');
const ROUTE = env('STUDIO_ROUTE', 'exact');
const BASIS_K = process.env.STUDIO_BASIS_K || null; // the service's prototype basis k
const JOB_TIMEOUT_MS = Number(env('STUDIO_JOB_TIMEOUT_MS', '85000'));

const { t0, log, summary, step, check } = startRun('e2e');

// Console errors, each tagged with the step it happened in. Two steps provoke an error
// answer on purpose (a wrong key: 401, a broken file: 422), and Chromium logs every 4xx
// fetch as "Failed to load resource"; exactly those are expected, anything else fails.
const consoleErrors = [];
let phase = 'start';
const EXPECTED = {
  'wrong-key': /Failed to load resource: .*status of 401/,
  'bad-upload': /Failed to load resource: .*status of 422/,
};
const unexpectedErrors = () => consoleErrors.filter((e) => !(EXPECTED[e.phase] && EXPECTED[e.phase].test(e.text)));
const { context, profile } = await launchStudioBrowser(WORK, { acceptDownloads: true });

try {
  const page = context.pages()[0] || (await context.newPage());
  page.setDefaultTimeout(20000);
  page.on('console', (m) => {
    if (m.type() === 'error') consoleErrors.push({ phase, text: m.text() });
  });
  page.on('pageerror', (e) => consoleErrors.push({ phase, text: `pageerror: ${e.message}` }));
  // Listen for file choosers from the start: Playwright turns on the interception
  // asynchronously when the first listener is added, so adding it right before the key
  // press can miss the dialog on a busy machine.
  const choosers = [];
  page.on('filechooser', (fc) => choosers.push(fc));

  /** Press Tab until the element with this id has focus; returns the ids passed on the way. */
  async function tabTo(id, max = 40) {
    const seen = [];
    for (let i = 0; i < max; i++) {
      const cur = await page.evaluate(() => document.activeElement && document.activeElement.id);
      if (cur === id) return seen;
      await page.keyboard.press('Tab');
      seen.push(await page.evaluate(() => document.activeElement && (document.activeElement.id || document.activeElement.tagName)));
    }
    throw new Error(`Tab never reached #${id}; went through ${seen.join(' > ')}`);
  }
  const focusedId = () => page.evaluate(() => document.activeElement && document.activeElement.id);
  /** The focused control shows a visible focus indicator (an outline that is not 'none'). */
  const focusVisible = () => page.evaluate(() => {
    const el = document.activeElement;
    const cs = getComputedStyle(el);
    return el.matches(':focus-visible') && cs.outlineStyle !== 'none' && parseFloat(cs.outlineWidth) >= 2;
  });
  const stats = () => page.evaluate(() => window.__studio.stats());
  // the bodies of the line-ups the page posted (the route's field name: the API's schema)
  const lineupBodies = [];
  page.on('request', (r) => {
    if (r.method() === 'POST' && new URL(r.url()).pathname.endsWith('/v1/lineups')) {
      lineupBodies.push(JSON.parse(r.postData() || '{}'));
    }
  });
  const frames = () => page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  /** GET from the API with the key (what the page must agree with). */
  const apiGet = (p) => page.evaluate(async ([u, key]) => {
    const r = await fetch(new URL(u, location.href), { headers: { Authorization: `Bearer ${key}` } });
    return r.json();
  }, [`../${p.replace(/^\//, '')}`, KEY]);
  /** The view's labels as drawn, and every pair of them whose boxes overlap. */
  const labelLayout = () => page.evaluate(() => {
    const els = [...document.querySelectorAll('#viewport .member-label')]
      .filter((el) => el.style.display !== 'none' && el.getClientRects().length);
    const boxes = els.map((el) => ({ text: el.textContent, r: el.getBoundingClientRect() }));
    const pairs = [];
    for (let i = 0; i < boxes.length; i++) {
      for (let j = i + 1; j < boxes.length; j++) {
        const [a, b] = [boxes[i].r, boxes[j].r];
        if (a.left < b.right && b.left < a.right && a.top < b.bottom && b.top < a.bottom) {
          pairs.push([boxes[i].text, boxes[j].text]);
        }
      }
    }
    const view = document.getElementById('viewport').getBoundingClientRect();
    return {
      labels: boxes.map((x) => x.text),
      overlaps: pairs,
      moved: els.filter((el) => el.style.transform.includes('translateY')).length,
      outside: boxes.filter((x) => x.r.top < view.top || x.r.bottom > view.bottom
        || x.r.left < view.left || x.r.right > view.right).map((x) => x.text),
    };
  });
  /** Whether the 3D view is wholly inside the window. */
  const viewInWindow = () => page.evaluate(() => {
    const r = document.getElementById('viewport').getBoundingClientRect();
    // (1 px: a scroll lands on whole pixels, the layout is in fractions of one)
    return { ok: r.top >= -1 && r.left >= -1 && r.bottom <= innerHeight + 1 && r.right <= innerWidth + 1,
      top: r.top, bottom: r.bottom, height: innerHeight };
  });
  const bandsNote = async () => ({
    state: await page.locator('#lineup-bands').getAttribute('data-bands'),
    text: await page.locator('#lineup-bands-text').innerText(),
    reset: await page.locator('#bands-default').isVisible(),
  });

  // ---------------------------------------------------------------- sign in (keyboard)
  await page.goto(URL_);
  await page.waitForFunction(() => window.__studio !== undefined);
  check((await focusedId()) === 'api-key', 'the key field has focus on load');
  // a wrong key first: the API's 401 problem details are shown, nothing is kept
  phase = 'wrong-key';
  await page.keyboard.type('not-a-valid-key-42');
  await page.keyboard.press('Enter');
  await page.locator('#signin-error').waitFor({ state: 'visible' });
  const denied = await page.locator('#signin-error').innerText();
  check(/401/.test(denied) && /invalid-credentials/.test(denied), `401 problem shown: ${denied}`);
  check(await page.evaluate(() => sessionStorage.length === 0), 'a refused key is not stored');
  check(await page.locator('#studio').isHidden(), 'the studio stays closed');
  phase = 'sign-in';
  await page.keyboard.press('Control+A');
  await page.keyboard.type(KEY);
  await page.keyboard.press('Enter');
  await page.locator('#studio').waitFor({ state: 'visible' });
  check(!page.url().includes(KEY), 'the API key is not in the URL');
  const stored = await page.evaluate(() => sessionStorage.getItem('lineup.studio.apiKey'));
  check(stored === KEY, 'the key is kept in sessionStorage');
  const local = await page.evaluate(() => JSON.stringify(localStorage));
  check(!local.includes(KEY), 'the key is not in localStorage');
  step('signed in');

  // ---------------------------------------------------------------- upload (keyboard)
  await page.waitForFunction(() => document.activeElement.id === 'choose-files', null, { timeout: 5000 })
    .catch(() => {});
  check((await focusedId()) === 'choose-files', 'focus moves to "Choose files" after sign-in');
  // the lists are loaded before the flow goes on (the style select fills from them)
  await page.locator('#set-select option').first().waitFor({ state: 'attached' });
  check(await focusVisible(), 'focus is visible on "Choose files"');
  await page.keyboard.press('Enter');
  for (let i = 0; i < 100 && !choosers.length; i++) await page.waitForTimeout(50);
  check(choosers.length === 1, 'Enter on "Choose files" opens the file dialog');
  await choosers[0].setFiles(STYLE);
  const styleName = path.basename(STYLE).replace(/\.[^.]+$/, '');
  // the live region says when the upload has been answered
  await page.locator('#status', { hasText: `Uploaded ${path.basename(STYLE)}` }).waitFor();
  const row = page.locator('#mesh-rows tr', { hasText: styleName });
  await page.waitForFunction(
    (n) => document.getElementById('style-select').selectedOptions[0]?.textContent.startsWith(n),
    styleName,
  );
  const rowText = await row.first().innerText();
  const topo = (await row.first().locator('td.topo').innerText()).trim();
  check(/^\w{8,}$/.test(topo), `the mesh row shows a topology id (got ${topo})`);
  const styleId = await row.first().getAttribute('data-mesh-id');
  check((await page.locator('#style-select').inputValue()) === styleId, 'the upload is picked as the style');
  // a built-in style car has the built-in set's connectivity: it mixes as it is, no fit
  await page.locator('#style-fit[data-fit="same"]').waitFor();
  check(await page.locator('#fit-style').isHidden(), 'no Fit button for a car of the set\'s connectivity');
  step('uploaded', { styleId, topology: topo, row: rowText.replace(/\s+/g, ' ') });

  // ---------------------------------------------------------------- start line-up (keyboard)
  const order = await tabTo('style-select');
  check(await focusVisible(), 'focus is visible on the style select');
  await tabTo('set-select');
  const setValue = await page.locator('#set-select').inputValue();
  check(setValue === 'builtin', `the built-in prototype set is the default (got ${setValue})`);
  // on a fresh service the built-in bases are being computed: the set's label says so
  // and turns to "ready, k = ..." by itself; a designer waits for it, so does this
  await page.locator('#set-select option[value="builtin"]', { hasText: 'ready' })
    .waitFor({ state: 'attached', timeout: JOB_TIMEOUT_MS });
  const setLabel = await page.locator('#set-select option[value="builtin"]').innerText();
  step('prototype bases ready', { setLabel });
  await tabTo('method-select');
  await tabTo('route-select');
  // closed <select> (auto, exact, fast; auto preselected): arrow keys change the
  // choice without opening the list
  for (let i = 0; i < 3 && ROUTE !== (await page.locator('#route-select').inputValue()); i++) {
    await page.keyboard.press('ArrowDown');
  }
  check((await page.locator('#route-select').inputValue()) === ROUTE, `route ${ROUTE} chosen with the keyboard`);
  // the bands it will send are said above the button: the defaults, nothing to reset
  const note0 = await bandsNote();
  check(note0.state === 'default' && /^Bands: the defaults \(content \[0, /.test(note0.text) && !note0.reset,
    `the form says the line-up gets the default bands: ${JSON.stringify(note0)}`);
  await tabTo('start-lineup');
  check(await focusVisible(), 'focus is visible on "Start line-up"');
  const known = (await stats()).jobs.map((j) => j.id);
  await page.keyboard.press('Enter');
  step('line-up submitted', { tabOrder: order });

  const job = await page.waitForFunction((old) => {
    const j = window.__studio.stats().jobs.find((x) => x.kind === 'lineup' && !old.includes(x.id));
    return j && ['succeeded', 'failed', 'canceled'].includes(j.status) ? j : null;
  }, known, { timeout: JOB_TIMEOUT_MS, polling: 250 }).then((h) => h.jsonValue());
  const jobText = await page.locator(`#job-list li[data-job-id="${job.id}"]`).innerText();
  check(job.status === 'succeeded', `line-up job succeeded (got ${job.status}: ${jobText})`);
  const job0 = await apiGet(`/v1/jobs/${job.id}`);
  const k0 = Number(await page.locator('#content-cut').getAttribute('max'));
  check(JSON.stringify(job0.params.weights.content_band) === JSON.stringify([0, Math.min(100, k0)])
    && note0.text.includes(`content [0, ${job0.params.weights.content_band[1]})`),
  `the job got the bands the form said: ${JSON.stringify(job0.params.weights)} / ${note0.text}`);
  check(job0.params.route === ROUTE, `the job got route ${ROUTE}`);
  // the glossary's name, never the deprecated one (docs/glossary.md)
  check(lineupBodies.length === 1 && lineupBodies[0].route === ROUTE && !('solver' in lineupBodies[0]),
    `the line-up body names the route "route": ${JSON.stringify(lineupBodies)}`);
  summary.routeField = 'route';
  step('line-up finished', { job: job.id, weights: job0.params.weights });

  // the finished line-up opens by itself in the view
  await page.waitForFunction((id) => window.__studio.stats().shownJob === id
    && window.__studio.members().length > 0, job.id, { timeout: 20000 });
  const members = await page.evaluate(() => window.__studio.members());
  check(members.length === 5, `five members in the scene graph (got ${members.length})`);
  check(members.every((m) => m.label), 'every member carries a label');
  check(members.every((m) => m.vertices === members[0].vertices), 'members share one vertex count');
  const labels = await page.locator('.member-label:not(.style-label)').allInnerTexts();
  check(labels.length === 5, `five labels drawn (got ${labels.length})`);
  // the style car stands beside its family (loaded in the background)
  await page.locator('.style-label').waitFor({ timeout: 20000 });
  const styleLabel = await page.locator('.style-label').innerText();
  check(/^style: /.test(styleLabel), `the style car is labelled (${styleLabel})`);
  // no two labels overlap (the style car's, the five members'), all inside the view
  await frames();
  const layout = await labelLayout();
  check(layout.labels.length === 6 && layout.overlaps.length === 0 && layout.outside.length === 0,
    `labels at 1280x800: ${JSON.stringify(layout)}`);
  check((await viewInWindow()).ok, `the view is in the window once the line-up opened: ${JSON.stringify(await viewInWindow())}`);
  summary.labels = { desktop: layout };
  if (BASIS_K) {
    // the sliders reach exactly as far as the prototype set's cached bases
    const max = await page.locator('#content-cut').getAttribute('max');
    check(max === BASIS_K, `content cut-off slider max = the set's basis k ${BASIS_K} (got ${max})`);
  }
  const st0 = await stats();
  check(st0.webgl === true, 'WebGL renderer is running');
  const status = await page.locator('#status').innerText();
  step('scene', { members: members.map((m) => m.name), status });


  // ---------------------------------------------------------------- live re-mix (keyboard)
  const name = members[0].name;
  const before = await page.evaluate((n) => window.__studio.positions(n), name);
  await tabTo('style-gain');
  check(await focusVisible(), 'focus is visible on the style-gain slider');
  for (let i = 0; i < 10; i++) await page.keyboard.press('ArrowRight'); // gain 1.00 -> 1.50
  const gain = await page.locator('#style-gain').inputValue();
  check(Math.abs(Number(gain) - 1.5) < 1e-9, `style gain moved to 1.5 by the keyboard (got ${gain})`);
  const roundsBefore = st0.previewRounds;
  await page.waitForFunction((r) => {
    const s = window.__studio.stats();
    return (s.previewRounds > r && !s.previewBusy) || s.previewErrors > 0;
  }, roundsBefore, { timeout: 20000 });
  const st1 = await stats();
  // the form says so: the next line-up gets the tuned bands, with a way back
  const note1 = await bandsNote();
  check(note1.state === 'tuned' && note1.text.startsWith('Using your tuned bands:') && note1.text.includes('style gain 1.50')
    && note1.reset, `the form says the bands are tuned: ${JSON.stringify(note1)}`);
  const previewError = await page.locator('#preview-error').innerText();
  check(st1.previewErrors === 0, `preview without errors (${previewError})`);
  const after = await page.evaluate((n) => window.__studio.positions(n), name);
  check(after.length === before.length, 'same vertex count after the preview');
  let maxDiff = 0;
  for (let i = 0; i < after.length; i++) maxDiff = Math.max(maxDiff, Math.abs(after[i] - before[i]));
  check(maxDiff > 1e-5, `the preview changed the vertex buffer (max |diff| ${maxDiff})`);
  const members1 = await page.evaluate(() => window.__studio.members());
  for (const [i, m] of members1.entries()) {
    check(m.geometry === members[i].geometry, `member ${m.name}: same BufferGeometry (updated in place)`);
    check(m.positionVersion > members[i].positionVersion, `member ${m.name}: position attribute re-uploaded`);
  }
  step('preview', {
    member: name, maxDiff, rounds: st1.previewRounds, browserMs: st1.lastPreviewMs,
    serverMs: st1.lastServerMs,
  });

  // the README picture: the line-up after a live re-mix, from the top of the page (two
  // frames so the canvas is drawn)
  await page.evaluate(() => window.scrollTo(0, 0));
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  fs.mkdirSync(SHOTS, { recursive: true });
  await page.screenshot({ path: path.join(SHOTS, 'studio-lineup.png') });
  step('screenshot 1280x800');

  // heat-map toggle (Space on the checkbox)
  await tabTo('heatmap');
  await page.keyboard.press('Space');
  await page.waitForFunction(() => window.__studio.stats().hasSources, null, { timeout: 15000 });
  const heat = await page.evaluate(() => window.__studio.members().every((m) => m.vertexColors));
  check(heat, 'the heat-map colours every member by vertex');
  await page.evaluate(() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r))));
  await page.screenshot({ path: path.join(WORK, 'studio-heatmap.png') });
  await page.keyboard.press('Space');
  step('heat-map');

  // ---------------------------------------------------------------- download (keyboard)
  const dl = page.locator(`#job-list li[data-job-id="${job.id}"] button`, { hasText: 'Download line-up GLB' });
  await dl.waitFor();
  // reach it with Tab from the jobs' Refresh button (start of the jobs panel)
  await tabTo('refresh-jobs');
  let reached = false;
  for (let i = 0; i < 40 && !reached; i++) {
    await page.keyboard.press('Tab');
    reached = await dl.evaluate((b) => b === document.activeElement);
  }
  check(reached, 'the download button is reachable with Tab');
  const [download] = await Promise.all([page.waitForEvent('download'), page.keyboard.press('Enter')]);
  const glbPath = path.join(WORK, 'lineup.glb');
  await download.saveAs(glbPath);
  const head = fs.readFileSync(glbPath).subarray(0, 4).toString('latin1');
  check(head === 'glTF', `the download is a GLB (magic ${JSON.stringify(head)})`);
  const memberButtons = await page.locator(`#job-list li[data-job-id="${job.id}"] button`, { hasText: '.glb' }).count();
  check(memberButtons === 5, `one download button per member (got ${memberButtons})`);
  // the next Tab stop is the first member's own download
  await page.keyboard.press('Tab');
  const firstMember = members[0].name;
  const focusedText = await page.evaluate(() => document.activeElement.textContent);
  check(focusedText === `${firstMember}.glb`, `Tab goes on to the member download (${focusedText})`);
  const [memberDl] = await Promise.all([page.waitForEvent('download'), page.keyboard.press('Enter')]);
  const memberPath = path.join(WORK, `member-${firstMember}.glb`);
  await memberDl.saveAs(memberPath);
  step('downloaded', { glbPath, bytes: fs.statSync(glbPath).size, suggested: download.suggestedFilename(),
    member: memberPath });

  // ---------------------------------------------------------------- a line-up with tuned bands
  // content cut-off down by 10 modes (keyboard), gain 1.5 kept: Start line-up sends what
  // the form says, and the job opened shows its bands on the sliders
  await page.locator('#content-cut').focus();
  const cut0 = Number(await page.locator('#content-cut').inputValue());
  for (let i = 0; i < 10; i++) await page.keyboard.press('ArrowLeft');
  const cut = cut0 - 10;
  const note2 = await bandsNote();
  check(note2.state === 'tuned' && note2.text.includes(`content [0, ${cut})`) && note2.text.includes('style gain 1.50'),
    `tuned content cut-off in the note: ${JSON.stringify(note2)}`);
  const knownT = (await stats()).jobs.map((j) => j.id);
  await page.locator('#start-lineup').focus();
  await page.keyboard.press('Enter');
  const tuned = await page.waitForFunction((old) => {
    const j = window.__studio.stats().jobs.find((x) => x.kind === 'lineup' && !old.includes(x.id));
    return j && ['succeeded', 'failed', 'canceled'].includes(j.status) ? j : null;
  }, knownT, { timeout: JOB_TIMEOUT_MS, polling: 250 }).then((h) => h.jsonValue());
  check(tuned.status === 'succeeded', `the tuned line-up succeeded (${tuned.status})`);
  const tunedJob = await apiGet(`/v1/jobs/${tuned.id}`);
  const tw = tunedJob.params.weights;
  check(tw.content_band[1] === cut && tw.style_gain === 1.5 && note2.text.includes(
    `style [${tw.style_band[0]}, ${tw.style_band[1] === null ? 'top' : tw.style_band[1]})`),
  `the job got the note's bands: ${JSON.stringify(tw)} / ${note2.text}`);
  await page.waitForFunction((id) => window.__studio.stats().shownJob === id, tuned.id, { timeout: 20000 });
  await page.locator('#lineup-bands[data-bands="job"]').waitFor();
  check(Number(await page.locator('#content-cut').inputValue()) === cut, 'the sliders show the shown job\'s bands');
  step('tuned line-up', { job: tuned.id, weights: tw, note: note2.text });

  // ---------------------------------------------------------------- drag and drop
  phase = 'drop';
  const drop = (name, text) => page.evaluate(({ name, text }) => {
    const dt = new DataTransfer();
    dt.items.add(new File([text], name, { type: 'text/plain' }));
    const zone = document.getElementById('dropzone');
    for (const type of ['dragenter', 'dragover', 'drop']) {
      zone.dispatchEvent(new DragEvent(type, { dataTransfer: dt, bubbles: true, cancelable: true }));
    }
  }, { name, text });
  // a new mesh: the style car with every vertex scaled by 1.01 (another geometry hash)
  const scaled = fs.readFileSync(STYLE, 'utf8').split('\n').map((ln) => (ln.startsWith('v ')
    ? 'v ' + ln.slice(2).trim().split(/\s+/).map((x) => String(Number(x) * 1.01)).join(' ')
    : ln)).join('\n');
  await drop('dropped-car.obj', scaled);
  await page.locator('#mesh-rows tr', { hasText: 'dropped-car' }).waitFor();
  check((await page.locator('#upload-error').isHidden()), 'the dropped car uploads without error');
  // another style (the upload is picked): the tuned bands are not carried over silently
  await page.locator('#lineup-bands[data-bands="default"]').waitFor();
  const note3 = await bandsNote();
  check(!note3.reset && Number(await page.locator('#content-cut').inputValue()) === Math.min(100, k0)
    && Number(await page.locator('#style-gain').inputValue()) === 1,
  `a new style starts from the default bands: ${JSON.stringify(note3)}`);
  // a broken file: its face names vertex 3 of a one-vertex mesh -> the API's problem details
  phase = 'bad-upload';
  await drop('broken.obj', 'v 0 0 0\nf 1 2 3\n');
  await page.locator('#upload-error').waitFor({ state: 'visible' });
  const problem = await page.locator('#upload-error').innerText();
  check(/face-index-out-of-range|invalid-mesh|unparseable/.test(problem), `problem details with a code shown: ${problem}`);
  step('drag and drop', { problem: problem.replace(/\s+/g, ' ') });
  phase = 'mobile';

  // ---------------------------------------------------------------- phone layout
  await page.setViewportSize({ width: 390, height: 844 });
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  check(overflow <= 0, `no horizontal scrolling at 390 px (overflow ${overflow}px)`);
  await page.locator('#viewer').scrollIntoViewIfNeeded();
  await page.evaluate(() => document.getElementById('viewer').scrollIntoView({ block: 'start' }));
  await frames();
  const layoutPhone = await labelLayout();
  check(layoutPhone.labels.length === 6 && layoutPhone.overlaps.length === 0 && layoutPhone.outside.length === 0,
    `labels at 390x844: ${JSON.stringify(layoutPhone)}`);
  summary.labels.phone = layoutPhone;
  await page.screenshot({ path: path.join(SHOTS, 'studio-mobile.png') });
  step('screenshot 390x844', { labels: layoutPhone });

  // ---------------------------------------------------------------- neural (keyboard)
  // Two stylizations on a 500-face working mesh. (1) A long one (2000 iterations): wait
  // until its loss curve has been drawn with >= 3 points while it runs, whatever the
  // machine's speed, then cancel it from its job card with the keyboard. (2) A short one
  // (10 iterations) to the end: the curve then holds every iteration (losses.json) and
  // the result is shown in the view.
  phase = 'neural';
  await page.setViewportSize({ width: 1280, height: 800 });
  await tabTo('neural-content', 150); // past every job's buttons
  check((await page.locator('#neural-content').inputValue()) !== '', 'a content mesh is offered');
  await tabTo('neural-style');
  check((await page.locator('#neural-style').inputValue()) === 'cube', 'cube is the default style');
  const styles = await page.locator('#neural-style option').allInnerTexts();
  check(['Cube', 'Octahedron', 'Icosahedron', 'Decahedron'].every((x) => styles.includes(x))
    && styles.some((x) => x.startsWith('Mesh: ')), `built-in and uploaded styles offered: ${styles}`);
  const setNumber = async (id, value) => {
    await tabTo(id);
    await page.keyboard.press('Control+A');
    await page.keyboard.type(String(value));
  };
  const newStylization = (old) => page.waitForFunction((ids) => {
    const j = window.__studio.stats().jobs.find((x) => x.kind === 'stylization' && !ids.includes(x.id));
    return j ? j.id : null;
  }, old, { timeout: 10000 }).then((h) => h.jsonValue());
  const jobOf = (id) => page.evaluate((i) => window.__studio.stats().jobs.find((j) => j.id === i), id);

  // (1) long, canceled once the live curve has points
  await setNumber('neural-iterations', 2000);
  await setNumber('neural-faces', 500);
  await tabTo('start-neural');
  let known2 = (await stats()).jobs.map((j) => j.id);
  await page.keyboard.press('Enter');
  const longId = await newStylization(known2);
  await page.waitForFunction((id) => {
    const j = window.__studio.stats().jobs.find((x) => x.id === id);
    return j.status === 'running' && j.liveLossPoints >= 3;
  }, longId, { timeout: JOB_TIMEOUT_MS, polling: 200 });
  const live = await jobOf(longId);
  const card = page.locator(`#job-list li[data-job-id="${longId}"]`);
  check(await card.locator('canvas.loss-plot').isVisible(), 'the loss plot is shown while running');
  // back from the Start button to the job's Cancel button (Shift+Tab)
  const cancel = card.locator('button', { hasText: 'Cancel' });
  let onCancel = false;
  for (let i = 0; i < 60 && !onCancel; i++) {
    await page.keyboard.press('Shift+Tab');
    onCancel = await cancel.evaluate((b) => b === document.activeElement);
  }
  check(onCancel, 'the Cancel button is reachable with Shift+Tab');
  await page.keyboard.press('Enter');
  await page.waitForFunction((id) => window.__studio.stats().jobs.find((x) => x.id === id).status === 'canceled',
    longId, { timeout: 30000, polling: 200 });
  step('neural live + cancel', { job: longId, livePoints: live.liveLossPoints });

  // (2) short, to the end
  const ITER = 10;
  await setNumber('neural-iterations', ITER);
  await tabTo('start-neural');
  known2 = (await stats()).jobs.map((j) => j.id);
  await page.keyboard.press('Enter');
  const shortId = await newStylization(known2);
  const neural = await page.waitForFunction((id) => {
    const j = window.__studio.stats().jobs.find((x) => x.id === id);
    return ['succeeded', 'failed', 'canceled'].includes(j.status) ? j : null;
  }, shortId, { timeout: JOB_TIMEOUT_MS, polling: 250 }).then((h) => h.jsonValue());
  const neuralText = await page.locator(`#job-list li[data-job-id="${shortId}"]`).innerText();
  check(neural.status === 'succeeded', `stylization succeeded (${neuralText.replace(/\s+/g, ' ')})`);
  await page.waitForFunction(
    ([id, n]) => window.__studio.stats().jobs.find((j) => j.id === id).lossPoints === n,
    [shortId, ITER], { timeout: 10000 },
  );
  check(await page.locator(`#job-list li[data-job-id="${shortId}"] canvas.loss-plot`).isVisible(),
    'the loss plot is shown');
  await page.waitForFunction(() => window.__studio.members().length === 1, null, { timeout: 10000 });
  // the result is on the content's own vertices: the original is drawn over it as a
  // wireframe with the same vertex count, and the caption carries the metrics
  await page.waitForFunction(() => window.__studio.stats().ghosts.length === 1, null, { timeout: 20000 });
  const neuralCaption = await page.locator('#viewer-caption').innerText();
  check(/over the original/.test(neuralCaption) && /cubeness .* → /.test(neuralCaption)
    && /flipped faces/.test(neuralCaption), `stylization caption with metrics: ${neuralCaption}`);
  step('neural', { job: shortId, cached: neural.cached, points: ITER });
  summary.neural = { livePoints: live.liveLossPoints, cached: neural.cached, points: ITER };

  // ---------------------------------------------------------------- reload, sign out
  // jobs were followed on their event streams (GET /v1/jobs/{id}/events), not polled
  const followed = (await stats()).jobs.filter((j) => j.liveEvents > 0);
  check(followed.length >= 2 && (await stats()).jobs.every((j) => !j.polled),
    `jobs followed live, none polled: ${JSON.stringify((await stats()).jobs)}`);

  // the key lives in this tab's session: a reload opens the studio again, with the job
  // history read back from the API; signing out forgets the key
  phase = 'reload';
  await page.reload();
  await page.locator('#studio').waitFor({ state: 'visible' });
  check(!page.url().includes(KEY), 'still no key in the URL after a reload');
  await page.locator(`#job-list li[data-job-id="${job.id}"]`).waitFor();
  // the tuned line-up opened again: the sliders show the bands it used (its params)
  await page.locator(`#job-list li[data-job-id="${tuned.id}"] button`, { hasText: 'View' }).focus();
  await page.keyboard.press('Enter');
  await page.waitForFunction((id) => window.__studio.stats().shownJob === id, tuned.id, { timeout: 20000 });
  const back = await page.evaluate(() => window.__studio.weights());
  check(JSON.stringify(back.content_band) === JSON.stringify(tw.content_band) && back.style_gain === tw.style_gain
    && JSON.stringify(back.style_band) === JSON.stringify(tw.style_band),
  `after a reload the sliders show the shown job's bands: ${JSON.stringify(back)} vs ${JSON.stringify(tw)}`);
  const note4 = await bandsNote();
  check(note4.state === 'job' && note4.text.includes(`content [0, ${cut})`) && note4.reset,
    `the form says whose bands they are: ${JSON.stringify(note4)}`);
  step('reload: the shown job\'s bands', { note: note4.text });
  await page.locator('#sign-out').focus();
  await page.keyboard.press('Enter');
  await page.locator('#signin').waitFor({ state: 'visible' });
  check(await page.evaluate(() => sessionStorage.length === 0), 'sign-out removes the key');
  check((await focusedId()) === 'api-key', 'focus returns to the key field');
  step('reload and sign out');

  check(unexpectedErrors().length === 0, `no console errors: ${JSON.stringify(unexpectedErrors())}`);
  check(consoleErrors.some((e) => e.phase === 'wrong-key'), 'the 401 was seen (the console check works)');
  summary.ok = true;
  summary.expectedConsoleErrors = consoleErrors;
  summary.members = members.map((m) => m.name);
  summary.tunedWeights = tw;
  summary.glb = glbPath;
  summary.memberGlb = { name: firstMember, path: memberPath };
  summary.preview = { maxDiff, browserMs: st1.lastPreviewMs, serverMs: st1.lastServerMs };
  summary.consoleErrors = unexpectedErrors();
  summary.seconds = (Date.now() - t0) / 1000;
} catch (err) {
  await recordFailure(summary, context, err, path.join(WORK, 'failure.png'),
    { sets: '#set-select' });
  summary.consoleErrors = unexpectedErrors();
} finally {
  await finish(summary, context, profile);
}
