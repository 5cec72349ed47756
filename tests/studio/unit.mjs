// Unit checks of the studio's pure helpers, in node (no browser): run by
// tests/studio/test_studio_units.py, which compares the printed values with independent
// Python implementations (matplotlib's viridis, numpy norms).
//
// Input: a JSON object on argv[2] {t: [...], p: [...], q: [...]}; output: one JSON line.

import { displacement, viridis } from '../../service/studio/viewer.js';
import { lossSeries, toSeries } from '../../service/studio/plot.js';
import { Api, itemsOf } from '../../service/studio/api.js';
import { applySimilarity, reportRows, similarityRows } from '../../service/studio/fitreport.js';
import { AXES, UNITS, fitBody, optionRows, optionsLabel, parseLandmarks } from '../../service/studio/fitoptions.js';

const input = JSON.parse(process.argv[2]);
const out = {};
out.viridis = input.t.map((t) => viridis(t));
out.displacement = Array.from(displacement(Float32Array.from(input.p), Float32Array.from(input.q)));

// loss series as the studio accumulates it from polled job snapshots
const entry = { losses: [] };
const snap = (info) => lossSeries(entry, { info });
snap({ iteration: 0, total: 10, content: 1, style: 9 });
snap({ iteration: 0, total: 10 }); // the same snapshot polled twice
snap({ iteration: 5, total: 4 });
snap({ iteration: 3, total: 6 }); // out of order
out.accumulated = entry.losses.map((p) => [p.iteration, p.total]);
snap({ iteration: 0, total: 7, member: 'sedan' }); // the next content mesh restarts
out.afterMemberSwitch = entry.losses.map((p) => [p.iteration, p.total]);
snap({ iteration: 1, total: 5, member: 'sedan' });
out.sameMember = entry.losses.map((p) => [p.iteration, p.total]);
snap({ losses: [{ iteration: 0, total: 3 }, { iteration: 1, loss: 2 }, { iteration: 2 }] });
out.fullList = entry.losses.map((p) => [p.iteration, p.total]);
out.noInfo = lossSeries({ losses: [] }, {}).length;
out.toSeries = toSeries([{ total: 1 }, { iteration: 7, total: 0.5 }]).map((p) => [p.iteration, p.total]);

out.itemsOf = [
  itemsOf([1, 2]).length,
  itemsOf({ items: [1, 2, 3], count: 3 }).length,
  itemsOf({ jobs: [1] }, 'jobs').length,
  itemsOf(null).length,
];

// the fit report's similarity as the studio applies it to the original, and its rows
out.similarity = Array.from(applySimilarity(input.transform, input.p));
out.similarityRows = similarityRows(input.transform);
out.reportRows = reportRows(input.report);
// the labels say what was given and what detected
const labels = (params) => Object.fromEntries(reportRows(input.report, params).map(([k, label]) => [k, label]));
out.reportLabels = [labels(null), labels({ unit: 'auto', up_axis: 'auto' }), labels({ unit: 'cm', up_axis: 'z', forward_axis: 'auto' })];

// the fit options: the landmarks field against the API's own validation, the body
out.axes = AXES;
out.units = UNITS;
out.landmarks = input.landmarks.map((text) => parseLandmarks(text, input.nTemplate));
out.fitBody = fitBody(input.fitOptions);
out.optionRows = optionRows(input.fitParams);
out.optionsLabel = [optionsLabel(input.fitParams), optionsLabel({ template: 'compact', up_axis: 'auto', unit: 'auto' })];
// the event-stream reader: a stream that stays open but silent is given up with
// code stream-idle (the caller then polls); keep-alive comments keep a stream alive
// for longer than the idle limit
globalThis.location ??= { href: 'http://studio.test/studio/' };
const enc = new TextEncoder();
const sse = (start) => async () => new Response(new ReadableStream({ start }),
  { status: 200, headers: { 'content-type': 'text/event-stream' } });
const client = new Api('http://studio.test/', () => 'key');
async function follow(idleMs) {
  const events = [];
  const end = await client.events('/v1/jobs/j/events', (name, data) => events.push([name, data.status]),
    undefined, idleMs).then(() => 'closed', (err) => err.code);
  return { end, events };
}
globalThis.fetch = sse((c) => {
  c.enqueue(enc.encode('retry: 1000\n\nevent: snapshot\ndata: {"status": "running"}\n\n'));
}); // ... and nothing more, never closed
out.idleStream = await follow(150);
globalThis.fetch = sse((c) => {
  let n = 0;
  const t = setInterval(() => {
    n += 1;
    if (n <= 40) c.enqueue(enc.encode(': keep-alive\n\n'));
    else {
      c.enqueue(enc.encode('event: status\ndata: {"status": "succeeded"}\n\n'));
      clearInterval(t);
      c.close();
    }
  }, 25); // 40 x 25 ms = 1 s of keep-alives, twice the idle limit
});
out.keptAlive = await follow(500);
console.log(JSON.stringify(out));
