// The operator's page: a 3D view of the plant, time series, camera thumbnails, events and commands,
// live from a running service (WebSocket /ws) or a recording (/api/history, or the data inlined in a
// self-contained report). Everything shown from the data goes in with textContent or as canvas
// drawing, never as HTML: an event text with markup in it is shown as text.
import * as THREE from './vendor/three.module.min.js';

const FIELDS = ['t', 'cycle', 'state', 'target', 'measured', 'truth', 'position_error_m', 'axis_error_rad',
  'sigma_m', 'tensions_n', 'wind_m_s'];
const STATES = ['IDLE', 'TRACKING', 'HOLD', 'STOW', 'ESTOP'];
const MAX_ROWS = 20000;
const UNC_SCALE = 200;  // the uncertainty ellipsoid is mm-sized in a 30 m plant: drawn this many times larger
const COLORS = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#17becf',
  '#bcbd22', '#7f7f7f', '#393b79', '#637939'];

const $ = (id) => document.getElementById(id);
function el(tag, text, cls) {
  const e = document.createElement(tag);
  if (text !== undefined && text !== null) e.textContent = String(text);
  if (cls) e.className = cls;
  return e;
}

const ct = window.ct = {
  mode: document.body.dataset.mode, scene: null, rows: null, sel: -1, follow: true, session: null,
  messages: 0, cycles: 0, views: 0, objects: {}, plots: [], last: null, events: [], extra: {}, ready: false,
};

// --- time in the site's zone -------------------------------------------------------------------
let fmtClock = (t) => new Date(t * 1000).toISOString();
let fmtTime = fmtClock;
function formatters(tz) {
  const time = new Intl.DateTimeFormat('en-GB', {timeZone: tz, hour: '2-digit', minute: '2-digit', second: '2-digit', hour12: false});
  const date = new Intl.DateTimeFormat('en-CA', {timeZone: tz, year: 'numeric', month: '2-digit', day: '2-digit'});
  fmtTime = (t) => time.format(new Date(t * 1000));
  fmtClock = (t) => `${date.format(new Date(t * 1000))} ${time.format(new Date(t * 1000))}`;
}
const fmt = (v, scale, digits, unit) => (v === null || v === undefined || !isFinite(v)) ? '-' : `${(v * scale).toFixed(digits)} ${unit}`;

// --- the rows ---------------------------------------------------------------------------------------
function setRows(h) {
  ct.rows = {};
  for (const k of FIELDS) ct.rows[k] = (h && h[k]) ? h[k].slice() : [];
  ct.extra = {};
  if (h && h.open_position_error_m) ct.extra.open = h.open_position_error_m;
  ct.shapes = (h && h.shapes) || {index: [], cables: []};
  ct.errorOf = (h && h.error_of) || 'measured';
  ct.sigmaOf = (h && h.sigma_of) || '';
}
function appendRow(r) {
  const rows = ct.rows;
  for (const k of FIELDS) rows[k].push(r[k] === undefined ? null : r[k]);
  if (rows.t.length > MAX_ROWS) for (const k of FIELDS) rows[k].splice(0, rows.t.length - MAX_ROWS);
}
const nRows = () => (ct.rows ? ct.rows.t.length : 0);

// --- 3D view -----------------------------------------------------------------------------------------
const view = {renderer: null, scene: null, camera: null, dirty: true, az: -0.9, el: 0.45, r: 62, center: new THREE.Vector3(0, 0, 7)};

function tube(mat, radius, length) {
  const g = new THREE.CylinderGeometry(radius, radius, length, 24, 1, false);
  g.rotateX(Math.PI / 2);  // three's cylinders run along y; the receiver's axis is its z
  return new THREE.Mesh(g, mat);
}

function lineOf(points, color) {
  const g = new THREE.BufferGeometry().setFromPoints(points.map((p) => new THREE.Vector3(...p)));
  return new THREE.Line(g, new THREE.LineBasicMaterial({color}));
}

function build3D(scene) {
  const box = $('view3d');
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
  } catch (err) {
    box.textContent = `3D view unavailable (WebGL): ${err.message}`;
    return;
  }
  renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
  renderer.setClearColor(0xf7f9fb);
  box.appendChild(renderer.domElement);
  const s = new THREE.Scene();
  const cam = new THREE.PerspectiveCamera(40, 1, 0.1, 1000);
  cam.up.set(0, 0, 1);
  s.add(new THREE.AmbientLight(0xffffff, 0.75));
  const sun = new THREE.DirectionalLight(0xffffff, 1.4);
  sun.position.set(20, -30, 50);
  s.add(sun);
  view.renderer = renderer; view.scene = s; view.camera = cam;

  // the mirror field: a disc with its zones' rims
  const R = scene.mirror.outer_radius_m;
  const disc = new THREE.Mesh(new THREE.CircleGeometry(R, 96), new THREE.MeshLambertMaterial({color: 0xc9d6e3, side: THREE.DoubleSide}));
  disc.position.z = -0.02;
  s.add(disc);
  for (const z of scene.mirror.zones) {
    const pts = [];
    for (let i = 0; i <= 128; i++) { const a = 2 * Math.PI * i / 128; pts.push([z.outer_radius_m * Math.cos(a), z.outer_radius_m * Math.sin(a), 0]); }
    s.add(lineOf(pts, 0x6b7f99));
  }
  const grid = new THREE.GridHelper(2 * R + 10, Math.round((2 * R + 10) / 5), 0xd5dbe2, 0xe6eaef);
  grid.rotateX(Math.PI / 2); grid.position.z = -0.05;
  s.add(grid);
  // towers and pulley exits
  const steel = new THREE.MeshLambertMaterial({color: 0x707781});
  for (const t of scene.towers) {
    const m = tube(steel, 0.25, t.height_m);
    m.position.set(t.base_m[0], t.base_m[1], t.base_m[2] + t.height_m / 2);
    s.add(m);
  }
  const dot = new THREE.SphereGeometry(0.22, 12, 8);
  for (const e of scene.exits_m) { const m = new THREE.Mesh(dot, steel); m.position.set(...e); s.add(m); }
  // cameras and their fields of view
  const camMat = new THREE.LineBasicMaterial({color: 0x7e57c2});
  for (const c of scene.cameras) {
    const o = c.centre_m, f = c.fov_m, seg = [];
    for (let i = 0; i < 4; i++) { seg.push(o, f[i], f[i], f[(i + 1) % 4]); }
    const g = new THREE.BufferGeometry().setFromPoints(seg.map((p) => new THREE.Vector3(...p)));
    s.add(new THREE.LineSegments(g, camMat));
    const b = new THREE.Mesh(new THREE.BoxGeometry(0.5, 0.5, 0.5), new THREE.MeshLambertMaterial({color: 0x7e57c2}));
    b.position.set(...o);
    s.add(b);
  }
  // the cables
  ct.objects.cables = scene.cables.map(() => {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * 16), 3));
    const l = new THREE.Line(g, new THREE.LineBasicMaterial({color: 0x333333}));
    l.visible = false;
    s.add(l);
    return l;
  });
  // the receiver: target (ghost), measured (solid), its uncertainty, the twin's truth (thin)
  const L = scene.receiver.length_m, D = scene.receiver.diameter_m;
  const target = tube(new THREE.MeshBasicMaterial({color: 0x2e9d4f, wireframe: true, transparent: true, opacity: 0.6}), D / 2 + 0.05, L);
  const measured = tube(new THREE.MeshLambertMaterial({color: 0xe8710a}), D / 2, L);
  const truth = tube(new THREE.MeshBasicMaterial({color: 0x1a5fb4, wireframe: true, transparent: true, opacity: 0.35}), D / 2 + 0.1, L);
  const unc = new THREE.Mesh(new THREE.SphereGeometry(1, 24, 16), new THREE.MeshLambertMaterial({color: 0xf4b400, transparent: true, opacity: 0.45}));
  for (const m of [target, measured, truth, unc]) { m.visible = false; s.add(m); }
  Object.assign(ct.objects, {target, measured, truth, uncertainty: unc});
  $('unc-scale').textContent = String(UNC_SCALE);

  // turn with the mouse, zoom with the wheel (a small orbit control: no add-on needed)
  let drag = null;
  box.addEventListener('pointerdown', (e) => { drag = {x: e.clientX, y: e.clientY}; box.setPointerCapture(e.pointerId); });
  box.addEventListener('pointerup', () => { drag = null; });
  box.addEventListener('pointermove', (e) => {
    if (!drag) return;
    view.az -= (e.clientX - drag.x) * 0.008;
    view.el = Math.max(-0.1, Math.min(1.5, view.el + (e.clientY - drag.y) * 0.008));
    drag = {x: e.clientX, y: e.clientY};
    requestRender();
  });
  box.addEventListener('wheel', (e) => { e.preventDefault(); view.r = Math.max(5, Math.min(300, view.r * Math.exp(e.deltaY * 0.001))); requestRender(); }, {passive: false});
  box.addEventListener('dblclick', () => {  // the receiver up close (its millimetres are invisible at 30 m), and back
    const m = ct.objects.measured.visible ? ct.objects.measured : ct.objects.target;
    if (view.r > 20 && m.visible) { view.center.copy(m.position); view.r = 9; } else { view.center.set(0, 0, 7); view.r = 62; }
    requestRender();
  });
  new ResizeObserver(() => requestRender()).observe(box);
  requestRender();
}

function setPose(obj, p) {
  if (!obj) return;
  if (!p) { obj.visible = false; return; }
  obj.position.set(p[0], p[1], p[2]);
  obj.quaternion.set(p[3], p[4], p[5], p[6]);
  obj.visible = true;
}

function setCables(shapes) {
  const cables = ct.objects.cables;
  if (!cables) return;
  cables.forEach((l, i) => {
    const s = shapes && shapes[i];
    if (!s) { l.visible = false; return; }
    const a = new Float32Array(s.length * 3);
    s.forEach((p, k) => { a[3 * k] = p[0]; a[3 * k + 1] = p[1]; a[3 * k + 2] = p[2]; });
    l.geometry.setAttribute('position', new THREE.BufferAttribute(a, 3));
    l.geometry.computeBoundingSphere();
    l.visible = true;
  });
}

function setUncertainty(u, measured, sigma) {
  const m = ct.objects.uncertainty;
  if (!m) return;
  if (!measured || (!u && !(sigma > 0))) { m.visible = false; return; }
  m.position.set(measured[0], measured[1], measured[2]);
  if (u) { m.scale.set(u[0] * UNC_SCALE, u[1] * UNC_SCALE, u[2] * UNC_SCALE); m.quaternion.set(u[3], u[4], u[5], u[6]); }
  else { m.scale.setScalar(sigma * UNC_SCALE); m.quaternion.identity(); }
  m.visible = true;
}

function requestRender() {
  if (view.dirty === 'queued') return;
  view.dirty = 'queued';
  requestAnimationFrame(render3D);
}
function render3D() {
  view.dirty = false;
  const r = view.renderer;
  if (!r) return;
  const box = $('view3d');
  const w = box.clientWidth, h = box.clientHeight;
  if (w === 0 || h === 0) return;
  const c = r.domElement;
  if (c.width !== Math.floor(w * r.getPixelRatio()) || c.height !== Math.floor(h * r.getPixelRatio())) {
    r.setSize(w, h, true);
    view.camera.aspect = w / h;
    view.camera.updateProjectionMatrix();
  }
  const cam = view.camera, ce = view.center;
  cam.position.set(ce.x + view.r * Math.cos(view.el) * Math.cos(view.az), ce.y + view.r * Math.cos(view.el) * Math.sin(view.az), ce.z + view.r * Math.sin(view.el));
  cam.lookAt(ce);
  r.render(view.scene, cam);
  ct.renders = (ct.renders || 0) + 1;
}

// --- plots ----------------------------------------------------------------------------------------
function plotDefs(scene) {
  const lim = scene.limits;
  const mm = (v) => (v === null || v === undefined) ? null : v * 1e3;
  const rows = () => ct.rows;
  const defs = [
    {key: 'position', tol: () => lim.position_tolerance_m * 1e3, title: () => `Position error: ${ct.errorOf} receiver - target [mm]`, unit: 'mm', series: () => {
      const s = [{label: 'position error', stroke: COLORS[0], data: rows().position_error_m.map(mm)},
        {label: `tolerance ${(lim.position_tolerance_m * 1e3).toFixed(0)} mm`, stroke: '#222', dash: [6, 4], data: rows().t.map(() => lim.position_tolerance_m * 1e3)}];
      if (ct.extra.open) s.push({label: 'open loop (same seed)', stroke: COLORS[3], show: false, data: ct.extra.open.map(mm)});
      return s;
    }},
    {key: 'axis', tol: () => lim.axis_tolerance_rad * 1e3, title: () => 'Axis error [mrad]', unit: 'mrad', series: () => [
      {label: 'axis error', stroke: COLORS[4], data: rows().axis_error_rad.map(mm)},
      {label: `tolerance ${(lim.axis_tolerance_rad * 1e3).toFixed(1)} mrad (the ends move by the position tolerance)`, stroke: '#222', dash: [6, 4], data: rows().t.map(() => lim.axis_tolerance_rad * 1e3)}]},
    {key: 'sigma', tol: () => lim.measurement_tolerance_m * 1e3, title: () => `Measurement uncertainty, ${ct.sigmaOf} [mm]`, unit: 'mm', series: () => [
      {label: 'uncertainty (1 sigma)', stroke: COLORS[2], data: rows().sigma_m.map(mm)},
      {label: `tolerance ${(lim.measurement_tolerance_m * 1e3).toFixed(0)} mm`, stroke: '#222', dash: [6, 4], data: rows().t.map(() => lim.measurement_tolerance_m * 1e3)}]},
    {key: 'tensions', title: () => 'Cable tensions [kN]', unit: 'kN', series: () => {
      const s = scene.cables.map((name, i) => ({label: name, stroke: COLORS[i % COLORS.length], width: 1,
        data: rows().tensions_n.map((a) => (a && a[i] !== null && a[i] !== undefined) ? a[i] / 1e3 : null)}));
      s.push({label: 'min bound', stroke: '#222', dash: [6, 4], data: rows().t.map(() => lim.tension_min_n / 1e3)});
      s.push({label: 'max bound', stroke: '#222', dash: [6, 4], data: rows().t.map(() => lim.tension_max_n / 1e3)});
      return s;
    }},
    {key: 'wind', title: () => `Wind speed [m/s]${ct.rows.wind_m_s.some((v) => v !== null) ? '' : ' (not recorded)'}`, unit: 'm/s', series: () => [
      {label: 'wind', stroke: COLORS[7], data: rows().wind_m_s.slice()},
      {label: `design wind ${lim.design_wind_m_s} m/s (stow)`, stroke: '#222', dash: [6, 4], data: rows().t.map(() => lim.design_wind_m_s)}]},
    {key: 'state', title: () => 'State', unit: '', state: true, series: () => [
      {label: 'state', stroke: COLORS[9], data: rows().state.map((s) => { const i = STATES.indexOf(s); return i < 0 ? null : i; })}]},
  ];
  return defs;
}

function buildPlots(scene) {
  const box = $('plots');
  const tz = scene.timezone;
  for (const d of plotDefs(scene)) {
    const wrap = el('div');
    const title = el('div', d.title(), 'plot-title');
    const holder = el('div');
    wrap.append(title, holder);
    box.appendChild(wrap);
    const series = d.series();
    const opts = {
      width: Math.max(300, holder.clientWidth || 560), height: d.state ? 150 : 190,
      tzDate: (ts) => uPlot.tzDate(new Date(ts * 1e3), tz),
      cursor: {sync: {key: 'ct'}, drag: {x: true, y: false}},
      scales: {x: {time: true}, y: d.state ? {range: [-0.5, 4.5]} : (d.tol ? {range: (u, lo, hi) => errorRange(u, d.tol(), hi)} : {})},
      legend: {live: true},
      series: [{label: 'time (site)', value: (u, v) => (v === null ? '-' : fmtClock(v))}].concat(series.map((s) => ({
        label: s.label, stroke: s.stroke, width: s.width || 1.5, dash: s.dash, show: s.show !== false, spanGaps: false,
        points: {show: false}, paths: d.state ? uPlot.paths.stepped({align: 1}) : undefined,
        value: d.state ? (u, v) => (v === null ? '-' : STATES[v]) : (u, v) => (v === null ? '-' : `${v.toFixed(2)} ${d.unit}`),
      }))),
      axes: [{values: (u, splits) => splits.map((v) => fmtTime(v)), size: 40, space: 90}, d.state ? {values: (u, vals) => vals.map((v) => STATES[v] || ''), splits: () => [0, 1, 2, 3, 4], size: 84}
        : {label: `[${d.unit}]`, size: 60}],
      hooks: {
        setSelect: [(u) => { if (u.select.width > 0) ct.follow = false; }],
        draw: [(u) => drawMarker(u)],
      },
    };
    const u = new uPlot(opts, [ct.rows.t.slice()].concat(series.map((s) => s.data)), holder);
    u.over.addEventListener('dblclick', () => { ct.follow = true; schedulePlots(); });
    ct.plots.push({def: d, u, title, holder});
  }
  new ResizeObserver(() => { for (const p of ct.plots) p.u.setSize({width: Math.max(300, p.holder.clientWidth), height: p.u.height}); }).observe(box);
}

// an error plot's y range: 0 to 2.5 tolerances, or to 1.2 times the 90th percentile of the first series
// when that is higher (a slew from the stow, metres off, would flatten the tracking's millimetres);
// zoom (drag) for the rest
function errorRange(u, tol, hi) {
  const v = (u.data[1] || []).filter((x) => x !== null && isFinite(x)).sort((a, b) => a - b);
  const p90 = v.length ? v[Math.min(v.length - 1, Math.floor(0.9 * v.length))] : 0;
  return [0, Math.max(2.5 * tol, Math.min(hi, 1.2 * p90))];
}

function drawMarker(u) {
  if (ct.mode !== 'recorded' || ct.sel < 0 || !ct.rows) return;
  const x = u.valToPos(ct.rows.t[ct.sel], 'x', true);
  const c = u.ctx;
  c.save(); c.strokeStyle = '#b3261e'; c.lineWidth = 1.5; c.beginPath();
  c.moveTo(x, u.bbox.top); c.lineTo(x, u.bbox.top + u.bbox.height); c.stroke(); c.restore();
}

let plotsQueued = false;
function schedulePlots() {
  if (plotsQueued) return;
  plotsQueued = true;
  requestAnimationFrame(() => { plotsQueued = false; updatePlots(); });
}
function updatePlots() {
  for (const p of ct.plots) {
    const series = p.def.series();
    p.u.setData([ct.rows.t.slice()].concat(series.map((s) => s.data)), ct.follow);
    p.title.textContent = p.def.title();
  }
  ct.plotUpdates = (ct.plotUpdates || 0) + 1;
}

// --- the cameras --------------------------------------------------------------------------------
function buildCameras(scene) {
  const box = $('cameras');
  ct.camCards = {};
  for (const c of scene.cameras) {
    const card = el('div', null, 'camcard');
    const canvas = document.createElement('canvas');
    canvas.width = 240; canvas.height = Math.round(240 * c.height_px / c.width_px);
    const name = el('b', c.name);
    const info = el('div', 'no frame yet', 'muted');
    const health = el('div', '');
    card.append(name, canvas, info, health);
    box.appendChild(card);
    ct.camCards[c.name] = {canvas, info, health, cam: c};
    blank(canvas);
  }
}
function blank(canvas) {
  const g = canvas.getContext('2d');
  g.fillStyle = '#111'; g.fillRect(0, 0, canvas.width, canvas.height);
}
function drawView(v) {
  const card = ct.camCards && ct.camCards[v.camera];
  if (!card) return;
  const cv = card.canvas, g = cv.getContext('2d');
  const k = cv.width / card.cam.width_px;  // canvas pixels per sensor pixel
  const marks = () => {
    g.strokeStyle = '#34d058'; g.lineWidth = 1.5;
    for (const [u, w] of v.detected) { g.beginPath(); g.arc(u * k, w * k, 3.5, 0, 2 * Math.PI); g.stroke(); }
    g.strokeStyle = '#ff4d4d'; g.lineWidth = 1;
    for (const [u, w] of v.predicted) { const x = u * k, y = w * k; g.beginPath(); g.moveTo(x - 4, y); g.lineTo(x + 4, y); g.moveTo(x, y - 4); g.lineTo(x, y + 4); g.stroke(); }
    card.drawn = (card.drawn || 0) + 1;
    card.detected = v.detected.length; card.predicted = v.predicted.length;
  };
  if (v.image) {
    const img = new Image();
    img.onload = () => { g.drawImage(img, 0, 0, cv.width, cv.height); marks(); };
    img.src = `data:image/png;base64,${v.image}`;
  } else {
    blank(cv);  // fast mode: the blobs on a blank sensor
    marks();
  }
}
function updateCameraStatus(cams, t) {
  if (!cams || !ct.camCards) return;
  for (const c of cams) {
    const card = ct.camCards[c.name];
    if (!card) continue;
    const age = c.last_frame ? (t - Date.parse(c.last_frame) / 1000) : null;
    card.info.textContent = `${c.frame_rate_hz === null ? '-' : c.frame_rate_hz.toFixed(1)} Hz, frame age ${age === null ? '-' : (age * 1e3).toFixed(0) + ' ms'}, ${c.n_blobs < 0 ? '-' : c.n_blobs} blobs, ${c.frames} frames`;
    card.health.textContent = c.ok ? 'ok' : `lost: ${c.reason}`;
    card.health.className = c.ok ? 'ok' : 'bad';
  }
}

// --- events, health, readouts -------------------------------------------------------------------------
function addEvents(list) {
  const body = $('events').querySelector('tbody');
  for (const e of list) {
    const tr = el('tr');
    const t = e.time ? Date.parse(e.time) / 1000 : null;
    tr.append(el('td', t === null ? '-' : fmtClock(t)), el('td', e.kind), el('td', e.from_state || ''), el('td', e.to_state || ''), el('td', e.reason || ''));
    tr.dataset.id = String(e.id);
    body.insertBefore(tr, body.firstChild);
    ct.events.push(e);
  }
  while (body.rows.length > 500) body.deleteRow(body.rows.length - 1);
}
function setHealth(list) {
  const ul = $('health');
  ul.replaceChildren(...(list || []).map((h) => el('li', h.ok ? `${h.name}: ok` : `${h.name}: ${h.reason} (${h.action})`, h.ok ? 'ok' : 'bad')));
}
function setState(state, reason) {
  const b = $('state');
  b.textContent = state || '-';
  b.className = `badge ${STATES.includes(state) ? state : ''}`;
  $('state-why').textContent = reason || '';
}
function showRow(i, extra) {
  const r = ct.rows;
  if (i < 0 || i >= r.t.length) return;
  const t = r.t[i];
  $('r-cycle').textContent = String(r.cycle[i]);
  $('r-time').textContent = fmtClock(t);
  $('clock').textContent = fmtClock(t);
  $('r-pos-label').textContent = `position error (${ct.errorOf})`;
  $('r-pos').textContent = fmt(r.position_error_m[i], 1e3, 2, 'mm');
  $('r-axis').textContent = fmt(r.axis_error_rad[i], 1e3, 3, 'mrad');
  $('r-sigma').textContent = fmt(r.sigma_m[i], 1e3, 2, 'mm');
  const tens = r.tensions_n[i];
  $('r-tens').textContent = tens ? `${(Math.min(...tens) / 1e3).toFixed(2)} / ${(Math.max(...tens) / 1e3).toFixed(2)} kN` : '-';
  $('r-wind').textContent = fmt(r.wind_m_s[i], 1, 1, 'm/s');
  setPose(ct.objects.target, r.target[i]);
  setPose(ct.objects.measured, r.measured[i]);
  setPose(ct.objects.truth, r.truth[i]);
  if (extra) {
    setCables(extra.cables);
    setUncertainty(extra.uncertainty, r.measured[i], r.sigma_m[i]);
  }
  requestRender();
}

// --- recorded: the time slider ------------------------------------------------------------------
function nearestShape(i) {
  const idx = ct.shapes.index;
  if (!idx.length) return null;
  let best = 0;
  for (let k = 1; k < idx.length; k++) if (Math.abs(idx[k] - i) < Math.abs(idx[best] - i)) best = k;
  return ct.shapes.cables[best];
}
function select(i) {
  ct.sel = i;
  $('slider').value = String(i);
  $('slider-time').textContent = fmtClock(ct.rows.t[i]);
  // the state and why at that moment: the last transition at or before it
  const t = ct.rows.t[i];
  let why = '';
  for (const e of ct.events) { const te = Date.parse(e.time) / 1000; if (te <= t + 1e-6 && e.kind === 'transition') why = e.reason; }
  setState(ct.rows.state[i], why);
  showRow(i, {cables: nearestShape(i), uncertainty: null});
  for (const p of ct.plots) p.u.redraw(false, false);
}
function startRecorded(h) {
  setRows(h);
  $('slider-bar').hidden = false;
  const n = nRows();
  const s = $('slider');
  s.max = String(Math.max(0, n - 1));
  s.addEventListener('input', () => select(Number(s.value)));
  let timer = null;
  $('play').addEventListener('click', () => {
    if (timer) { clearInterval(timer); timer = null; return; }
    const step = Math.max(1, Math.round(n / 600));
    timer = setInterval(() => { const i = ct.sel + step; if (i >= n) { clearInterval(timer); timer = null; return; } select(i); }, 100);
  });
  addEvents(h.events || []);
  buildPlots(ct.scene);
  if (n) select(Math.floor(n / 2));
  const tb = $('tables');
  for (const tab of h.tables || []) {
    const table = el('table', null, 'settings');
    table.appendChild(el('caption', tab.title));
    for (const [k, v] of tab.rows) { const tr = el('tr'); tr.append(el('td', k), el('td', v)); table.appendChild(tr); }
    tb.appendChild(table);
  }
  $('tables-box').hidden = !(h.tables && h.tables.length);
  $('cameras-box').hidden = true;
  $('commands').hidden = true;
  $('cmd-msg').textContent = 'A recording: nothing to command.';
}

// --- live: the WebSocket ------------------------------------------------------------------------------
function onMessage(msg) {
  ct.messages++;
  if (msg.type === 'history') {
    setRows(msg.history);
    $('events').querySelector('tbody').replaceChildren();
    ct.events = [];
    addEvents(msg.history.events || []);
    if (msg.last) onCycle(msg.last, false);
    schedulePlots();
  } else if (msg.type === 'cycle') {
    appendRow(msg.row);
    onCycle(msg, true);
  } else if (msg.type === 'views') {
    ct.views++;
    for (const v of msg.views) drawView(v);
  }
}
function onCycle(msg, fresh) {
  if (!ct.last) performance.mark('ct:first-cycle');
  ct.cycles += fresh ? 1 : 0;
  ct.last = msg;
  setState(msg.row.state, msg.state_reason);
  $('r-since').textContent = msg.state_since ? fmtClock(Date.parse(msg.state_since) / 1000) : '-';
  $('r-lat').textContent = msg.latency_s && msg.latency_s.cycle !== undefined ? `${(msg.latency_s.cycle * 1e3).toFixed(0)} ms` : '-';
  setHealth(msg.health);
  updateCameraStatus(msg.cameras, msg.row.t);
  if (fresh) addEvents(msg.events || []);
  showRow(nRows() - 1, {cables: msg.cables, uncertainty: msg.uncertainty});
  schedulePlots();
}
const early = [];  // messages that arrive before the page is built
function connect() {
  const ws = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/ws`);
  ws.onopen = () => { $('conn').textContent = 'live'; };
  ws.onmessage = (e) => { const m = JSON.parse(e.data); if (ct.plots.length) onMessage(m); else early.push(m); };
  ws.onclose = () => { $('conn').textContent = 'disconnected: retrying'; setTimeout(connect, 1000); };
  ct.ws = ws;
}

// --- login and commands ----------------------------------------------------------------------------
function mayCommand(role, cmd) { return role === 'operator' || (role && cmd === 'estop'); }
function setSession(s) {
  ct.session = s;
  $('login-form').hidden = !!s;
  $('who').hidden = !s;
  $('who-name').textContent = s ? s.user : '';
  $('who-role').textContent = s ? s.role : '';
  for (const b of document.querySelectorAll('#commands button')) b.disabled = !(s && mayCommand(s.role, b.dataset.cmd));
  $('cmd-msg').textContent = s ? (s.role === 'operator' ? 'Commands go to the service at its next cycle.' : 'A viewer sees everything; only EStop may be given.') : 'Log in to give commands.';
}
async function postJSON(url, body, headers) {
  const r = await fetch(url, {method: 'POST', headers: Object.assign({'Content-Type': 'application/json'}, headers || {}), body: JSON.stringify(body), credentials: 'same-origin'});
  let data = {};
  try { data = await r.json(); } catch (e) { /* no body */ }
  return {status: r.status, data};
}
async function sendCommand(cmd) {
  const s = ct.session;
  const r = await postJSON('/api/command', {command: cmd}, s ? {'X-CSRF-Token': s.csrf} : {});
  $('cmd-msg').textContent = r.status === 202 ? `${cmd} sent (request ${r.data.id}) by ${r.data.user}` : `refused (${r.status}): ${r.data.error || ''}`;
  return r;
}
ct.sendCommand = sendCommand;
function setupLogin(scene) {
  if (!scene.logins) { $('login').hidden = true; setSession(null); return; }
  $('login-form').addEventListener('submit', async (e) => {
    e.preventDefault();
    const r = await postJSON('/api/login', {name: $('login-name').value, password: $('login-password').value});
    $('login-password').value = '';
    if (r.status === 200) { setSession(r.data); $('login-msg').textContent = ''; } else { $('login-msg').textContent = r.data.error || `login failed (${r.status})`; }
  });
  $('logout').addEventListener('click', async () => { await postJSON('/api/logout', {}); setSession(null); });
  for (const b of document.querySelectorAll('#commands button')) b.addEventListener('click', () => sendCommand(b.dataset.cmd));
  fetch('/api/session', {credentials: 'same-origin'}).then((r) => (r.ok ? r.json() : null)).then((s) => setSession(s && s.user ? s : null)).catch(() => setSession(null));
}

// --- start -----------------------------------------------------------------------------------------------
async function main() {
  performance.mark('ct:module');  // the page's own timeline (bench/bench_web.py reads it)
  const inline = document.getElementById('ct-data');
  let data = null;
  if (inline) data = JSON.parse(inline.textContent);
  if (!inline && ct.mode === 'live') connect();  // the stream opens while the page builds
  const scene = data ? data.scene : await (await fetch('/api/scene')).json();
  ct.scene = scene;
  ct.mode = scene.mode;
  formatters(scene.timezone);
  $('plant').textContent = `cabletrack: ${scene.plant}`;
  $('mode').textContent = scene.mode === 'live' ? 'live' : 'recording';
  document.title = `cabletrack: ${scene.plant} (${scene.mode === 'live' ? 'live' : 'recording'})`;
  performance.mark('ct:scene');
  build3D(scene);
  performance.mark('ct:3d');
  buildCameras(scene);
  if (scene.mode === 'live') {
    setRows(null);
    buildPlots(scene);  // empty until the stream's first message fills them
    performance.mark('ct:plots');
    setupLogin(scene);
    for (const m of early.splice(0)) onMessage(m);
  } else {
    $('login').hidden = true;
    const h = data ? data.history : (await (await fetch('/api/history')).json()).history;
    startRecorded(h);
  }
  ct.ready = true;
}
main().catch((err) => { ct.error = String(err); $('conn').textContent = `error: ${err}`; });
