// The studio's shared state, in one place. Every panel module reads and writes this
// object (and only this one); none of them keeps mutable state of its own at module
// level, so what the page knows at any moment is what is written here.

import { Api, keyStore } from './api.js';

/** The public API of the service this page is served by (the page lives at <root>/studio/). */
export const api = new Api(new URL('../', document.baseURI).href, () => keyStore.get());

export const state = {
  /** the meshes of this tenant, built-in cars included (GET /v1/meshes?builtin=true) */
  meshes: [],
  /** the prototype sets and the state of their bases (GET /v1/prototype-sets) */
  sets: [],
  /** the timer that re-reads the sets while their bases are computed (lineup.js) */
  setsTimer: null,
  /** id -> {job, el, losses: [], livePoints, onDone, fresh} (jobs.js) */
  jobs: new Map(),
  /** the job-status polling: the interval timer, and whether a poll round is in flight */
  poll: { timer: null, busy: false },
  /** the line-up shown in the view: {jobId, style, method, members: [{name, meshId}], ready} */
  shown: null,
  /**
   * the line-up whose bands were put on the sliders when it was opened ({jobId, label});
   * null once the user moves a slider or resets them (preview.js, the form's bands note)
   */
  bandsFrom: null,
  /** modes the sliders reach: the prototype set's basis k (the server's default is 100) */
  basisK: 100,
  /** the live re-mix (preview.js): one round in flight at most, moves during it coalesced */
  preview: {
    busy: false, dirty: false, rounds: 0, lastMs: null, lastServerMs: null, errors: 0, lastRoundAt: 0,
  },
  /** the fit shown in the view: {jobId, originalId, fittedId, original: ghost loaded} (fitview.js) */
  fitShown: null,
  /**
   * the fit the line-up uses, per original and set: "<mesh id> <set name>" -> fitted mesh
   * id (fit.js). The last fit that succeeded in this tab (or the one "Use this fit"
   * picked); not the newest mesh record: a re-fit answered from the cache, or one whose
   * options give a fit made before, returns an older record
   */
  chosenFits: new Map(),
  /** how the last fit of "<mesh id> <set name>" ended in this tab: 'succeeded' | 'refused' | 'failed' | 'canceled' */
  fitOutcomes: new Map(),
  /**
   * the fit job in flight from the Fit button or Start line-up: {jobId, key, meshId,
   * setName, previousId (the fit in use when it started, kept in view meanwhile),
   * progress: [distinct progress values drawn]} (fit.js)
   */
  fitAttempt: null,
  /** the last fit attempt once it ended: fitAttempt plus {status, outcome, fittedId} (test hook) */
  lastFitAttempt: null,
  /** the three.js view (viewer.js LineupViewer), made at sign-in */
  viewer: null,
};

/**
 * What one panel calls in another without importing it, filled once by studio.js. The
 * jobs list shows every kind of job, but opening a result (lineup.js) and drawing a loss
 * curve (neural.js) belong to other panels that themselves import the jobs list; going
 * through these hooks keeps the module graph free of cycles.
 */
export const hooks = {
  /** open a finished job in the 3D view: (jobId) => Promise */
  openJob: async () => {},
  /** per job kind, extra rendering after the common job row: kind -> (entry, prevStatus) => void */
  renderJob: {},
};
