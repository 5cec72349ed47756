// What the studio's browser tests (e2e.mjs, fit_e2e.mjs) share: the environment, the
// step log and its JSON summary, Debian's headless Chromium, and the failure report.
// Each test is one script that prints the summary as its last stdout line and exits 0
// only when every check held; tests/studio/test_studio_e2e.py reads that line.

import fs from 'node:fs';
import path from 'node:path';
import { chromium } from 'playwright-core';

/** The environment variable `k` (or `fallback`); a missing one is a setup error. */
export function env(k, fallback) {
  const v = process.env[k] ?? fallback;
  if (v === undefined) throw new Error(`${k} is not set`);
  return v;
}

/** A run's clock, its stderr log, `check` and the summary its steps are recorded in. */
export function startRun(tag) {
  const t0 = Date.now();
  const log = (...a) => console.error(`[${tag} ${((Date.now() - t0) / 1000).toFixed(1)}s]`, ...a);
  const summary = { steps: [] };
  const step = (name, extra = {}) => {
    summary.steps.push({ name, t: (Date.now() - t0) / 1000, ...extra });
    log(name, Object.keys(extra).length ? JSON.stringify(extra) : '');
  };
  const check = (cond, msg) => {
    if (!cond) throw new Error(`assertion failed: ${msg}`);
  };
  return { t0, log, summary, step, check };
}

/** Debian's Chromium (no browser download: the tests run offline), headless, with a
 * throw-away profile under `work`; `options` adds to or overrides the context's. */
export async function launchStudioBrowser(work, options = {}) {
  const profile = fs.mkdtempSync(path.join(work, 'chromium-profile-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: '/usr/bin/chromium',
    headless: true,
    args: [
      '--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
      '--disable-quic', '--no-first-run', '--disable-component-update', '--disable-sync',
    ],
    viewport: { width: 1280, height: 800 },
    deviceScaleFactor: 1,
    ...options,
  });
  return { context, profile };
}

/** The context's page, with a 20 s default timeout and every console error and page
 * error pushed onto `errors` (as text). */
export async function studioPage(context, errors) {
  const page = context.pages()[0] || (await context.newPage());
  page.setDefaultTimeout(20000);
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(`pageerror: ${e.message}`));
  return page;
}

/** Open the studio at `url`, sign in with `key` by the keyboard and wait until the
 * studio and the built-in set are there. */
export async function signIn(page, url, key) {
  await page.goto(url);
  await page.waitForFunction(() => window.__studio !== undefined);
  await page.keyboard.type(key);
  await page.keyboard.press('Enter');
  await page.locator('#studio').waitFor({ state: 'visible' });
  await page.locator('#set-select option[value="builtin"]').waitFor({ state: 'attached' });
}

/** Record `err` in the summary with what the page showed (`fields`: name -> selector,
 * besides the status line and the job list) and a full-page screenshot `shot`. */
export async function recordFailure(summary, context, err, shot, fields = {}) {
  summary.ok = false;
  summary.error = String(err && err.stack ? err.stack : err);
  try {
    const p = context.pages()[0];
    if (p) {
      summary.page = {
        status: await p.locator('#status').innerText(),
        jobs: (await p.locator('#job-list').innerText()).replace(/\s+/g, ' ').slice(0, 1500),
      };
      for (const [name, selector] of Object.entries(fields)) {
        summary.page[name] = await p.locator(selector).innerText();
      }
      await p.screenshot({ path: shot, fullPage: true });
    }
  } catch {
    /* the failure itself is what matters */
  }
}

/** Close the browser, drop its profile, print the summary line and exit with it. */
export async function finish(summary, context, profile) {
  await context.close();
  fs.rmSync(profile, { recursive: true, force: true });
  console.log(JSON.stringify(summary));
  process.exit(summary.ok ? 0 : 1);
}
