import { chromium } from 'playwright-core';
import fs from 'node:fs';
const ctx = await chromium.launchPersistentContext(fs.mkdtempSync('/tmp/prof-'), { executablePath: '/usr/bin/chromium', headless: true, args: ['--no-sandbox','--disable-gpu'], viewport: { width: 1280, height: 800 } });
const page = ctx.pages()[0];
const errs = []; page.on('console', m => { if (m.type() === 'error') errs.push(m.text()); });
await page.goto('http://127.0.0.1:8790/studio/');
await page.fill('#api-key', 'devkey-0123456789'); await page.press('#api-key', 'Enter');
await page.locator('#studio').waitFor();
await page.waitForTimeout(1000);
await page.selectOption('#neural-style', 'cube');
await page.fill('#neural-iterations', '45');
const known = (await page.evaluate(() => window.__studio.stats().jobs.map(j => j.id)));
await page.click('#start-neural');
const t0 = Date.now();
for (let i = 0; i < 120; i++) {
  await page.waitForTimeout(1000);
  const s = await page.evaluate((known) => window.__studio.stats().jobs.find(j => j.kind === 'stylization' && !known.includes(j.id)), known);
  const stage = await page.locator('#job-list li').first().innerText();
  if (i % 5 === 0) console.log((Date.now()-t0)/1000, JSON.stringify(s), stage.replace(/\s+/g,' ').slice(0,200));
  if (stage.includes('optimize') && /[4-8]\d %/.test(stage)) await page.locator('#jobs').screenshot({ path: '/tmp/neural-running.png' });
  if (s && ['succeeded','failed','canceled'].includes(s.status)) { console.log('done', s.status, stage.replace(/\s+/g,' ')); break; }
}
await page.waitForTimeout(1500);
await page.locator('#jobs').screenshot({ path: '/tmp/neural-jobs.png' });
await page.screenshot({ path: '/tmp/neural-full.png' });
console.log('errors', errs);
await ctx.close();
