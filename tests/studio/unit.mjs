// Unit checks of the studio's pure helpers, in node (no browser): run by
// tests/studio/test_studio_units.py, which compares the printed values with independent
// Python implementations (matplotlib's viridis, numpy norms).
//
// Input: a JSON object on argv[2] {t: [...], p: [...], q: [...]}; output: one JSON line.

import { displacement, viridis } from '../../service/studio/viewer.js';
import { lossSeries, toSeries } from '../../service/studio/plot.js';
import { itemsOf } from '../../service/studio/api.js';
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

// the fit options: the landmarks field against the API's own validation, the body
out.axes = AXES;
out.units = UNITS;
out.landmarks = input.landmarks.map((text) => parseLandmarks(text, input.nTemplate));
out.fitBody = fitBody(input.fitOptions);
out.optionRows = optionRows(input.fitParams);
out.optionsLabel = [optionsLabel(input.fitParams), optionsLabel({ template: 'compact', up_axis: 'auto', unit: 'auto' })];
console.log(JSON.stringify(out));
