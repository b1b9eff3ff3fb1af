// The recmv dashboard: the job list, a job's page (progress over SSE, stages, mask IoU, warnings,
// artifacts, the 3D viewer) and the upload form. It uses only the documented /v1 API.

import { followEvents } from './sse.js';

const KEY = 'recmv.apiKey';
const POLL_MS = 3000;
const $ = (id) => document.getElementById(id);
const COLOURS = ['#2b6cb0', '#c05621', '#2f855a', '#6b46c1'];

// What the browser test reads: every progress value the bar showed, and the viewer once loaded.
export const state = { progressHistory: [], viewer: null, job: null };
window.recmvDashboard = state;

function authHeaders() {
  const key = sessionStorage.getItem(KEY);
  return key ? { Authorization: `Bearer ${key}` } : {};
}

class ApiError extends Error {
  constructor(status, problem) {
    super(problem?.detail || problem?.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

async function api(path, options = {}) {
  const resp = await fetch(path, { ...options, headers: { ...authHeaders(), ...(options.headers || {}) } });
  if (!resp.ok) {
    let problem = null;
    try { problem = await resp.json(); } catch { /* not JSON */ }
    throw new ApiError(resp.status, problem);
  }
  return resp;
}

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'class') e.className = v;
    // Through the CSSOM: the CSP allows no style attributes.
    else if (k === 'style') v.split(';').filter(Boolean).forEach((d) => { const [p, x] = d.split(':'); e.style.setProperty(p.trim(), x.trim()); });
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

function banner(message) {
  const b = $('banner');
  b.hidden = !message;
  b.textContent = message || '';
}

function showError(e) {
  if (e instanceof ApiError && e.status === 401) {
    banner(`The server needs an API key: ${e.message}`);
  } else {
    banner(e.message || String(e));
  }
}

const pct = (x) => `${Math.round(100 * x)}%`;
const time = (s) => (s ? new Date(s).toLocaleString() : '');
function duration(s) {
  if (s == null) return '';
  if (s < 60) return `${s.toFixed(1)} s`;
  const m = Math.floor(s / 60);
  return `${m} min ${Math.round(s - 60 * m)} s`;
}

// ---- API key ----
$('api-key').value = sessionStorage.getItem(KEY) || '';
$('key-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  const key = $('api-key').value.trim();
  if (key) sessionStorage.setItem(KEY, key); else sessionStorage.removeItem(KEY);
  banner('');
  route();
});
$('key-clear').addEventListener('click', () => {
  sessionStorage.removeItem(KEY);
  $('api-key').value = '';
  route();
});

// ---- job list ----
let listTimer = null;
let nextCursor = null;

function jobRow(j) {
  const bar = el('div', { class: 'progress mini' }, el('div', { class: 'bar', style: `width:${pct(j.progress)}` }));
  return el('tr', { 'data-job': j.id },
    el('td', {}, el('a', { href: `#/jobs/${encodeURIComponent(j.id)}` }, j.id.slice(0, 12))),
    el('td', {}, el('span', { class: `status ${j.status}` }, j.status)),
    el('td', {}, j.garments.join(', ')),
    el('td', {}, j.preset),
    el('td', {}, bar),
    el('td', {}, time(j.created_at)));
}

async function loadJobs(append = false) {
  const params = new URLSearchParams({ limit: '20' });
  const status = $('status-filter').value;
  if (status) params.set('status', status);
  if (append && nextCursor) params.set('cursor', nextCursor);
  try {
    const page = await (await api(`/v1/jobs?${params}`)).json();
    const rows = $('job-rows');
    if (!append) rows.replaceChildren();
    for (const j of page.jobs) rows.append(jobRow(j));
    if (!rows.children.length) rows.append(el('tr', {}, el('td', { colspan: '6', class: 'muted' }, 'no jobs')));
    nextCursor = page.next_cursor;
    $('more').hidden = !nextCursor;
    $('jobs-updated').textContent = `updated ${new Date().toLocaleTimeString()}`;
    banner('');
  } catch (e) {
    showError(e);
  }
}

$('status-filter').addEventListener('change', () => loadJobs());
$('more').addEventListener('click', () => loadJobs(true));

// ---- upload ----
let capture = null;

function contentType(file) {
  return /\.zip$/i.test(file.name) ? 'application/zip' : 'application/gzip';
}

async function upload(file) {
  $('upload-status').textContent = `uploading ${file.name} (${(file.size / 1e6).toFixed(1)} MB)…`;
  $('capture').hidden = true;
  try {
    const resp = await api('/v1/captures', { method: 'POST', body: file, headers: { 'Content-Type': contentType(file) } });
    capture = await resp.json();
    $('upload-status').textContent = `capture ${capture.id} accepted`;
    showCapture(capture);
  } catch (e) {
    const problems = e.problem?.problems?.map((p) => `${p.file}${p.field ? ` ${p.field}` : ''}: ${p.message}`) || [];
    $('upload-status').textContent = [`refused: ${e.message}`, ...problems.slice(0, 5)].join(' · ');
  }
}

function showCapture(c) {
  const s = c.summary;
  const dl = $('capture-summary');
  dl.replaceChildren();
  const row = (k, v) => dl.append(el('dt', {}, k), el('dd', {}, v));
  row('frames', `${s.frames} at ${s.fps} fps, ${s.image_size[0]}×${s.image_size[1]}`);
  row('format', `${s.format}, ${s.scheme} labels, body ${s.body_model}`);
  row('garments named', s.garments.length ? s.garments.join(', ') : 'none');
  row('suggested', s.suggested_garments.map((g) => `${g.garment} (${g.evidence})`).join('; ') || 'none');
  if (s.body_agreement) row('body agreement', `mean IoU ${s.body_agreement.mean_iou.toFixed(3)}`);
  const box = $('garments');
  box.replaceChildren();
  const names = [...new Set([...s.suggested_garments.map((g) => g.garment), ...s.garments])];
  for (const g of names) {
    const id = `g-${g}`;
    box.append(el('label', { for: id }, el('input', { type: 'checkbox', id, value: g, checked: '' }), ` ${g} `));
  }
  $('capture').hidden = false;
}

const drop = $('drop');
drop.addEventListener('dragover', (ev) => { ev.preventDefault(); drop.classList.add('over'); });
drop.addEventListener('dragleave', () => drop.classList.remove('over'));
drop.addEventListener('drop', (ev) => {
  ev.preventDefault();
  drop.classList.remove('over');
  const f = ev.dataTransfer?.files?.[0];
  if (f) upload(f);
});
$('file').addEventListener('change', (ev) => { const f = ev.target.files?.[0]; if (f) upload(f); });

$('job-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  if (!capture) return;
  const garments = [...document.querySelectorAll('#garments input:checked')].map((i) => i.value);
  const body = { capture_id: capture.id, garments, preset: $('preset').value, threads: Number($('threads').value) || 1 };
  if ($('include-body').checked) body.options = { include_body: true };
  $('start').disabled = true;
  try {
    const job = await (await api('/v1/jobs', {
      method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body),
    })).json();
    location.hash = `#/jobs/${encodeURIComponent(job.id)}`;
  } catch (e) {
    showError(e);
  } finally {
    $('start').disabled = false;
  }
});

// ---- job page ----
let page = null; // { id, abort, timer, stages: Map, attempt, progress }

function setProgress(p, attempt) {
  if (attempt > page.attempt) { page.attempt = attempt; page.progress = 0; }
  // Overall progress never decreases within an attempt; a late poll must not pull the bar back.
  page.progress = Math.max(page.progress, p);
  $('job-bar').style.width = pct(page.progress);
  $('job-percent').textContent = pct(page.progress);
  const h = state.progressHistory;
  if (!h.length || h[h.length - 1] !== page.progress) h.push(page.progress);
}

function renderStages() {
  const ol = $('stages');
  ol.replaceChildren();
  for (const [name, s] of page.stages) {
    const li = el('li', { class: s.seconds == null ? 'running' : '' }, name);
    li.append(el('span', { class: 'time' }, s.seconds == null ? 'running' : duration(s.seconds)));
    ol.append(li);
  }
  if (!page.stages.size) ol.append(el('li', { class: 'muted' }, 'not started'));
}

function renderJob(j) {
  state.job = j;
  $('job-id').textContent = j.id;
  const st = $('job-status');
  st.textContent = j.status;
  st.className = `status ${j.status}`;
  setProgress(j.status === 'succeeded' ? 1 : j.progress, j.attempt);
  const meta = [`${j.garments.join(', ')}`, `preset ${j.preset}`, `${j.threads} thread${j.threads > 1 ? 's' : ''}`];
  if (j.queue_position != null) meta.push(`queue position ${j.queue_position}`);
  if (j.eta_seconds != null) meta.push(`about ${duration(j.eta_seconds)} left`);
  if (j.attempt > 1) meta.push(`attempt ${j.attempt} of ${j.max_attempts}`);
  meta.push(`created ${time(j.created_at)}`);
  if (j.finished_at) meta.push(`finished ${time(j.finished_at)}`);
  $('job-meta').textContent = meta.join(' · ');
  for (const s of j.stages) page.stages.set(s.stage, { seconds: s.seconds });
  if (j.stage && !page.stages.has(j.stage) && j.status === 'running') page.stages.set(j.stage, { seconds: null });
  renderStages();
  const finished = ['succeeded', 'failed', 'cancelled'].includes(j.status);
  $('cancel').disabled = finished;
  const err = $('job-error');
  err.hidden = !j.error;
  err.textContent = j.error ? `${j.error.title}: ${j.error.detail}` : '';
  const ul = $('artifacts');
  ul.replaceChildren();
  for (const a of j.artifacts) {
    ul.append(el('li', {}, el('a', { href: a.url, 'data-name': a.name, onclick: download }, a.name),
      el('span', { class: 'muted' }, ` ${(a.bytes / 1e6).toFixed(2)} MB`)));
  }
  if (!j.artifacts.length) ul.append(el('li', { class: 'muted' }, 'none yet'));
  if (j.status === 'succeeded' && !page.shown) {
    page.shown = true;
    showResult(j);
  }
}

// Downloads go through fetch so they carry the API key; the bytes are handed to the browser as a file.
async function download(ev) {
  ev.preventDefault();
  const a = ev.currentTarget;
  try {
    const blob = await (await api(a.getAttribute('href'))).blob();
    const url = URL.createObjectURL(blob);
    const link = el('a', { href: url, download: a.dataset.name.split('/').pop() });
    document.body.append(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (e) {
    showError(e);
  }
}

function addWarning(message) {
  const ul = $('warnings');
  if (ul.querySelector('.muted')) ul.replaceChildren();
  ul.append(el('li', {}, message));
}

function onEvent(ev) {
  let e;
  try { e = JSON.parse(ev.data); } catch { return; }
  const d = e.data || {};
  switch (e.kind) {
    case 'started':
    case 'retry':
      if (e.attempt > page.attempt) page.stages.clear();
      setProgress(0, e.attempt);
      break;
    case 'stage_started':
      page.stages.set(d.stage, { seconds: null });
      setProgress(d.progress ?? 0, e.attempt);
      break;
    case 'stage_finished':
      page.stages.set(d.stage, { seconds: d.seconds });
      setProgress(d.progress ?? 0, e.attempt);
      break;
    case 'progress':
      setProgress(d.progress ?? 0, e.attempt);
      break;
    case 'warning':
      addWarning(d.message);
      break;
    case 'artifact':
    case 'terminal':
      refreshJob();
      break;
    default:
      break;
  }
  renderStages();
}

async function refreshJob() {
  if (!page) return;
  const id = page.id;
  try {
    const j = await (await api(`/v1/jobs/${encodeURIComponent(id)}`)).json();
    if (page?.id === id) renderJob(j);
  } catch (e) {
    showError(e);
  }
}

async function showResult(j) {
  const report = j.artifacts.find((a) => a.name === 'report.json');
  if (report) {
    try {
      plotIou(await (await api(report.url)).json());
    } catch (e) { showError(e); }
  }
  const glb = j.artifacts.find((a) => a.name === 'result.glb');
  if (!glb) return;
  $('viewer-card').hidden = false;
  try {
    const { Viewer } = await import('./viewer.js');
    if (!state.viewer) state.viewer = new Viewer($('viewer'));
    const v = state.viewer;
    const buffer = await (await api(glb.url)).arrayBuffer();
    await v.load(buffer);
    const slider = $('frame');
    slider.max = String(v.frames - 1);
    v.onFrame = (k) => { slider.value = String(k); $('frame-label').textContent = `frame ${k + 1} of ${v.frames}`; };
    v.frame(0);
    const toggles = $('toggles');
    toggles.replaceChildren();
    v.garments.forEach((g, i) => {
      const id = `show-${i}`;
      toggles.append(el('label', { for: id }, el('input', {
        type: 'checkbox', id, checked: '', onchange: (ev) => v.toggle(i, ev.target.checked),
      }), ` ${g.name} `));
    });
    v.play();
    $('play').textContent = 'Pause';
    $('viewer').dataset.ready = 'true';
  } catch (e) {
    showError(e);
  }
}

$('play').addEventListener('click', () => {
  const v = state.viewer;
  if (!v) return;
  if (v.playing) { v.pause(); $('play').textContent = 'Play'; } else { v.play(); $('play').textContent = 'Pause'; }
});
$('frame').addEventListener('input', (ev) => {
  const v = state.viewer;
  if (!v) return;
  v.pause();
  $('play').textContent = 'Play';
  v.frame(Number(ev.target.value));
});

function plotIou(report) {
  const svg = $('iou-plot');
  const ns = 'http://www.w3.org/2000/svg';
  svg.replaceChildren();
  const [W, H, L, B] = [400, 160, 30, 18];
  const frames = Math.max(1, report.frames - 1);
  const x = (f) => L + (W - L - 6) * (f / frames);
  const y = (v) => 6 + (H - B - 6) * (1 - v);
  const line = (x1, y1, x2, y2) => {
    const l = document.createElementNS(ns, 'line');
    Object.entries({ x1, y1, x2, y2, class: 'axis' }).forEach(([k, v]) => l.setAttribute(k, v));
    svg.append(l);
  };
  const text = (tx, ty, s, anchor = 'end') => {
    const t = document.createElementNS(ns, 'text');
    t.setAttribute('x', tx); t.setAttribute('y', ty); t.setAttribute('text-anchor', anchor);
    t.textContent = s;
    svg.append(t);
  };
  line(L, y(0), W - 6, y(0));
  line(L, y(0), L, y(1));
  for (const v of [0, 0.5, 1]) text(L - 4, y(v) + 3, v.toFixed(1));
  text(L, H - 4, '0', 'middle');
  text(W - 6, H - 4, String(report.frames - 1), 'middle');
  const legend = $('iou-legend');
  legend.replaceChildren();
  report.garments.forEach((g, i) => {
    const colour = COLOURS[i % COLOURS.length];
    const p = document.createElementNS(ns, 'polyline');
    p.setAttribute('points', g.mask_iou.map(([f, v]) => `${x(f).toFixed(1)},${y(v).toFixed(1)}`).join(' '));
    p.setAttribute('fill', 'none');
    p.setAttribute('stroke', colour);
    p.setAttribute('stroke-width', '1.5');
    svg.append(p);
    // A dot per evaluated frame: short or strided reports may have a single point, which no line shows.
    for (const [f, v] of g.mask_iou) {
      const c = document.createElementNS(ns, 'circle');
      Object.entries({ cx: x(f).toFixed(1), cy: y(v).toFixed(1), r: '2.5', fill: colour }).forEach(([k, val]) => c.setAttribute(k, val));
      svg.append(c);
    }
    legend.append(el('span', {}, el('span', { class: 'swatch', style: `background:${colour}` }),
      `${g.name}: mean ${g.mask_iou_mean.toFixed(3)}`));
  });
}

$('cancel').addEventListener('click', async () => {
  try {
    renderJob(await (await api(`/v1/jobs/${encodeURIComponent(page.id)}/cancel`, { method: 'POST' })).json());
  } catch (e) { showError(e); }
});
$('delete').addEventListener('click', async () => {
  if (!confirm(`Delete job ${page.id} and its artifacts?`)) return;
  try {
    await api(`/v1/jobs/${encodeURIComponent(page.id)}`, { method: 'DELETE' });
    location.hash = '#/';
  } catch (e) { showError(e); }
});

function openJob(id) {
  closeJob();
  state.progressHistory = [];
  const abort = new AbortController();
  page = { id, abort, timer: null, stages: new Map(), attempt: 0, progress: 0, shown: false };
  $('viewer-card').hidden = true;
  $('warnings').replaceChildren(el('li', { class: 'muted' }, 'none'));
  $('iou-plot').replaceChildren();
  $('iou-legend').replaceChildren();
  delete $('viewer').dataset.ready;
  refreshJob();
  // Queue position and ETA are in the job, not in its events: poll it while it is not finished.
  page.timer = setInterval(() => {
    if (state.job && ['succeeded', 'failed', 'cancelled'].includes(state.job.status)) return;
    refreshJob();
  }, POLL_MS);
  followEvents(`/v1/jobs/${encodeURIComponent(id)}/events`, {
    headers: authHeaders,
    onEvent,
    onError: (resp) => banner(`the event stream answered ${resp.status}`),
    signal: abort.signal,
  });
}

function closeJob() {
  if (!page) return;
  page.abort.abort();
  clearInterval(page.timer);
  state.viewer?.pause();
  page = null;
}

// ---- routing ----
function route() {
  const m = location.hash.match(/^#\/jobs\/(.+)$/);
  clearInterval(listTimer);
  if (m) {
    $('home').hidden = true;
    $('job').hidden = false;
    openJob(decodeURIComponent(m[1]));
  } else {
    closeJob();
    $('job').hidden = true;
    $('home').hidden = false;
    loadJobs();
    listTimer = setInterval(() => loadJobs(), POLL_MS);
  }
}

window.addEventListener('hashchange', route);
route();
