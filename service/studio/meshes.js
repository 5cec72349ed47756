// The meshes panel: upload (file dialog or drag and drop), the list of meshes, and the
// mesh selects of the line-up and neural forms, which list the same meshes.

import { itemsOf } from './api.js';
import { $, announce, option, showProblem } from './dom.js';
import { fitStatus, renderFitNote, selectedSet } from './fitstate.js';
import { api, state } from './state.js';

/** Whether an upload's repair report (lineup.meshio.RepairReport) names any problem. */
export const repairNeeded = (r) => ['welded_vertices', 'degenerate_faces', 'sliver_faces',
  'duplicate_faces', 'unreferenced_vertices', 'flipped_faces'].some((k) => Number(r[k]) > 0);

export async function refreshMeshes() {
  const answer = await api.get('/v1/meshes', { limit: 500, builtin: true });
  state.meshes = itemsOf(answer, 'meshes');
  renderMeshes();
}

function renderMeshes() {
  const rows = $('mesh-rows');
  rows.replaceChildren();
  const list = [...state.meshes].sort((a, b) => Number(a.builtin) - Number(b.builtin));
  if (!list.length) {
    const tr = document.createElement('tr');
    tr.innerHTML = '<td colspan="3" class="empty">No meshes yet.</td>';
    rows.append(tr);
  }
  for (const m of list) {
    const tr = document.createElement('tr');
    tr.dataset.meshId = m.id;
    const name = document.createElement('td');
    name.textContent = m.builtin ? `${m.name} (built-in)` : m.name;
    name.title = m.fitted_from ? `${m.id}, fitted from ${m.fitted_from}` : m.id;
    if (m.repair && repairNeeded(m.repair)) name.title += ` · ${m.repair.summary}`;
    // "will be fitted" / "fitted" against the selected set (fitstate.js fills it)
    const tag = document.createElement('span');
    tag.className = 'fit-tag';
    tag.hidden = true;
    name.append(' ', tag);
    const nv = document.createElement('td');
    nv.className = 'num';
    nv.textContent = String(m.n_vertices);
    const topo = document.createElement('td');
    topo.className = 'topo';
    topo.textContent = m.topology_id;
    tr.append(name, nv, topo);
    rows.append(tr);
  }
  fillMeshSelect($('style-select'), list, 'Upload a style mesh first', $('style-select').value);
  fillMeshSelect($('neural-content'), list, 'No meshes yet', $('neural-content').value);
  // Uploaded meshes can be neural styles too (after the four built-in solids).
  const ns = $('neural-style');
  const keep = ns.value;
  for (const o of [...ns.options]) if (o.dataset.mesh) o.remove();
  for (const m of list.filter((x) => !x.builtin)) {
    const o = option(m.id, `Mesh: ${m.name}`);
    o.dataset.mesh = '1';
    ns.append(o);
  }
  if ([...ns.options].some((o) => o.value === keep)) ns.value = keep;
  renderFitNote();
}

function fillMeshSelect(sel, list, emptyText, keep) {
  sel.replaceChildren();
  if (!list.length) {
    sel.append(option('', emptyText));
    return;
  }
  for (const m of list) {
    sel.append(option(m.id, `${m.name}${m.builtin ? ' (built-in)' : ''} · ${m.n_vertices} v`));
  }
  if (keep && list.some((m) => m.id === keep)) sel.value = keep;
  else {
    const firstUpload = list.find((m) => !m.builtin);
    sel.value = (firstUpload || list[0]).id;
  }
}

async function uploadFiles(files) {
  showProblem($('upload-error'), null);
  let last = null;
  for (const file of files) {
    announce(`Uploading ${file.name}…`);
    const form = new FormData();
    form.append('file', file, file.name);
    form.append('name', file.name.replace(/\.[^.]+$/, ''));
    try {
      last = await api.json('POST', '/v1/meshes', { body: form });
      const set = selectedSet();
      const fit = fitStatus(last, set) === 'will-be-fitted'
        ? ` Another connectivity than ${set.name}: it will be fitted.` : '';
      const repair = last.repair && repairNeeded(last.repair) ? ` ${last.repair.summary}.` : '';
      announce(`Uploaded ${file.name}: ${last.n_vertices} vertices, topology ${last.topology_id}.${fit}${repair}`);
    } catch (err) {
      showProblem($('upload-error'), err);
      announce(`Upload of ${file.name} failed: ${err.message}`);
    }
  }
  await refreshMeshes();
  // both forms follow the newest upload: it is what the user wants to work on next
  if (last) {
    const before = $('style-select').value;
    $('style-select').value = last.id;
    $('neural-content').value = last.id;
    // another style: what follows a change of the select (the fit note, the bands' defaults)
    if (before !== last.id) $('style-select').dispatchEvent(new Event('change'));
    else renderFitNote();
  }
}

/** The file dialog (behind a real button, for keyboard users) and the drop zone. */
export function wireMeshes() {
  $('choose-files').addEventListener('click', () => $('file-input').click());
  $('style-select').addEventListener('change', renderFitNote);
  $('file-input').addEventListener('change', (e) => {
    const files = [...e.target.files];
    e.target.value = '';
    if (files.length) uploadFiles(files);
  });
  wireDropzone();
}

function wireDropzone() {
  const zone = $('dropzone');
  const stop = (e) => {
    e.preventDefault();
    e.stopPropagation();
  };
  for (const t of ['dragenter', 'dragover']) {
    zone.addEventListener(t, (e) => {
      stop(e);
      zone.classList.add('over');
    });
  }
  for (const t of ['dragleave', 'drop']) {
    zone.addEventListener(t, (e) => {
      stop(e);
      zone.classList.remove('over');
    });
  }
  zone.addEventListener('drop', (e) => {
    const files = [...(e.dataTransfer ? e.dataTransfer.files : [])];
    if (files.length) uploadFiles(files);
  });
  // a file dropped next to the zone must not navigate the tab away from the studio
  window.addEventListener('dragover', (e) => e.preventDefault());
  window.addEventListener('drop', (e) => e.preventDefault());
}
