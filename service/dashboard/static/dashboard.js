// aural-servo dashboard: server-sent events from /events drawn with uPlot and canvases.
// Read only. Times on the x axes are the dashboard server's [s]: its wall clock at its start, run
// on by its monotonic clock. A value is shown as live only while statuses keep coming: after
// SILENCE_S without one the page says "no data".
"use strict";

const WINDOW_S = 30;           // τ and task history shown [s]
const SILENCE_S = 1.0;         // "no data" after this long without a status [s]
const MAX_TRACK = 5000;        // trajectory points kept
const RATE_WINDOW_MS = 3000;   // rates measured in the page over this window [ms]
const FRAME_MS = 16;           // batches this close together are drawn as one: a frame [ms]
const SLOW_MS = 100;           // the other panels at most this often (10 Hz), and liveness [ms]
const HEALTH_MS = 500;         // the health table at most this often [ms]
const COLORS = ["#2563eb", "#dc2626", "#059669", "#d97706", "#7c3aed", "#0891b2"];
const MAX_TWIST = { linear: 0.5, angular: 1.5 };  // full scale of the arrow [m/s], dial [rad/s]
const TAU_MAX_US = 600;        // the τ axis before any value: |τ| ≤ d/c = 583 µs for d = 0.2 m

// what a test (or a curious person in the console) can read
const D = window.auralDashboard = {
  statuses: 0,            // live statuses received
  batches: 0,             // the events that brought them (the server batches them)
  pastStatuses: 0,        // history statuses received at connection
  poses: 0,
  states: [],             // [{state, reason, t}] each change of state or reason, in order
  pageErrors: 0,          // events the page could not use (counted, shown)
  lastPageError: "",
  reconnects: 0,
  gaps: 0,                // silences longer than SILENCE_S, where the lines break
  tauDraws: [],           // performance.now() of each redraw of the τ charts with new data
  tauDrawCount: 0,        // those redraws since the page opened
  statusTimes: [],        // performance.now() of each live status received
  live: false,
  health: null,
  tauRateHz() { return rate(this.tauDraws); },
  statusRateHz() { return rate(this.statusTimes); },
};

function rate(times) {
  const now = performance.now();
  while (times.length && times[0] < now - RATE_WINDOW_MS) times.shift();  // also bounds them
  return times.length / (RATE_WINDOW_MS / 1000);
}

const $ = (id) => document.getElementById(id);
const fmt = (v, digits = 1, unit = "") => (v === null || v === undefined || !isFinite(v))
  ? "—" : `${v.toFixed(digits)}${unit}`;

// ---------------------------------------------------------------- data kept for the charts
const store = {
  t: [], err: [], cond: [],
  src: [],                 // per source: {tau, lo, hi, star, conf, marks: [{t, kind}], last}
  dirty: false,
  track: [], pose: null, poseRx: -Infinity,
  scene: null,
  lastStatus: null, lastStatusRx: -Infinity, healthRx: -Infinity,
};

function sourceStore(i) {
  while (store.src.length <= i) {
    const n = store.t.length;
    const blank = () => new Array(n).fill(null);
    store.src.push({ tau: blank(), lo: blank(), hi: blank(), star: blank(), conf: blank(),
                     marks: [], lastState: null });
  }
  return store.src[i];
}

function trimToWindow() {
  const n = store.t.length;
  if (!n) return;
  const cut = store.t[n - 1] - WINDOW_S - 1;
  let k = 0;
  while (k < n && store.t[k] < cut) k++;
  if (!k) return;
  for (const arr of [store.t, store.err, store.cond]) arr.splice(0, k);
  for (const s of store.src) {
    for (const arr of [s.tau, s.lo, s.hi, s.star, s.conf]) arr.splice(0, k);
    s.marks = s.marks.filter((m) => m.t >= cut);
  }
}

const positive = (v) => (v === null || v <= 0) ? null : v;

// a row of nulls at time t [s]: the lines stop at a silence instead of bridging it as if live
function addBreak(t) {
  store.t.push(t);
  store.err.push(null);
  store.cond.push(null);
  for (const s of store.src) for (const arr of [s.tau, s.lo, s.hi, s.star, s.conf]) arr.push(null);
  D.gaps += 1;
}

function addStatus(st) {
  const lastT = store.t[store.t.length - 1];
  if (lastT !== undefined && st.t - lastT > SILENCE_S) addBreak((lastT + st.t) / 2);
  store.t.push(st.t);
  store.err.push(positive(st.error_norm_us));
  store.cond.push(positive(st.condition_number));
  const n = Math.max(st.sources.length, store.src.length);
  for (let i = 0; i < n; i++) {
    const s = sourceStore(i), v = st.sources[i];
    const tau = v ? v.tau_us : null, sd = v ? v.std_us : null;
    s.tau.push(tau);
    s.lo.push(tau !== null && sd !== null ? tau - 2 * sd : null);
    s.hi.push(tau !== null && sd !== null ? tau + 2 * sd : null);
    s.star.push(st.tau_star_us[i] ?? null);
    s.conf.push(v ? v.confidence : null);
    const state = v ? v.state : null;
    if (s.lastState && state && state !== s.lastState) {
      if (state === "lost") s.marks.push({ t: st.t, kind: "lost" });
      else if (s.lastState === "lost") s.marks.push({ t: st.t, kind: "recovered" });
    }
    s.lastState = state;
  }
  store.lastStatus = st;
  store.dirty = true;
}

function noteState(st) {
  const last = D.states[D.states.length - 1];
  if (!last || last.state !== st.state || last.reason !== st.reason) {
    D.states.push({ state: st.state, reason: st.reason, t: st.t });
    if (D.states.length > 500) D.states.shift();
  }
}

// ---------------------------------------------------------------- charts
const charts = { sources: [], task: null };

function marksPlugin(i) {
  return {
    hooks: {
      draw: [(u) => {
        const s = store.src[i];
        if (!s) return;
        const ctx = u.ctx, { top, height } = u.bbox;
        ctx.save();
        for (const m of s.marks) {
          const x = u.valToPos(m.t, "x", true);
          if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
          ctx.strokeStyle = m.kind === "lost" ? "#dc2626" : "#059669";
          ctx.lineWidth = 1.5 * devicePixelRatio;
          ctx.setLineDash([4, 3]);
          ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + height); ctx.stroke();
          ctx.fillStyle = ctx.strokeStyle;
          ctx.font = `${11 * devicePixelRatio}px sans-serif`;
          ctx.fillText(m.kind === "lost" ? "✕ lost" : "● recovered", x + 3, top + 12 * devicePixelRatio);
        }
        ctx.restore();
      }],
    },
  };
}

const xScale = { time: true, range: (u, min, max) => [max - WINDOW_S, max] };

// the τ axis spans τ and τ* only (a wide band, e.g. a track not yet identified, is clipped)
function tauRange(i) {
  return () => {
    const s = store.src[i];
    let lo = Infinity, hi = -Infinity;
    for (const arr of s ? [s.tau, s.star] : []) {
      for (const v of arr) if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    }
    if (!isFinite(lo)) return [-TAU_MAX_US, TAU_MAX_US];
    const pad = Math.max(10, 0.1 * (hi - lo));
    return [lo - pad, hi + pad];
  };
}

function chartWidth(el) { return Math.max(300, el.clientWidth - 4); }

function makeSourceChart(i) {
  const color = COLORS[i % COLORS.length];
  const box = document.createElement("div");
  box.className = "source";
  box.innerHTML = `<div class="source-head"><span class="name" style="color:${color}">S${i + 1}</span>
    <span class="track live-value">—</span>
    <span class="muted">confidence</span><span class="conf live-value">—</span>
    <span class="muted">τ</span><span class="tau live-value">—</span>
    <span class="muted">τ*</span><span class="star">—</span>
    <span class="muted">σ</span><span class="std live-value">—</span>
    <span class="ident muted"></span></div><div class="chart"></div>`;
  $("sources").appendChild(box);
  const el = box.querySelector(".chart");
  const opts = {
    width: chartWidth(el), height: 150,
    legend: { show: false }, cursor: { show: false },
    scales: { x: xScale, us: { range: tauRange(i) }, conf: { range: [0, 1.05] } },
    axes: [
      { stroke: "#6b7280" },
      { scale: "us", stroke: "#6b7280", size: 55, label: "µs" },
      { scale: "conf", side: 1, stroke: "#9ca3af", size: 35, grid: { show: false } },
    ],
    series: [
      {},
      { scale: "us", stroke: color + "33", width: 1, points: { show: false } },
      { scale: "us", stroke: color + "33", width: 1, points: { show: false } },
      { scale: "us", stroke: color, width: 2, points: { show: false } },
      // solid lines: a dashed one of 600 points costs a quarter of a redraw (measured)
      { scale: "us", stroke: "#111827", width: 1, points: { show: false } },
      { scale: "conf", stroke: "#9ca3af", width: 1, points: { show: false } },
    ],
    bands: [{ series: [2, 1], fill: color + "26" }],
    plugins: [marksPlugin(i)],
  };
  const u = new uPlot(opts, [[], [], [], [], [], []], el);
  charts.sources.push({ u, box, el });
}

function makeTaskChart() {
  const el = $("task-chart");
  const opts = {
    width: chartWidth(el), height: 170,
    legend: { show: true, live: false }, cursor: { show: false },
    scales: { x: xScale, err: { distr: 3 }, cond: { distr: 3 } },
    axes: [
      { stroke: "#6b7280" },
      { scale: "err", stroke: "#6b7280", size: 55, label: "µs" },
      { scale: "cond", side: 1, stroke: "#9ca3af", size: 45, grid: { show: false } },
    ],
    series: [
      {},
      { label: "‖τ − τ*‖ [µs]", scale: "err", stroke: "#7c3aed", width: 2, points: { show: false } },
      { label: "cond(Ĵ)", scale: "cond", stroke: "#0891b2", width: 1.5, points: { show: false } },
    ],
  };
  charts.task = new uPlot(opts, [[], [], []], el);
}

// What the page shows changes in one go, so that the browser composes one frame for it: when a
// batch of statuses comes (the server sends at most 20 a second). Batches that come together
// (a busy host) are drawn once: one within FRAME_MS of the last drawing waits for the next
// batch or a timer (timers run late on a busy host: measured 90-1200 ms for 40). The τ charts
// at each, the other panels at most every SLOW_MS, each only when what it shows changed, the
// health table every HEALTH_MS; nothing while the page is hidden. While no status comes, the
// SLOW_MS timer alone keeps the page current.
let chartTimer = null, lastChartDraw = -Infinity, lastSlow = -Infinity, lastHealth = -Infinity;
const changed = { status: false, pose: false, live: null, task: false };

function renderSoon() {
  const wait = lastChartDraw + FRAME_MS - performance.now();
  if (wait <= 0) {
    clearTimeout(chartTimer);
    chartTimer = null;
    render();
  } else if (chartTimer === null) {
    chartTimer = setTimeout(() => { chartTimer = null; render(); }, wait);
  }
}

function render() {
  if (document.hidden) return;
  const now = performance.now();
  lastChartDraw = now;
  drawCharts();
  if (now - lastSlow >= SLOW_MS) drawSlow(now);
}

function drawSlow(now) {
  lastSlow = now;
  showLiveness();
  const liveFlip = changed.live !== D.live;
  changed.live = D.live;
  if (changed.task) charts.task.setData([store.t, store.err, store.cond]);
  if (changed.status || liveFlip) {
    if (D.live) showStatus();
    drawTwistAndDial();
  }
  if (changed.pose || liveFlip) drawTopView();
  changed.status = changed.pose = changed.task = false;
  if (now - lastHealth >= HEALTH_MS) {
    lastHealth = now;
    showHealth();
  }
}

// the timer: only the liveness while statuses come; everything else when none does
function tick() {
  if (document.hidden) return;
  const wasLive = D.live;
  showLiveness();
  if (!D.live || wasLive !== D.live) drawSlow(performance.now());
}

function drawCharts() {
  if (!store.dirty) return;
  store.dirty = false;
  while (charts.sources.length < store.src.length) makeSourceChart(charts.sources.length);
  store.src.forEach((s, i) => {
    charts.sources[i].u.setData([store.t, s.lo, s.hi, s.tau, s.star, s.conf]);
  });
  changed.task = true;  // the task chart follows at the slower rate
  if (store.src.length) { D.tauDraws.push(performance.now()); D.tauDrawCount += 1; }
  if (D.tauDraws.length > 1000) D.tauDraws.splice(0, 500);
}

// ---------------------------------------------------------------- readouts
function showStatus() {
  const st = store.lastStatus;
  if (!st) return;
  const stateEl = $("state");
  setText(stateEl, st.state);
  setClass(stateEl, `badge state live-value ${st.state}`);
  setText($("reason"), st.reason && st.reason !== "none" ? st.reason : "");
  const silentS = (performance.now() - store.lastStatusRx) / 1000;
  setText($("in-state"), `for ${(st.in_state_s + silentS).toFixed(1)} s`);
  setText($("detail"), st.detail || "");
  if ($("detail").title !== (st.detail || "")) $("detail").title = st.detail || "";
  st.sources.forEach((v, i) => {
    const c = charts.sources[i];
    if (!c) return;
    const head = c.box;
    const track = head.querySelector(".track");
    setText(track, v.state);
    setClass(track, `track live-value ${v.state}`);
    setText(head.querySelector(".conf"), fmt(v.confidence, 2));
    setText(head.querySelector(".tau"), fmt(v.tau_us, 1, " µs"));
    setText(head.querySelector(".std"), fmt(v.std_us, 2, " µs"));
    setText(head.querySelector(".star"), fmt(st.tau_star_us[i], 1, " µs"));
    setText(head.querySelector(".ident"), st.identifying === i ? "being identified (plays alone)" : "");
    head.classList.toggle("identifying-now", st.identifying === i);
  });
}

// a text node is written only when its text changes: each write costs a layout and a paint
function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
function setClass(el, name) { if (el.className !== name) el.className = name; }
const htmlWritten = new WeakMap();
function setHtml(el, html) { if (htmlWritten.get(el) !== html) { htmlWritten.set(el, html); el.innerHTML = html; } }

function showLiveness() {
  const now = performance.now();
  const silentS = (now - store.lastStatusRx) / 1000;
  const live = silentS <= SILENCE_S;
  const flipped = live !== D.live;
  D.live = live;
  if (flipped) document.body.classList.toggle("nodata", !live);
  if (!live) {
    setText($("nodata"), isFinite(silentS) ? `no data for ${silentS.toFixed(0)} s` : "no data");
  }
  const st = store.lastStatus;
  if (!live && flipped) {
    $("in-state").textContent = "";
    for (const el of document.querySelectorAll(".live-value")) {
      if (!el.classList.contains("state")) el.textContent = "—";
    }
    for (const el of document.querySelectorAll(".track")) el.className = "track live-value";
    $("state").textContent = st ? `${st.state} (last seen)` : "—";
    $("twist-values").textContent = "—";
  }
  const poseAge = (now - store.poseRx) / 1000;
  setText($("pose-age"), store.pose ? (poseAge > SILENCE_S ? "no pose for " +
    poseAge.toFixed(0) + " s" : "mic frame, world [m]") : "no pose published");
}

// ---------------------------------------------------------------- twist arrow and dial
let twistDrawn = null;  // what the arrow and the dial show, as text

function drawTwistAndDial() {
  const tw = store.lastStatus && D.live ? store.lastStatus.twist : null;
  const shown = JSON.stringify(tw);
  if (shown === twistDrawn) return;
  twistDrawn = shown;
  drawTwist();
  drawDial();
}

function drawTwist() {
  const cv = $("twist"), ctx = cv.getContext("2d");
  const w = cv.width, h = cv.height, cx = w / 2, cy = h / 2 + 5, r = Math.min(w, h) / 2 - 14;
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = "#d1d5db"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(cx - r, cy); ctx.lineTo(cx + r, cy);
  ctx.moveTo(cx, cy - r); ctx.lineTo(cx, cy + r); ctx.stroke();
  ctx.fillStyle = "#6b7280"; ctx.font = "11px sans-serif";
  ctx.fillText(`x (${MAX_TWIST.linear} m/s)`, cx + 4, cy - r + 10); ctx.fillText("y", cx - r + 2, cy - 4);
  const tw = store.lastStatus && D.live ? store.lastStatus.twist : null;
  if (!tw || tw.linear_x === null) return;
  // base frame: x forward drawn up, y left drawn left
  const ex = -tw.linear_y / MAX_TWIST.linear * r, ey = -tw.linear_x / MAX_TWIST.linear * r;
  const len = Math.hypot(ex, ey);
  ctx.strokeStyle = "#2563eb"; ctx.fillStyle = "#2563eb"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx + ex, cy + ey); ctx.stroke();
  if (len > 4) {
    const a = Math.atan2(ey, ex);
    ctx.beginPath(); ctx.moveTo(cx + ex, cy + ey);
    ctx.lineTo(cx + ex - 9 * Math.cos(a - 0.4), cy + ey - 9 * Math.sin(a - 0.4));
    ctx.lineTo(cx + ex - 9 * Math.cos(a + 0.4), cy + ey - 9 * Math.sin(a + 0.4));
    ctx.closePath(); ctx.fill();
  }
}

function drawDial() {
  const cv = $("dial"), ctx = cv.getContext("2d");
  const w = cv.width, h = cv.height, cx = w / 2, cy = h - 30, r = Math.min(w / 2, h) - 24;
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = "#d1d5db"; ctx.lineWidth = 8;
  ctx.beginPath(); ctx.arc(cx, cy, r, Math.PI, 2 * Math.PI); ctx.stroke();
  ctx.fillStyle = "#6b7280"; ctx.font = "11px sans-serif"; ctx.textAlign = "center";
  ctx.fillText("ωz (rad/s), CCW +", cx, h - 6);
  ctx.fillText(`+${MAX_TWIST.angular}`, cx - r, cy + 14); ctx.fillText(`−${MAX_TWIST.angular}`, cx + r, cy + 14);
  ctx.fillText("0", cx, cy - r - 8);
  ctx.textAlign = "start";
  const tw = store.lastStatus && D.live ? store.lastStatus.twist : null;
  if (!tw || tw.angular_z === null) return;
  const f = Math.max(-1, Math.min(1, tw.angular_z / MAX_TWIST.angular));
  const a = -Math.PI / 2 - f * Math.PI / 2;   // CCW positive to the left, like the rotation
  ctx.strokeStyle = "#dc2626"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx + r * Math.cos(a), cy + r * Math.sin(a)); ctx.stroke();
  setText($("twist-values"),
    `vx ${fmt(tw.linear_x, 3)}  vy ${fmt(tw.linear_y, 3)} m/s   ωz ${fmt(tw.angular_z, 3)} rad/s`);
}

// ---------------------------------------------------------------- top view
function drawTopView() {
  const cv = $("topview"), ctx = cv.getContext("2d");
  const w = cv.width, h = cv.height;
  ctx.clearRect(0, 0, w, h);
  const sc = store.scene, pts = store.track;
  // world bounds: the room when known, else what was seen
  let xs = [], ys = [];
  if (sc && sc.room_size_m && sc.room_size_m.length === 2) { xs.push(0, sc.room_size_m[0]); ys.push(0, sc.room_size_m[1]); }
  if (sc) for (const p of sc.sources || []) { xs.push(p[0]); ys.push(p[1]); }
  if (sc && sc.home) { xs.push(sc.home.x); ys.push(sc.home.y); }
  for (const p of pts) { xs.push(p[1]); ys.push(p[2]); }
  if (!xs.length) {
    ctx.fillStyle = "#9ca3af"; ctx.font = "13px sans-serif";
    ctx.fillText("no pose, no scene known", 20, h / 2);
    return;
  }
  const pad = 0.3;
  const x0 = xs.reduce((a, b) => Math.min(a, b)) - pad, x1 = xs.reduce((a, b) => Math.max(a, b)) + pad;
  const y0 = ys.reduce((a, b) => Math.min(a, b)) - pad, y1 = ys.reduce((a, b) => Math.max(a, b)) + pad;
  const s = Math.min(w / (x1 - x0), h / (y1 - y0));
  const X = (x) => (x - x0) * s + (w - (x1 - x0) * s) / 2;
  const Y = (y) => h - ((y - y0) * s + (h - (y1 - y0) * s) / 2);
  if (sc && sc.room_size_m && sc.room_size_m.length === 2) {
    ctx.strokeStyle = "#9ca3af"; ctx.lineWidth = 2;
    ctx.strokeRect(X(0), Y(sc.room_size_m[1]), sc.room_size_m[0] * s, sc.room_size_m[1] * s);
  }
  // 1 m scale bar
  ctx.strokeStyle = "#6b7280"; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(10, h - 10); ctx.lineTo(10 + s, h - 10); ctx.stroke();
  ctx.fillStyle = "#6b7280"; ctx.font = "11px sans-serif"; ctx.fillText("1 m", 12, h - 14);
  if (sc) (sc.sources || []).forEach((p, i) => {
    ctx.fillStyle = COLORS[i % COLORS.length];
    ctx.beginPath(); ctx.arc(X(p[0]), Y(p[1]), 7, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = "#111827"; ctx.font = "bold 12px sans-serif";
    ctx.fillText(`S${i + 1}`, X(p[0]) + 9, Y(p[1]) + 4);
  });
  if (sc && sc.home) drawPose(ctx, X, Y, s, sc.home, "#059669", "home", true);
  if (pts.length > 1) {
    ctx.strokeStyle = "#2563eb"; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.moveTo(X(pts[0][1]), Y(pts[0][2]));
    for (const p of pts) ctx.lineTo(X(p[1]), Y(p[2]));
    ctx.stroke();
  }
  const livePose = store.pose && (performance.now() - store.poseRx) / 1000 <= SILENCE_S;
  if (store.pose) drawPose(ctx, X, Y, s, store.pose, livePose ? "#1d4ed8" : "#9ca3af", "mics", false);
}

function drawPose(ctx, X, Y, s, pose, color, label, dashed) {
  // the microphone pair (d = 0.2 m along x_M) and the normal y_M
  const c = Math.cos(pose.theta), sn = Math.sin(pose.theta), half = 0.1;
  ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = 3;
  ctx.setLineDash(dashed ? [4, 3] : []);
  ctx.beginPath();
  ctx.moveTo(X(pose.x - half * c), Y(pose.y - half * sn));
  ctx.lineTo(X(pose.x + half * c), Y(pose.y + half * sn));
  ctx.moveTo(X(pose.x), Y(pose.y));
  ctx.lineTo(X(pose.x - 0.15 * sn), Y(pose.y + 0.15 * c));
  ctx.stroke();
  ctx.setLineDash([]);
  ctx.font = "11px sans-serif";
  ctx.textAlign = dashed ? "right" : "left";  // the home's label left of it, the mics' right
  ctx.fillText(label, X(pose.x) + (dashed ? -10 : 10), Y(pose.y) + (dashed ? -8 : 14));
  ctx.textAlign = "left";
}

// ---------------------------------------------------------------- health
function row(name, value, cls = "") { return `<tr><td>${name}</td><td class="${cls}">${value}</td></tr>`; }
const esc = (t) => String(t).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

function showHealth() {
  // the server's counters only while its health events come (every 0.25 s): never the last ones
  const healthAgeS = (performance.now() - store.healthRx) / 1000;
  const hl = healthAgeS <= SILENCE_S ? D.health : null, st = D.live ? store.lastStatus : null;
  const lv = $("levels");
  if (st && st.rms_dbfs.length) {
    setHtml(lv, st.rms_dbfs.map((rms, i) => {
      const peak = st.peak_dbfs[i];
      const pct = (db) => Math.max(0, Math.min(100, (db + 80) / 80 * 100));
      return `<div class="level"><span>mic ${i + 1}</span><div class="bar"><div class="rms" style="width:${pct(rms)}%"></div>` +
        `<div class="peak" style="left:${pct(peak)}%"></div></div><span class="num">RMS ${fmt(rms, 1)} / peak ${fmt(peak, 1)} dBFS</span></div>`;
    }).join(""));
  } else {
    setHtml(lv, `<div class="muted">input level: —</div>`);
  }
  let html = "";
  const c = st ? st.counters : {};
  const count = (v) => v === null || v === undefined ? "—" : String(v);
  html += row("capture overflows / frames lost", `${count(c.overflows)} / ${count(c.dropped_frames)}`,
    (c.overflows || c.dropped_frames) ? "warn" : "");
  html += row("blocks dropped / device losses", `${count(c.blocks_dropped)} / ${count(c.device_losses)}`,
    (c.blocks_dropped || c.device_losses) ? "warn" : "");
  html += row("hop compute (tracker + servo)", st ? fmt(st.hop_ms, 2, " ms") : "—");
  html += row("rank / condition number", st ? `${count(st.rank)} / ${fmt(st.condition_number, 1)}` : "—");
  if (hl) {
    const b = hl.bus;
    html += row("bus session", `${esc(b.session)}; routers ${b.routers}, peers ${b.peers}`,
      b.session === "open" && (b.routers + b.peers) > 0 ? "" : "bad");
    html += row("alive on the bus", hl.alive.length ? hl.alive.map((k) => esc(k.split("/alive/")[1] || k)).join(", ") : "nothing", hl.alive.length ? "" : "warn");
    for (const [name, sc] of Object.entries(hl.streams)) {
      const age = sc.age_s === null ? "never" : `${sc.age_s.toFixed(1)} s ago`;
      html += row(`${name}: msgs/s, last`, `${sc.rate_hz.toFixed(1)} /s, ${age}`);
      if (sc.malformed) html += row(`${name}: malformed`, `${sc.malformed} (last: ${esc(sc.last_error)})`, "bad");
    }
    html += row("pages connected / events dropped", `${hl.clients} / ${hl.dropped_events}`, hl.dropped_events ? "warn" : "");
  } else {
    html += row("dashboard server", D.health ? `no word for ${healthAgeS.toFixed(0)} s` : "no word yet", "bad");
  }
  html += row("page: statuses/s, τ redraws/s, reconnects",
    `${D.statusRateHz().toFixed(1)}, ${D.tauRateHz().toFixed(1)}, ${D.reconnects}`);
  html += row("page: events it could not use", D.pageErrors ? `${D.pageErrors} (last: ${esc(D.lastPageError)})` : "0",
    D.pageErrors ? "bad" : "");
  setHtml($("health-table"), html);
}

// ---------------------------------------------------------------- events
function guarded(handler) {
  return (ev) => {
    try { handler(JSON.parse(ev.data)); } catch (err) {
      D.pageErrors += 1;
      D.lastPageError = `${ev.type}: ${err && err.message ? err.message : err}`.slice(0, 160);
    }
  };
}

let source = null;
function connect() {
  source = new EventSource("/events");
  source.onopen = () => { $("link").textContent = "connected"; $("link").className = "badge live"; };
  source.onerror = () => {
    $("link").textContent = "reconnecting"; $("link").className = "badge down";
    if (source.readyState === EventSource.CLOSED) setTimeout(connect, 1000);
    D.reconnects += 1;
  };
  // a batch of statuses (the server's, at most 20 a second): stored, then drawn once
  source.addEventListener("status", guarded((batch) => {
    store.lastStatusRx = performance.now();
    D.batches += 1;
    for (const st of batch) {
      D.statuses += 1;
      D.statusTimes.push(store.lastStatusRx);
      noteState(st);
      addStatus(st);
    }
    if (D.statusTimes.length > 1000) D.statusTimes.splice(0, 500);
    trimToWindow();
    changed.status = true;
    renderSoon();
  }));
  source.addEventListener("past", guarded((batch) => {  // at connection: the last 30 s
    for (const st of batch) {
      D.pastStatuses += 1;
      if (!store.t.length || st.t > store.t[store.t.length - 1]) addStatus(st);  // else drawn
    }
    trimToWindow();
    changed.status = true;
    renderSoon();
  }));
  source.addEventListener("scene", guarded((sc) => { store.scene = sc; changed.pose = true; }));
  source.addEventListener("pose", guarded((p) => {
    D.poses += 1;
    store.pose = p.mic_pose;
    store.poseRx = performance.now();
    const last = store.track[store.track.length - 1];
    if (!last || last[0] < p.t) store.track.push([p.t, p.mic_pose.x, p.mic_pose.y]);
    if (store.track.length > MAX_TRACK) store.track.splice(0, store.track.length - MAX_TRACK);
    changed.pose = true;
  }));
  source.addEventListener("track", guarded((pts) => {
    const last = store.track[store.track.length - 1];
    const older = last ? pts.filter((p) => p[0] < store.track[0][0]) : pts;
    store.track = older.concat(store.track).slice(-MAX_TRACK);
    changed.pose = true;
  }));
  source.addEventListener("health", guarded((h) => { D.health = h; store.healthRx = performance.now(); }));
}

// on timers and network events, not requestAnimationFrame: a busy host's compositor can hold
// frames back to a few per second
document.addEventListener("visibilitychange", () => {
  if (!document.hidden) { changed.live = null; lastSlow = -Infinity; renderSoon(); }
});

window.addEventListener("resize", () => {
  for (const c of charts.sources) c.u.setSize({ width: chartWidth(c.el), height: 150 });
  charts.task.setSize({ width: chartWidth($("task-chart")), height: 170 });
});

makeTaskChart();
connect();
setInterval(tick, SLOW_MS);
