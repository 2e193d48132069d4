// The ibpt farm's status page: everything it shows comes from the event
// stream (GET /api/v1/events); the API is called for images and actions.
// No framework, no build step: plain DOM.
'use strict';

// Lifecycle actions, shown on a job when its JSON lists them in `actions`.
// Adding one the API has learnt is one entry here.
const ACTIONS = {
  pause: { label: 'Pause' },
  resume: { label: 'Resume' },
  // A job with a time limit and no sample target continues to a new time
  // limit (the daemon refuses `add` there); others by more samples.
  continue: {
    label: 'Continue',
    ask: (j) => timeOnly(j) ? 'New time limit in seconds of rendering in all (' + duration(j.elapsed_seconds) + ' so far):'
      : 'More samples per pixel:',
    param: (j) => timeOnly(j) ? 'time' : 'add',
  },
  priority: { label: 'Priority', ask: 'New priority:', param: 'priority' },
  cancel: { label: 'Cancel', danger: true },
  delete: { label: 'Delete', danger: true, method: 'DELETE', suffix: '' },
};
const PREVIEW_MIN_MS = 1500; // a running job's preview is fetched at most this often
const POLL_MS = 2000;        // against a daemon without an event stream

const $ = (s) => document.querySelector(s);
const state = {
  token: sessionStorage.getItem('ibpt_token') || '',
  jobs: new Map(), workers: new Map(),
  groups: new Map(), // animations, as GET /api/v1/jobs/GROUP shows them (`group` events)
  selected: null, es: null, poll: null, armed: null,
  preview: { job: null, key: '', at: 0, busy: false, url: null, timer: null },
};

function el(tag, attrs, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === 'class') e.className = v; else if (k === 'text') e.textContent = v;
    else if (k === 'style') e.style.cssText = v; // CSSOM: allowed by the page's CSP
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v); else e.setAttribute(k, v);
  }
  for (const k of kids) if (k != null) e.append(k);
  return e;
}

function human(x) {
  if (!(x > 0)) return '0';
  const u = ['', 'k', 'M', 'G', 'T'];
  let i = 0;
  while (x >= 1000 && i < u.length - 1) { x /= 1000; i++; }
  return (x >= 100 || i === 0 ? x.toFixed(0) : x.toFixed(1)) + u[i];
}

function duration(s) {
  if (s == null || !(s >= 0)) return '–';
  s = Math.round(s);
  if (s < 60) return s + 's';
  if (s < 3600) return Math.floor(s / 60) + 'm' + String(s % 60).padStart(2, '0') + 's';
  return Math.floor(s / 3600) + 'h' + String(Math.floor(s / 60) % 60).padStart(2, '0') + 'm';
}

function final(st) { return st === 'done' || st === 'cancelled' || st === 'failed'; }

async function api(method, path) {
  const r = await fetch(path, { method, headers: { Authorization: 'Bearer ' + state.token } });
  if (r.status === 401) { showLogin('That token is not valid for this daemon.'); throw new Error('401'); }
  return r;
}

function message(text) { $('#message').textContent = text || ''; }

// ---- token ----

function showLogin(err) {
  stopStream();
  state.token = '';
  sessionStorage.removeItem('ibpt_token');
  $('#app').hidden = true;
  $('#logout').hidden = true;
  $('#login').hidden = false;
  $('#login-error').textContent = err || '';
  $('#token').focus();
}

async function login(token) {
  state.token = token.trim();
  if (!state.token) return showLogin('Enter a token.');
  let r;
  try { r = await fetch('/api/v1/workers', { headers: { Authorization: 'Bearer ' + state.token } }); }
  catch (e) { return showLogin('The daemon does not answer.'); }
  if (r.status === 401 || r.status === 403) return showLogin('That token is not valid for this daemon.');
  sessionStorage.setItem('ibpt_token', state.token);
  $('#login').hidden = true;
  $('#app').hidden = false;
  $('#logout').hidden = false;
  startStream();
}

// ---- the stream ----

function setConn(on, text) {
  const c = $('#conn');
  c.className = 'conn ' + (on ? 'on' : 'off');
  c.textContent = text;
}

function stopStream() {
  if (state.es) { state.es.close(); state.es = null; }
  if (state.poll) { clearInterval(state.poll); state.poll = null; }
}

function startStream() {
  stopStream();
  const es = new EventSource('/api/v1/events?token=' + encodeURIComponent(state.token));
  state.es = es;
  const on = (type, fn) => es.addEventListener(type, (e) => { try { fn(JSON.parse(e.data)); } catch (x) { console.error(x); } });
  on('job', upsertJob);
  on('progress', upsertJob);
  on('job_removed', (d) => { state.jobs.delete(d.id); renderJobs(); });
  on('group', (g) => { state.groups.set(g.id, g); renderJobs(); });
  on('group_removed', (d) => { state.groups.delete(d.id); renderJobs(); });
  on('worker', (w) => { state.workers.set(w.id, w); renderWorkers(); });
  on('worker_left', (d) => { state.workers.delete(d.id); renderWorkers(); });
  on('ready', () => { setConn(true, 'live'); renderJobs(); renderWorkers(); });
  es.onopen = () => { state.jobs.clear(); state.workers.clear(); state.groups.clear(); };
  es.onerror = async () => {
    setConn(false, 'reconnecting');
    if (es.readyState !== EventSource.CLOSED) return; // the browser retries by itself
    // Refused outright: a bad token, or a daemon without an event stream.
    let r;
    try { r = await api('GET', '/api/v1/events'); } catch (x) { setTimeout(startStream, POLL_MS); return; }
    if (r.status === 404) startPolling();
    else setTimeout(startStream, POLL_MS);
  };
}

// An older daemon: poll the API instead.
function startPolling() {
  stopStream();
  setConn(true, 'polling');
  const tick = async () => {
    try {
      const [j, w] = await Promise.all([api('GET', '/api/v1/jobs'), api('GET', '/api/v1/workers')]);
      const jobs = (await j.json()).jobs || [], workers = (await w.json()).workers || [];
      state.jobs = new Map(jobs.map((x) => [x.id, x]));
      state.workers = new Map(workers.map((x) => [x.id, x]));
      renderJobs(); renderWorkers();
    } catch (x) { setConn(false, 'offline'); }
  };
  tick();
  state.poll = setInterval(tick, POLL_MS);
}

function upsertJob(j) {
  state.jobs.set(j.id, j);
  if (state.selected == null && !final(j.state)) state.selected = j.id;
  renderJobs();
}

// ---- jobs ----

// A pass's progress: samples per pixel against its target, or, for a job
// with a time limit only, the time used.
function bar(kind, j) {
  if (!uses(j, kind)) return el('span', { class: 'muted', text: '–' });
  const done = j['spp_' + kind], target = j['spp_target_' + kind];
  let f = 0;
  if (target > 0) f = done / target;
  else if (j.time_limit > 0) f = final(j.state) ? 1 : j.elapsed_seconds / j.time_limit;
  return el('div', { class: 'bar ' + kind, title: kind.toUpperCase() + ' samples per pixel' },
    el('span', { style: 'width:' + (100 * Math.min(1, f)).toFixed(1) + '%' }),
    el('em', { text: target > 0 ? done + '/' + target : done + ' spp' }));
}

// A job that ends by its time limit alone (no sample target).
function timeOnly(j) { return !(j.spp_target > 0) && j.time_limit > 0; }

function uses(j, t) { return t === 'pt' ? j.technique !== 'lt' : j.technique !== 'pt'; }

// The daemon's one definition of progress (both passes weighted by cost;
// 100% only when every pass is finished), rounded down as everywhere.
function percent(j) {
  if (typeof j.progress !== 'number') return '–';
  if (j.progress >= 1) return '100%';
  return Math.min(99, Math.floor(100 * Math.max(0, j.progress) + 1e-9)) + '%';
}

// The measured ETA, or what the job waits for, or a dash (no rate yet).
function etaText(j) {
  if (j.recompiling) return 'recompiling its scene';
  if (j.waiting_for) return 'waiting for ' + j.waiting_for;
  const e = j.eta_s != null ? j.eta_s : (j.eta_seconds >= 0 ? j.eta_seconds : null);
  return e != null && !final(j.state) ? duration(e) : '–';
}

// An animation's row: its pass bars only for the passes it renders.
function groupBar(kind, g) {
  if (!(g['spp_target_' + kind] > 0) && !(g['spp_' + kind] > 0)) return el('span', { class: 'muted', text: '–' });
  return bar(kind, g);
}

function isGroup(j) { return j.kind === 'animation'; }

function actionButtons(j) {
  const td = el('td', { class: 'actions' });
  for (const name of j.actions || []) {
    const a = ACTIONS[name];
    if (!a) continue;
    const armed = state.armed && state.armed.job === j.id && state.armed.action === name && Date.now() < state.armed.until;
    td.append(el('button', {
      type: 'button', 'data-action': name,
      class: (a.danger ? 'danger' : '') + (armed ? ' armed' : ''),
      text: armed ? 'Sure? ' + a.label : a.label,
      onclick: (e) => { e.stopPropagation(); runAction(j, name); },
    }));
  }
  return td;
}

async function runAction(j, name) {
  const a = ACTIONS[name];
  // Destructive actions take a second click within three seconds.
  if (a.danger && !(state.armed && state.armed.job === j.id && state.armed.action === name && Date.now() < state.armed.until)) {
    state.armed = { job: j.id, action: name, until: Date.now() + 3000 };
    renderJobs();
    setTimeout(renderJobs, 3100);
    return;
  }
  state.armed = null;
  let query = '';
  if (a.ask) {
    const v = window.prompt(typeof a.ask === 'function' ? a.ask(j) : a.ask);
    if (v == null || v === '') return;
    query = '?' + (typeof a.param === 'function' ? a.param(j) : a.param) + '=' + encodeURIComponent(v);
  }
  const path = '/api/v1/jobs/' + encodeURIComponent(j.id) + (a.suffix != null ? a.suffix : '/' + name) + query;
  try {
    const r = await api(a.method || 'POST', path);
    const body = await r.json().catch(() => ({}));
    if (!r.ok) message(a.label + (isGroup(j) ? ' animation ' : ' job ') + j.id + ': ' + (body.error || 'HTTP ' + r.status));
    else if (body && isGroup(body)) { message(''); state.groups.set(body.id, body); renderJobs(); }
    else { message(''); if (body && body.id) upsertJob(body); }
  } catch (x) { message(a.label + ': ' + x.message); }
}

function jobRow(j, frame) {
  return el('tr', {
    'data-job': j.id, class: (j.id === state.selected ? 'selected' : '') + (frame ? ' frame' : ''),
    onclick: () => { state.selected = j.id; renderJobs(); },
  },
  el('td', { text: j.id }),
  el('td', { class: 'name', text: frame ? 'frame ' + j.frame : j.name + (j.group ? ' · frame ' + j.frame : ''), title: j.group ? j.name + ': frame ' + j.frame + ' of animation ' + j.group : j.name }),
  el('td', { class: 'state ' + j.state, text: j.state }),
  el('td', {}, bar('pt', j)),
  el('td', {}, bar('lt', j)),
  el('td', { class: 'num progress', text: percent(j) }),
  el('td', { class: 'num', text: j.state === 'running' ? human(j.samples_per_second) : '–' }),
  el('td', { class: 'num eta', text: etaText(j) }),
  actionButtons(j));
}

// An animation as a whole: its progress, ETA and the group actions (the
// daemon's own figures, from its `group` events), its frames below it.
function groupRow(g, frames) {
  const sps = frames.reduce((s, f) => s + (f.state === 'running' ? f.samples_per_second || 0 : 0), 0);
  return el('tr', {
    'data-group': g.id, class: 'group' + (g.id === state.selected ? ' selected' : ''),
    onclick: () => { state.selected = g.id; renderJobs(); },
  },
  el('td', { text: g.id }),
  el('td', { class: 'name', text: g.name + ' · frames ' + g.frame_first + '–' + g.frame_last + ' (' + g.frames_done + '/' + g.frames_total + ' done)', title: 'animation ' + g.id + ': ' + g.frames_total + ' frames' }),
  el('td', { class: 'state ' + g.state, text: g.state }),
  el('td', {}, groupBar('pt', g)),
  el('td', {}, groupBar('lt', g)),
  el('td', { class: 'num progress', text: percent(g) }),
  el('td', { class: 'num', text: sps > 0 ? human(sps) : '–' }),
  el('td', { class: 'num eta', text: etaText(g) }),
  actionButtons(g));
}

function renderJobs() {
  const tb = $('#jobs tbody');
  // Stills, and each animation the stream described with its frames
  // (a frame whose animation is not described yet stands alone).
  const units = new Map();
  for (const j of state.jobs.values()) {
    const g = j.group && state.groups.get(j.group);
    if (!g) { units.set('j' + j.id, { id: Number(j.id), job: j }); continue; }
    if (!units.has('g' + g.id)) units.set('g' + g.id, { id: Number(g.id), group: g, frames: [] });
    units.get('g' + g.id).frames.push(j);
  }
  const rows = [];
  for (const u of [...units.values()].sort((a, b) => b.id - a.id)) {
    if (u.job) { rows.push(jobRow(u.job, false)); continue; }
    u.frames.sort((a, b) => a.frame - b.frame);
    rows.push(groupRow(u.group, u.frames), ...u.frames.map((f) => jobRow(f, true)));
  }
  tb.replaceChildren(...rows);
  const n = state.jobs.size;
  $('#no-jobs').hidden = n > 0;
  $('#job-count').textContent = n ? '(' + n + ')' : '';
  renderDetail();
}

function renderDetail() {
  const j = state.selected != null ? state.jobs.get(state.selected) || state.groups.get(state.selected) : null;
  $('#detail').hidden = !j;
  if (!j) return;
  $('#detail-id').textContent = j.id;
  $('#detail-name').textContent = j.name;
  const f = isGroup(j) ? [
    ['state', j.state],
    ['frames', j.frame_first + '–' + j.frame_last + ', ' + j.frames_done + ' of ' + j.frames_total + ' ended'],
    ['PT spp', j.spp_pt + ' / ' + (j.spp_target_pt || '–')],
    ['LT spp', j.spp_lt + ' / ' + (j.spp_target_lt || '–')],
    ['progress', percent(j)],
    ['ETA', etaText(j)],
  ] : [
    ['state', j.state + (j.error ? ': ' + j.error : '')],
    ...(j.group ? [['frame', j.frame + ' of animation ' + j.group]] : []),
    ['technique', j.technique + (j.technique === 'ibpt' ? ' (ratio ' + j.ratio.join(':') + ')' : '')],
    ['image', j.width + ' × ' + j.height],
    ['PT spp', uses(j, 'pt') ? j.spp_pt + ' / ' + (j.spp_target_pt || '∞') : '–'],
    ['LT spp', uses(j, 'lt') ? j.spp_lt + ' / ' + (j.spp_target_lt || '∞') : '–'],
    ['samples/s', human(j.samples_per_second)],
    ['elapsed', duration(j.elapsed_seconds)],
    ['progress', percent(j)],
    ['ETA', etaText(j)],
    ...(j.warnings || []).map((w) => ['warning', w]),
    ['time limit', j.time_limit > 0 ? duration(j.time_limit) : 'none'],
    ['priority', j.priority],
    ['rays', human(j.rays)],
    ['devices', (j.devices || []).map((d) => d.worker + '#' + d.device + ' ' + d.role.toUpperCase()).join(', ') || '–'],
    ...(j.require && j.require.length ? [['requires', j.require.join(', ')]] : []),
    ...(j.waiting ? [['waiting', j.waiting]] : []),
    ['created', j.created],
  ];
  $('#detail-fields').replaceChildren(...f.flatMap(([k, v]) => [el('dt', { text: k }), el('dd', { text: String(v) })]));
  $('#preview').closest('figure').hidden = isGroup(j); // an animation's images are its frames'
  const frames = Array.isArray(j.frames) ? j.frames : null;
  $('#frames').hidden = !frames;
  if (frames) {
    $('#frame-list').replaceChildren(...frames.map((fr, i) => el('li', {
      text: (fr.frame != null ? fr.frame : i) + (fr.state ? ' ' + fr.state : ''),
    })));
  }
  if (!isGroup(j)) refreshPreview(j);
}

// ---- preview ----

async function refreshPreview(j) {
  const p = state.preview;
  const key = j.id + ':' + j.spp_pt + ':' + j.spp_lt;
  if (p.job !== j.id) {
    p.job = j.id; p.key = ''; p.at = 0;
    $('#preview').removeAttribute('src');
    $('#preview-caption').textContent = 'no image yet';
  }
  if (key === p.key || j.spp_pt + j.spp_lt === 0 || p.busy) return;
  const wait = p.at + PREVIEW_MIN_MS - Date.now();
  if (wait > 0) {
    if (!p.timer) p.timer = setTimeout(() => { p.timer = null; const c = state.jobs.get(p.job); if (c) refreshPreview(c); }, wait);
    return;
  }
  p.busy = true; p.at = Date.now();
  try {
    const r = await api('GET', '/api/v1/jobs/' + encodeURIComponent(j.id) + '/image.png');
    if (r.ok && p.job === j.id) {
      const url = URL.createObjectURL(await r.blob());
      const img = $('#preview');
      img.onload = () => { if (p.url && p.url !== url) URL.revokeObjectURL(p.url); p.url = url; };
      img.src = url;
      p.key = key;
      $('#preview-caption').textContent = 'pt ' + j.spp_pt + ' · lt ' + j.spp_lt + ' spp (PNG, refreshed as samples arrive)';
    }
  } catch (x) { /* shown by api() */ }
  p.busy = false;
  const c = state.jobs.get(p.job);
  if (c && c.id + ':' + c.spp_pt + ':' + c.spp_lt !== p.key) refreshPreview(c);
}

// ---- workers ----

function renderWorkers() {
  const rows = [];
  const ws = [...state.workers.values()].sort((a, b) => Number(a.id) - Number(b.id));
  for (const w of ws) {
    const devs = w.devices && w.devices.length ? w.devices : [null];
    devs.forEach((d, i) => rows.push(el('tr', { 'data-worker': w.id },
      el('td', { text: i ? '' : w.name + (w.state && w.state !== 'active' ? ' [' + w.state + ']' : ''),
                 title: w.tags && w.tags.length ? 'tags: ' + w.tags.join(', ') : '' }),
      el('td', { class: 'muted', text: i ? '' : w.address }),
      el('td', { class: 'name', text: d ? d.index + ' ' + d.name : '–', title: d ? d.name + ' (' + d.vendor + ')' : '' }),
      el('td', { text: d ? d.type : '' }),
      el('td', { class: 'state ' + (d ? d.state : ''), text: d ? d.state : '' }),
      el('td', { text: d && d.job ? d.job : '–' }),
      el('td', { text: d && d.role ? d.role.toUpperCase() : '–' }),
      el('td', { class: 'num', text: d ? human(d.samples_per_second) : '' }))));
  }
  $('#workers tbody').replaceChildren(...rows);
  $('#no-workers').hidden = ws.length > 0;
  $('#worker-count').textContent = ws.length ? '(' + ws.length + ')' : '';
}

// ---- start ----

document.addEventListener('DOMContentLoaded', () => {
  $('#login-form').addEventListener('submit', (e) => { e.preventDefault(); login($('#token').value); });
  $('#logout').addEventListener('click', () => showLogin(''));
  if (state.token) login(state.token); else showLogin('');
});
