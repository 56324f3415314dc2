// NeuCF live view: one WebSocket of ticks from the run, drawn on canvases. Plain JS, no libraries.
"use strict";

let HISTORY_MAX = 1, PATH_MAX = 1, BALL_R_CM = 1;  // history columns, path points kept, ball radius: the server's hello
const SCALE = 10, PAD = 10, Y_MIN = -12;  // table drawing: px per cm, margin, room for the robot base
const FIELD_SERIES = [
  ["reach", "reach planning f(u)", "#d0402b", true],
  ["spatial", "spatial input f(u)", "#2b7bd0", true],
  ["outcome", "expected outcome f(u)", "#2ba04b", true],
  ["cost", "reach cost (scaled)", "#8a5bd0", false],
  ["nu", "desirability (scaled)", "#d09a2b", true],
];

const view = {  // everything the page knows; tests read it too
  hello: null, run: null, trial: null, state: null, fields: null, scene: null, records: [],
  path: { x: [], y: [] }, pathFrom: 0, history: [], historyFrom: 0, events: [], ticks: 0, frames: 0, connected: false,
  elapsed: null, trialElapsed: null,
};
window.neucfView = view;

const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v)) ? "-" : Number(v).toFixed(d);
const fmtPt = (p, d = 1) => p ? `(${fmt(p[0], d)}, ${fmt(p[1], d)})` : "-";
const shown = Object.fromEntries(FIELD_SERIES.map(([k, , , on]) => [k, on]));

// ------------------------------------------------------------------ connection
function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${proto}//${location.host}/ws`);
  ws.onopen = () => setConn(true);
  ws.onclose = () => { setConn(false); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") onHello(msg); else if (msg.type === "tick") onTick(msg);
  };
}

function setConn(on) {
  view.connected = on;
  const el = $("conn");
  el.textContent = on ? "live" : "disconnected";
  el.className = "badge " + (on ? "on" : "off");
}

function onHello(msg) {
  view.hello = msg;
  HISTORY_MAX = msg.history_columns; PATH_MAX = msg.path_points; BALL_R_CM = msg.ball_radius_cm;
  const cv = $("table-canvas"), [W, H] = msg.table_cm;
  cv.width = 2 * PAD + W * SCALE; cv.height = 2 * PAD + (H - Y_MIN) * SCALE;
  hist.canvas.width = HISTORY_MAX; hist.drawn = 0;
  $("info").textContent = Object.entries(msg.info || {}).map(([k, v]) => `${k}: ${v}`).join(" · ");
  $("scene-hint").textContent = msg.scene
    ? "click the table to place a ball, drag one to move it, click it to remove it"
    : "placing balls needs the emulator's scene service (not available here)";
  drawTable();
}

function onTick(msg) {
  view.ticks += 1;
  if (msg.run) view.run = msg.run;
  if ("elapsed_s" in msg) view.elapsed = msg.elapsed_s;
  if ("trial_elapsed_s" in msg) view.trialElapsed = msg.trial_elapsed_s;
  if (msg.trial) {
    view.trial = msg.trial; view.state = null; view.fields = null;
    view.path = { x: [], y: [] }; view.pathFrom = 0; view.history = []; view.historyFrom = 0; view.events = [];
  }
  if (msg.state) view.state = msg.state;
  if (msg.fields) view.fields = msg.fields;
  if (msg.path) appendPath(msg.path);
  if (msg.history) appendHistory(msg.history);
  if (msg.events) view.events = msg.events;
  if (msg.records) view.records = msg.records;
  if (msg.scene) view.scene = msg.scene;
  if (msg.frame) { $("camera-img").src = msg.frame.src; view.frames += 1; $("camera-info").textContent = `frame ${msg.frame.index} at t = ${fmt(msg.frame.t)} s`; }
  render(msg);
}

function appendPath(p) {
  if (p.from < view.pathFrom || p.from > view.pathFrom + view.path.x.length) { view.path = { x: [], y: [] }; view.pathFrom = p.from; }
  const keep = p.from - view.pathFrom;
  view.path.x.length = keep; view.path.y.length = keep;
  for (let i = 0; i < p.x.length; i++) { view.path.x.push(p.x[i]); view.path.y.push(p.y[i]); }
  const extra = view.path.x.length - PATH_MAX;
  if (extra > 0) { view.path.x.splice(0, extra); view.path.y.splice(0, extra); view.pathFrom += extra; }
}

function appendHistory(h) {
  const raw = atob(h.data);
  const n = 181;
  if (h.from < view.historyFrom || h.from > view.historyFrom + view.history.length) {
    view.history = []; view.historyFrom = h.from;
  }
  view.history.length = h.from - view.historyFrom;
  for (let c = 0; c < h.count; c++) {
    const col = new Uint8Array(n);
    for (let i = 0; i < n; i++) col[i] = raw.charCodeAt(c * n + i);
    view.history.push(col);
  }
  const extra = view.history.length - HISTORY_MAX;
  if (extra > 0) { view.history.splice(0, extra); view.historyFrom += extra; }
}

// ------------------------------------------------------------------ status line
function render(msg) {
  const run = view.run || { state: "starting" };
  const rs = $("run-state");
  rs.textContent = run.state + (run.trials_total ? ` · ${view.records.length}/${run.trials_total} runs` : "");
  rs.className = "badge " + run.state;
  $("stop-btn").disabled = !(view.hello && view.hello.stop && run.state === "running");
  $("message").textContent = run.rest ? "" : (run.message || "");
  if (run.rest) {
    const r = run.rest;
    $("rest").textContent = `${r.at_rest ? "arm at rest" : "arm NOT at rest"}: ${fmt(r.speed_cm_s, 3)} cm/s at ` +
      `${fmtPt(r.position_cm, 2)} cm (driver feedback, ${fmt(r.waited_s, 2)} s after Stop)`;
  }
  const t = view.trial;
  $("trial").textContent = t ? `${t.scenario}/${t.setup} r${t.repeat} · ${t.controller}${t.probe ? " (probe, not recorded)" : ""}` : "no trial yet";
  const s = view.state, rest = run.rest;  // after a stop, the driver's reading replaces the last step's
  $("phase").textContent = rest ? "stopped by the user" : (s ? s.phase : "-");
  $("speed").textContent = rest ? fmt(rest.speed_cm_s) : (s ? fmt(s.speed) : "-");
  $("t-trial").textContent = s ? fmt(s.t, 1) : "-";
  $("elapsed").textContent = fmt(view.elapsed, 1);
  $("tool-pos").textContent = rest ? fmtPt(rest.position_cm, 2) : (s ? fmtPt(s.pos, 2) : "-");
  $("target").textContent = s && s.target ? `${fmtPt(s.target, 1)} cm (#${s.target_id})` : "none";
  $("pause").textContent = view.fields && "pause" in view.fields ? fmt(view.fields.pause, 3) : "-";
  drawTable();
  if (msg.fields || msg.trial) drawFields();
  if (msg.history || msg.events || msg.trial) drawHistory();
  if (msg.records) drawRecords();
}

// ------------------------------------------------------------------ the table
function tableSize() { return view.hello ? view.hello.table_cm : [52, 47]; }
function toPx(x, y) { const [W, H] = tableSize(); return [PAD + (W - x) * SCALE, PAD + (H - y) * SCALE]; }
function toCm(u, v) { const [W, H] = tableSize(); return [W - (u - PAD) / SCALE, H - (v - PAD) / SCALE]; }

const KIND_COLOUR = { target: "#f08a24", stop: "#2eaa3a" };

function drawTable() {
  const cv = $("table-canvas"), g = cv.getContext("2d");
  const [W, H] = tableSize();
  g.clearRect(0, 0, cv.width, cv.height);
  const [x0, y0] = toPx(W, H), [x1, y1] = toPx(0, 0);
  g.fillStyle = "#e9e2d0"; g.fillRect(x0, y0, x1 - x0, y1 - y0);
  g.strokeStyle = "#d6ccb4"; g.lineWidth = 1;
  for (let x = 10; x < W; x += 10) { const [u] = toPx(x, 0); line(g, u, y0, u, y1); }
  for (let y = 10; y < H; y += 10) { const [, v] = toPx(0, y); line(g, x0, v, x1, v); }
  g.strokeStyle = "#8a7f66"; g.lineWidth = 2; g.strokeRect(x0, y0, x1 - x0, y1 - y0);
  g.fillStyle = "#777"; g.font = "11px sans-serif"; g.fillText("W (0, 0)", x1 - 46, y1 + 14);
  drawSceneBalls(g);
  drawPath(g);
  drawSeen(g);
  drawArm(g);
}

function line(g, a, b, c, d) { g.beginPath(); g.moveTo(a, b); g.lineTo(c, d); g.stroke(); }

function drawSceneBalls(g) {
  const balls = dragPreview(view.scene && view.scene.ok ? view.scene.beacons : []);
  for (const b of balls) {
    const [u, v] = toPx(b.x_cm, b.y_cm);
    g.beginPath(); g.arc(u, v, BALL_R_CM * SCALE, 0, 2 * Math.PI);
    g.fillStyle = KIND_COLOUR[b.kind] || "#999"; g.globalAlpha = 0.55; g.fill(); g.globalAlpha = 1;
    g.fillStyle = "#333"; g.font = "11px sans-serif"; g.fillText(`#${b.id}`, u - 8, v + 4);
  }
}

function drawSeen(g) {  // what the controller saw this step, with the camera tracker's state
  const s = view.state;
  if (!s) return;
  for (const b of s.beacons) {
    const [u, v] = toPx(b.x, b.y);
    g.beginPath(); g.arc(u, v, BALL_R_CM * SCALE + 3, 0, 2 * Math.PI);
    g.setLineDash(b.state === "disappeared" ? [4, 4] : []);
    g.strokeStyle = KIND_COLOUR[b.kind] || "#999"; g.lineWidth = b.state === "moving" ? 4 : 2; g.stroke();
    g.setLineDash([]);
    g.fillStyle = "#333"; g.font = "11px sans-serif";
    g.fillText(`${b.state}`, u + BALL_R_CM * SCALE + 5, v + 4);
  }
  if (s.target) {
    const [u, v] = toPx(s.target[0], s.target[1]);
    g.strokeStyle = "#c00"; g.lineWidth = 2;
    line(g, u - 12, v, u + 12, v); line(g, u, v - 12, u, v + 12);
  }
}

function drawPath(g) {
  const p = view.path;
  if (p.x.length < 2) return;
  g.strokeStyle = "#1f4fa0"; g.lineWidth = 2; g.beginPath();
  for (let i = 0; i < p.x.length; i++) {
    const [u, v] = toPx(p.x[i], p.y[i]);
    if (i === 0) g.moveTo(u, v); else g.lineTo(u, v);
  }
  g.stroke();
}

function drawArm(g) {
  const base = view.hello ? view.hello.base_cm : [26, -8.5];
  const [bu, bv] = toPx(base[0], base[1]);
  g.fillStyle = "#444"; g.fillRect(bu - 14, bv - 14, 28, 28);
  const s = view.state, rest = view.run && view.run.rest;
  const tool = rest ? rest.position_cm : s && s.pos ? s.pos : (view.scene && view.scene.ok ? view.scene.tool : null);
  if (!tool) return;
  const [u, v] = toPx(tool[0], tool[1]);
  g.strokeStyle = "rgba(60,60,60,0.55)"; g.lineWidth = 10; line(g, bu, bv, u, v);
  g.beginPath(); g.arc(u, v, 7, 0, 2 * Math.PI); g.fillStyle = "#1f4fa0"; g.fill();
  if (!rest && s && s.vel) { g.strokeStyle = "#1f4fa0"; g.lineWidth = 2; line(g, u, v, u - s.vel[0] * SCALE, v - s.vel[1] * SCALE); }
}

// ------------------------------------------------------------------ editing the table
let drag = null, lastMoveSent = 0;

function dragPreview(balls) {
  if (!drag || !drag.moved) return balls;
  return balls.map((b) => b.id === drag.id ? { ...b, x_cm: drag.x, y_cm: drag.y } : b);
}

function ballAt(x, y) {
  const balls = view.scene && view.scene.ok ? view.scene.beacons : [];
  let best = null, bestD = BALL_R_CM + 0.5;
  for (const b of balls) { const d = Math.hypot(b.x_cm - x, b.y_cm - y); if (d <= bestD) { best = b; bestD = d; } }
  return best;
}

function eventCm(ev) {
  const r = $("table-canvas").getBoundingClientRect();
  return toCm((ev.clientX - r.left) * $("table-canvas").width / r.width, (ev.clientY - r.top) * $("table-canvas").height / r.height);
}

async function sceneCall(op, body) {
  const res = await fetch(`/api/scene/${op}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) });
  const out = await res.json().catch(() => ({ error: `HTTP ${res.status}` }));
  if (!res.ok) { $("message").textContent = out.error || `HTTP ${res.status}`; throw new Error(out.error); }
  return out;
}

function refreshSceneLocally(update) {
  if (view.scene && view.scene.ok) { view.scene = { ...view.scene, beacons: update(view.scene.beacons) }; drawTable(); }
}

function onPointerDown(ev) {
  if (!view.hello || !view.hello.scene) return;
  const [x, y] = eventCm(ev);
  const hit = ballAt(x, y);
  if (hit) {
    drag = { id: hit.id, x0: x, y0: y, x: hit.x_cm, y: hit.y_cm, dx: hit.x_cm - x, dy: hit.y_cm - y, moved: false };
    $("table-canvas").setPointerCapture(ev.pointerId);
    return;
  }
  const [W, H] = tableSize();
  if (x < 0 || x > W || y < 0 || y > H) return;
  const kind = document.querySelector("input[name=mode]:checked").value;
  sceneCall("place", { kind, x_cm: x, y_cm: y }).then((b) => refreshSceneLocally((bs) => [...bs, b])).catch(() => {});
}

function clampToTable(x, y) { const [W, H] = tableSize(); return [Math.min(W, Math.max(0, x)), Math.min(H, Math.max(0, y))]; }

function onPointerMove(ev) {
  if (!drag) return;
  const [x, y] = eventCm(ev);
  if (Math.hypot(x - drag.x0, y - drag.y0) > 1.0) drag.moved = true;
  if (!drag.moved) return;
  [drag.x, drag.y] = clampToTable(x + drag.dx, y + drag.dy);
  const now = performance.now();
  if (now - lastMoveSent > 120) { lastMoveSent = now; sceneCall("move", { id: drag.id, x_cm: drag.x, y_cm: drag.y }).catch(() => {}); }
  drawTable();
}

function onPointerUp() {
  if (!drag) return;
  const d = drag; drag = null;
  if (d.moved) {
    sceneCall("move", { id: d.id, x_cm: d.x, y_cm: d.y })
      .then((b) => refreshSceneLocally((bs) => bs.map((o) => o.id === b.id ? b : o))).catch(() => {});
  } else {
    sceneCall("remove", { id: d.id }).then(() => refreshSceneLocally((bs) => bs.filter((o) => o.id !== d.id))).catch(() => {});
  }
}

// ------------------------------------------------------------------ fields
function buildToggles() {
  const box = $("field-toggles");
  for (const [key, label, colour] of FIELD_SERIES) {
    const l = document.createElement("label");
    l.innerHTML = `<input type="checkbox" ${shown[key] ? "checked" : ""} data-key="${key}"> <span style="color:${colour}">&#9632;</span> ${label}`;
    l.querySelector("input").onchange = (e) => { shown[key] = e.target.checked; drawFields(); };
    box.appendChild(l);
  }
}

function drawFields() {
  const cv = $("field-canvas"), g = cv.getContext("2d");
  const L = 40, R = 10, T = 10, B = 30, w = cv.width - L - R, h = cv.height - T - B;
  g.clearRect(0, 0, cv.width, cv.height);
  g.strokeStyle = "#bbb"; g.lineWidth = 1; g.strokeRect(L, T, w, h);
  g.fillStyle = "#555"; g.font = "11px sans-serif";
  for (const deg of [0, 45, 90, 135, 180]) { const u = L + w * deg / 180; g.fillText(`${deg}°`, u - 10, T + h + 14); line(g, u, T + h, u, T + h + 4); }
  g.fillText("1", L - 12, T + 8); g.fillText("0", L - 12, T + h);
  const f = view.fields;
  if (!f || !f.reach) {
    g.fillText(view.trial && !view.trial.fields ? "this controller has no neural fields" : "waiting for the first control step", L + 10, T + 20);
    return;
  }
  for (const [key, , colour] of FIELD_SERIES) {
    if (!shown[key] || !f[key]) continue;
    let ys = f[key];
    if (key === "cost" || key === "nu") { const m = Math.max(1e-9, ...ys.map(Math.abs)); ys = ys.map((v) => v / m); }
    g.strokeStyle = colour; g.lineWidth = key === "reach" ? 2.5 : 1.5; g.beginPath();
    ys.forEach((v, i) => { const u = L + w * i / (ys.length - 1), y = T + h * (1 - Math.max(0, Math.min(1, v))); if (i) g.lineTo(u, y); else g.moveTo(u, y); });
    g.stroke();
  }
  if (view.state && view.state.target) g.fillText(`target #${view.state.target_id}`, L + 6, T + 14);
}

// ------------------------------------------------------------------ history image
const LUT = (() => {
  const stops = [[0, 18, 18, 54], [0.25, 42, 62, 140], [0.5, 32, 142, 140], [0.75, 126, 200, 80], [1, 250, 230, 40]];
  const lut = new Uint8ClampedArray(256 * 3);
  for (let i = 0; i < 256; i++) {
    const t = i / 255; let k = 0;
    while (k < stops.length - 2 && t > stops[k + 1][0]) k++;
    const [t0, ...c0] = stops[k], [t1, ...c1] = stops[k + 1], a = (t - t0) / (t1 - t0);
    for (let j = 0; j < 3; j++) lut[i * 3 + j] = c0[j] + a * (c1[j] - c0[j]);
  }
  return lut;
})();

const hist = { canvas: document.createElement("canvas"), drawn: 0, from: -1 };  // columns drawn so far
hist.canvas.width = HISTORY_MAX; hist.canvas.height = 181;

function paintColumns(first) {  // history columns first.. onto the offscreen image, neuron 0 (0 deg) at the bottom
  const cols = view.history, n = 181, count = cols.length - first;
  if (count <= 0) return;
  const img = new ImageData(count, n);
  for (let c = 0; c < count; c++) {
    const col = cols[first + c];
    for (let i = 0; i < n; i++) {
      const p = ((n - 1 - i) * count + c) * 4, q = col[i] * 3;
      img.data[p] = LUT[q]; img.data[p + 1] = LUT[q + 1]; img.data[p + 2] = LUT[q + 2]; img.data[p + 3] = 255;
    }
  }
  hist.canvas.getContext("2d").putImageData(img, first, 0);
}

function drawHistory() {
  const cv = $("history-canvas"), g = cv.getContext("2d");
  g.fillStyle = "#12122e"; g.fillRect(0, 0, cv.width, cv.height);
  const cols = view.history;
  if (!cols.length) { g.fillStyle = "#aaa"; g.font = "12px sans-serif"; g.fillText("no field history yet", 10, 20); hist.drawn = 0; return; }
  if (hist.from !== view.historyFrom || hist.drawn > cols.length) { hist.from = view.historyFrom; hist.drawn = 0; }
  paintColumns(hist.drawn);
  hist.drawn = cols.length;
  // the image fills the canvas at HISTORY_MAX / 2 columns (20 s) and is squeezed after that
  const width = Math.min(cv.width, Math.max(cols.length, cv.width * cols.length / HISTORY_MAX * 2));
  g.imageSmoothingEnabled = false;
  g.drawImage(hist.canvas, 0, 0, cols.length, 181, 0, 0, width, cv.height);
  g.font = "11px sans-serif";
  const rowEnd = [];
  for (const [col, name, t] of view.events) {
    const c = col - view.historyFrom;
    if (c < 0 || c > cols.length) continue;
    const u = width * c / cols.length, label = `${name.replace("_", " ")} ${fmt(t, 1)} s`;
    g.strokeStyle = "#fff"; g.setLineDash([3, 3]); line(g, u, 0, u, cv.height); g.setLineDash([]);
    let row = 0;
    while (rowEnd[row] !== undefined && rowEnd[row] > u) row++;
    rowEnd[row] = u + 6 + g.measureText(label).width;
    g.fillStyle = "#fff"; g.fillText(label, u + 3, 12 + 13 * row);
  }
}

// ------------------------------------------------------------------ records
function drawRecords() {
  const body = $("records").querySelector("tbody");
  body.innerHTML = "";
  view.records.forEach((r, i) => {
    const tr = document.createElement("tr");
    const cells = [i + 1, r.scenario, r.setup, r.repeat, r.controller, fmtPt(r.target_cm), fmtPt(r.final_cm),
      fmt(r.error_norm_cm), fmt(r.path_length_cm), fmt(r.r2, 4), fmt(r.peak_speed_cm_s), r.stopped ? "yes" : "no", fmt(r.duration_s)];
    for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
    body.appendChild(tr);
  });
}

// ------------------------------------------------------------------ start
$("stop-btn").onclick = async () => {
  $("stop-btn").disabled = true;
  const res = await fetch("/api/stop", { method: "POST", headers: { "content-type": "application/json" }, body: "{}" });
  const out = await res.json().catch(() => ({}));
  $("message").textContent = res.ok ? "stopping the arm..." : (out.error || `HTTP ${res.status}`);
};
view.toPx = toPx;  // table cm -> canvas px (tests click through it)
const tc = $("table-canvas");
tc.addEventListener("pointerdown", onPointerDown);
tc.addEventListener("pointermove", onPointerMove);
tc.addEventListener("pointerup", onPointerUp);
buildToggles();
drawTable(); drawFields(); drawHistory();
connect();
