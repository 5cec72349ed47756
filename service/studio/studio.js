// Lineup Studio: the page's entry point. It owns sign-in and sign-out, makes the 3D view,
// wires the panels to each other (state.js hooks) and to the page, and exposes the
// read-only test hook. Everything goes through the public API (api.js), nothing private.
//
// Flow: sign in (key in sessionStorage) -> upload a style car (meshes.js) -> Start line-up
// (lineup.js: POST /v1/lineups with the bands of the sliders) -> the job is polled
// (jobs.js: GET /v1/jobs/{id}) -> its GLB is loaded into the view (viewer.js) -> moving a
// slider re-mixes every member through POST /v1/preview and writes the answer into the
// member's position buffer in place (preview.js). Stylizations: neural.js.

import { keyStore } from './api.js';
import { $, announce, showProblem } from './dom.js';
import { wireFit } from './fit.js';
import { wireFitView } from './fitview.js';
import { viewMeshes } from './ghost.js';
import { refreshJobs, stopPolling } from './jobs.js';
import { openJob, refreshSets, stopSetsRefresh, wireLineup } from './lineup.js';
import { refreshMeshes, wireMeshes } from './meshes.js';
import { renderStylization, startStylization, wireNeural } from './neural.js';
import { currentWeights, setTuningEnabled, wirePreview } from './preview.js';
import { api, hooks, state } from './state.js';
import { LineupViewer } from './viewer.js';

// ------------------------------------------------------------------ sign-in

async function signIn(key, { quiet = false } = {}) {
  const prev = keyStore.get();
  keyStore.set(key);
  try {
    await api.get('/v1/meshes', { limit: 1 });
  } catch (err) {
    if (prev && prev !== key) keyStore.set(prev);
    else keyStore.clear();
    if (!quiet) showProblem($('signin-error'), err);
    return false;
  }
  showProblem($('signin-error'), null);
  $('api-key').value = '';
  $('signin').hidden = true;
  $('studio').hidden = false;
  $('session').hidden = false;
  ensureViewer();
  $('choose-files').focus(); // the next step of the main flow
  announce('Signed in. Upload a style mesh or pick one, then start a line-up.');
  // meshes and sets first: the jobs list names meshes and sets by name
  const loaded = await Promise.allSettled([refreshMeshes(), refreshSets()]);
  loaded.concat(await Promise.allSettled([refreshJobs()])).forEach((r) => {
    if (r.status === 'rejected') announce(`Could not load the studio: ${r.reason.message}`);
  });
  return true;
}

function signOut() {
  keyStore.clear();
  stopPolling();
  stopSetsRefresh();
  state.jobs.clear();
  state.shown = null;
  state.fitShown = null;
  state.chosenFits.clear();
  state.fitOutcomes.clear();
  state.fitAttempt = null;
  state.lastFitAttempt = null;
  $('fit-panel').hidden = true;
  $('fit-progress-row').hidden = true;
  $('job-list').replaceChildren();
  if (state.viewer) state.viewer.clear();
  $('viewport-empty').hidden = false;
  setTuningEnabled(false);
  $('studio').hidden = true;
  $('session').hidden = true;
  $('signin').hidden = false;
  $('api-key').focus();
  announce('Signed out; the key was removed from this tab.');
}

function ensureViewer() {
  if (state.viewer) return;
  const viewer = new LineupViewer($('viewport'));
  state.viewer = viewer;
  viewer.controls.listenToKeyEvents($('viewport'));
  if (!viewer.webgl) {
    $('viewport-empty').textContent = `WebGL is not available in this browser (${viewer.webglError}); the line-up can still be downloaded.`;
  }
}

// ------------------------------------------------------------------ wiring

function init() {
  hooks.openJob = openJob;
  hooks.renderJob.stylization = renderStylization;
  $('signin-form').addEventListener('submit', (e) => {
    e.preventDefault();
    const key = $('api-key').value.trim();
    if (key) signIn(key);
  });
  $('sign-out').addEventListener('click', signOut);
  wireMeshes();
  wireLineup();
  wireFit();
  wireFitView();
  $('neural-form').addEventListener('submit', startStylization);
  wireNeural();
  wirePreview();
  $('refresh-jobs').addEventListener('click', () => refreshJobs().catch((err) => announce(err.message)));
  const key = keyStore.get();
  if (key) signIn(key, { quiet: true });
  else $('api-key').focus();
}

// A read-only hook for tests and debugging: copies and summaries, never the live objects.
// The view is made at sign-in, so each accessor reads state.viewer when it is called.
Object.defineProperty(window, '__studio', {
  value: Object.freeze({
    members: () => (state.viewer ? state.viewer.summary() : []),
    positions: (name) => (state.viewer ? state.viewer.positions(name) : null),
    sceneMeshCount: () => {
      let n = 0;
      if (state.viewer) state.viewer.scene.traverse((o) => { if (o.isMesh && o.userData.member) n += 1; });
      return n;
    },
    stats: () => {
      const { viewer } = state;
      return {
        previewRounds: state.preview.rounds,
        previewErrors: state.preview.errors,
        lastPreviewMs: state.preview.lastMs,
        lastServerMs: state.preview.lastServerMs,
        geometryUpdates: viewer ? viewer.updates : 0,
        heatmap: viewer ? viewer.heatmap : false,
        hasSources: viewer ? viewer.hasSources() : false,
        ghosts: viewer ? [...viewer.members.keys()].filter((n) => viewer.hasGhost(n)) : [],
        webgl: viewer ? viewer.webgl : null,
        shownJob: state.shown ? state.shown.jobId : null,
        fitShown: state.fitShown ? { ...state.fitShown } : null,
        // the fit in flight and the last one that ended (distinct progress values drawn)
        fitAttempt: state.fitAttempt
          ? { ...state.fitAttempt, done: undefined, progress: [...state.fitAttempt.progress] } : null,
        lastFitAttempt: state.lastFitAttempt
          ? { ...state.lastFitAttempt, progress: [...state.lastFitAttempt.progress] } : null,
        chosenFits: Object.fromEntries(state.chosenFits),
        jobs: [...state.jobs.values()].map((e) => ({
          id: e.job.id,
          kind: e.job.kind,
          status: e.job.status,
          lossPoints: e.losses.length, // points of the loss curve drawn now
          liveLossPoints: e.livePoints || 0, // most points drawn while the job was running
          cached: Boolean(e.job.cache_hit),
          liveEvents: e.liveEvents || 0, // events received on the job's stream
          polled: Boolean(e.streamFailed), // followed by the polling fallback instead
        })),
        previewBusy: state.preview.busy,
      };
    },
    weights: () => currentWeights(),
    // every mesh in the view with its role (member, original, style, ghost) and box
    viewMeshes: () => viewMeshes(state.viewer),
  }),
  writable: false,
  configurable: false,
});

init();
