// Unit checks of the studio's pure helpers, in node (no browser): run by
// tests/studio/test_studio_units.py, which compares the printed values with independent
// Python implementations (matplotlib's viridis, numpy norms).
//
// Input: a JSON object on argv[2] {t: [...], p: [...], q: [...]}; output: one JSON line.

import { displacement, seamHead, spread, viridis } from '../../service/studio/viewer.js';
import { lossSeries, toSeries } from '../../service/studio/plot.js';
import { Api, itemsOf } from '../../service/studio/api.js';
import { NOISE_WARN, applySimilarity, interiorGroups, reportRows, similarityRows } from '../../service/studio/fitreport.js';
import { AXES, UNITS, fitBody, optionRows, optionsLabel, parseLandmarks } from '../../service/studio/fitoptions.js';
import { bandsNote, clampedNote, defaultPositions, describeWeights, positionsOf, weightsOf } from '../../service/studio/bands.js';
import { overlaps, separate } from '../../service/studio/labels.js';

const input = JSON.parse(process.argv[2]);
const out = {};
out.viridis = input.t.map((t) => viridis(t));
out.displacement = Array.from(displacement(Float32Array.from(input.p), Float32Array.from(input.q)));
// a seam-split member: file vertex j shows mesh vertex seam[j] (lineup/surface.py)
out.spread = Array.from(spread(Float32Array.from(input.p.slice(0, 12)), [0, 1, 2, 3, 1, 2]));
out.seamHead = [seamHead([0, 1, 2, 3, 1, 2]), seamHead([0, 1, 2]), seamHead([])];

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
out.noiseWarn = NOISE_WARN;
out.cleanNoiseRow = reportRows({ ...input.report, input_noise: 0.0002 }).find(([k]) => k === 'input_noise');
out.interiorGroups = input.interiorCases.map(([ranges, n]) => interiorGroups(ranges, n));
// the labels say what was given and what detected
const labels = (params) => Object.fromEntries(reportRows(input.report, params).map(([k, label]) => [k, label]));
out.reportLabels = [labels(null), labels({ unit: 'auto', up_axis: 'auto' }), labels({ unit: 'cm', up_axis: 'z', forward_axis: 'auto' })];

// the fit options: the landmarks field against the API's own validation, the body
out.axes = AXES;
out.units = UNITS;
out.landmarks = input.landmarks.map((text) => parseLandmarks(text, input.nTemplate));
out.fitBody = fitBody(input.fitOptions);
out.fitBodyDefault = fitBody({ ...input.fitOptions, template: '', landmarks: null });
out.optionRows = optionRows(input.fitParams);

// the bands a line-up is started with: the defaults per reach k, a job's weights put
// back on the sliders (the API's own dumps, from Python), the form's note
out.bands = {
  defaults: [30, 100, 300].map((k) => weightsOf(defaultPositions(k))),
  fromJob: input.jobWeights.map(([w, k]) => {
    const { pos, exact, why } = positionsOf(w, k);
    return { weights: weightsOf(pos), exact, why };
  }),
  notes: [
    bandsNote(defaultPositions(100), 100),
    bandsNote(defaultPositions(30), 30),
    bandsNote({ ...defaultPositions(100), contentCut: 20, styleLo: 20, styleGain: 1.5 }, 100),
    bandsNote({ ...defaultPositions(100), contentCut: 20 }, 100, { label: 'the shown line-up (abc)' }),
    bandsNote(defaultPositions(100), 100, { label: 'the shown line-up (abc)' }),
  ],
  describe: describeWeights({ content_band: [0, 20], style_band: [20, 60], ramp: 4, style_gain: 1.5 }),
  clamped: input.clampedResults.map((extra) => clampedNote({ result: { extra } })),
};

// labels: every case of rectangles comes back with no two overlapping, moved only up or down
const labelCases = input.labelRects.map(({ rects, bounds }) => {
  const dy = separate(rects, bounds);
  const moved = rects.map((r, i) => ({ ...r, top: r.top + dy[i], bottom: r.bottom + dy[i] }));
  let overlapsLeft = 0;
  for (let i = 0; i < moved.length; i++) {
    for (let j = i + 1; j < moved.length; j++) if (overlaps(moved[i], moved[j])) overlapsLeft += 1;
  }
  return { dy, overlapsLeft, aboveBounds: moved.filter((r) => bounds && r.top < bounds.top).length };
});
out.labels = labelCases;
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
