// /docs and /redoc render in headless Chromium with every non-loopback request blocked.
// Usage: node docs_offline.mjs BASE_URL  -> prints one JSON line with what rendered.
import { chromium } from 'playwright-core';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';

const base = process.argv[2];
const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'docs-offline-'));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: '/usr/bin/chromium',
  headless: true,
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
         '--no-first-run', '--disable-component-update', '--disable-sync'],
});
const blocked = [];
const failed = [];
await context.route('**/*', (route) => {
  const url = new URL(route.request().url());
  if (url.hostname === '127.0.0.1') return route.continue();
  blocked.push(url.href);
  return route.abort();
});
const out = { blocked, failed };
try {
  const page = context.pages()[0] || (await context.newPage());
  page.setDefaultTimeout(30000);
  page.on('requestfailed', (r) => failed.push(r.url()));
  page.on('pageerror', (e) => failed.push(`pageerror: ${e.message}`));
  await page.goto(`${base}/docs`);
  await page.waitForSelector('.opblock', { timeout: 30000 });
  out.swaggerOperations = await page.locator('.opblock').count();
  out.swaggerTitle = await page.locator('.info .title').first().innerText();
  await page.goto(`${base}/redoc`);
  await page.waitForSelector('[data-section-id^="tag/"]', { timeout: 30000 });
  out.redocSections = await page.locator('[data-section-id]').count();
} catch (e) {
  out.error = String(e);
} finally {
  await context.close();
  fs.rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(out));
