// swarm view: the page. Everything it shows comes over /ws from the viewer, which sends the
// whole history first (a page opened mid-run gets every step so far), then what is new.
"use strict";

const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                "#bcbd22", "#17becf"];
const S = { hello: {}, frames: [], events: [], faults: {}, mode: "live", status: "",
            cursor: 0, follow: true, playing: false, clockOffset: 0 };
const $ = (id) => document.getElementById(id);
let chart = null;

// -- the feed ---------------------------------------------------------------------------------
function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "reset") { reset(); return; }
    if (msg.server_time) S.clockOffset = msg.server_time - Date.now() / 1000;
    for (const item of msg.items || []) apply(item);
    render();
  };
  ws.onclose = () => { setStatus("connection to the viewer lost: retrying…");
                       setTimeout(connect, 1000); };
}

function reset() {
  S.frames = []; S.events = []; S.faults = {}; S.hello = {};
}

function apply(item) {
  switch (item.type) {
    case "mode": S.mode = item.mode; break;
    case "status": S.status = item.text; break;
    case "hello": S.hello = item; break;
    case "frame": {
      const last = S.frames[S.frames.length - 1];
      if (last && last.step === item.step) S.frames[S.frames.length - 1] = item;
      else S.frames.push(item);
      break;
    }
    case "event": S.events.push(item); if (S.events.length > 2000) S.events.shift(); break;
    case "fault": S.faults[item.index] = item; break;
  }
}

function setStatus(text) { $("status").textContent = text; }

// -- what is shown ------------------------------------------------------------------------------
function current() {
  if (!S.frames.length) return -1;
  if (S.follow) S.cursor = S.frames.length - 1;
  return Math.min(S.cursor, S.frames.length - 1);
}

// How long each update takes to draw, layout included (read back by swarm bench --only
// scale in headless Chromium: the page with a thousand UAVs must stay responsive).
const RENDER_MS = [];
function render() {
  const t0 = performance.now();
  draw();
  void document.body.offsetHeight;  // (forces the layout the update caused, to be counted)
  RENDER_MS.push(performance.now() - t0);
  if (RENDER_MS.length > 200) RENDER_MS.shift();
}

function renderStats() {
  const sorted = [...RENDER_MS].sort((a, b) => a - b);
  const q = (p) => sorted.length ? sorted[Math.min(sorted.length - 1,
                                                   Math.floor(p * sorted.length))] : null;
  return { count: sorted.length, median_ms: q(0.5), p95_ms: q(0.95), max_ms: q(1) };
}
window.renderStats = renderStats;

function draw() {
  $("run").textContent = S.hello.run || "-";
  $("mode").textContent = S.mode === "recording" ? "recording" : (S.follow ? "live" : "paused");
  $("live").hidden = S.mode === "recording";  // a recording has no newest step to follow
  setStatus(S.status);
  const i = current();
  const slider = $("slider");
  slider.max = Math.max(S.frames.length, 1);
  slider.value = i + 1;
  $("steps").textContent = S.hello.steps ?? "?";
  if (i < 0) { drawMap(-1); return; }
  const f = S.frames[i];
  $("step").textContent = f.step;
  $("uav-count").textContent = f.members.length;
  $("error").textContent = f.error_m !== undefined ? `${f.error_m.toFixed(1)} m` : "unknown";
  $("claim").textContent = `${f.claim_m.toFixed(1)} m`;
  drawMap(i);
  drawMembers(i);
  drawRejected(f);
  drawFaults(f);
  drawEvents(f);
  drawChart(i);
}

// -- the map ------------------------------------------------------------------------------------
function ellipse(P, sigmas) {
  // eigen decomposition of a symmetric 2x2: the 2-sigma ellipse's axes
  const a = P[0][0], b = P[0][1], d = P[1][1];
  const tr = (a + d) / 2, det = Math.sqrt(Math.max(((a - d) / 2) ** 2 + b * b, 0));
  const l1 = Math.max(tr + det, 0), l2 = Math.max(tr - det, 0);
  const angle = Math.abs(b) > 1e-12 ? Math.atan2(l1 - a, b) : (a >= d ? 0 : Math.PI / 2);
  return { rx: sigmas * Math.sqrt(l1), ry: sigmas * Math.sqrt(l2), angle };
}

function trails(i) {
  const out = {};
  for (let k = 0; k <= i; k++) {
    for (const [j, u] of Object.entries(S.frames[k].uavs)) (out[j] ||= []).push(u.position);
  }
  return out;
}

function bounds(i, tr) {
  const f = S.frames[i], fit = $("fit").value, pts = [];
  const area = S.hello.area;
  if (fit === "area" && area) {
    const [cx, cy] = area.center, r = area.radius;
    pts.push([cx - r, cy - r], [cx + r, cy + r]);
  }
  if (fit !== "estimate") for (const t of Object.values(tr)) pts.push(...t);
  if (f) {
    const e = ellipse(f.P, 2), r = Math.max(e.rx, e.ry, 20) * 1.6;
    pts.push([f.estimate[0] - r, f.estimate[1] - r], [f.estimate[0] + r, f.estimate[1] + r]);
  }
  if (!pts.length) return [-7000, -7000, 7000, 7000];
  const xs = pts.map(p => p[0]), ys = pts.map(p => p[1]);
  return [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)];
}

function drawMap(i) {
  const c = $("map"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (i < 0) {
    g.fillStyle = "#7b8794"; g.font = "16px system-ui";
    g.fillText(S.status || "waiting for the run…", 20, 40);
    return;
  }
  const f = S.frames[i], tr = trails(i);
  let [x0, y0, x1, y1] = bounds(i, tr);
  const pad = 30, w = c.width - 2 * pad, h = c.height - 2 * pad;
  const scale = Math.min(w / Math.max(x1 - x0, 1), h / Math.max(y1 - y0, 1));
  const ox = pad + (w - scale * (x1 - x0)) / 2, oy = pad + (h - scale * (y1 - y0)) / 2;
  const X = (x) => ox + (x - x0) * scale, Y = (y) => c.height - (oy + (y - y0) * scale);
  const area = S.hello.area;
  if (area) {  // the search disc
    g.strokeStyle = "#cbd2d9"; g.setLineDash([6, 4]); g.beginPath();
    g.arc(X(area.center[0]), Y(area.center[1]), area.radius * scale, 0, 2 * Math.PI);
    g.stroke(); g.setLineDash([]);
  }
  g.fillStyle = "#52606d"; g.font = "11px system-ui";  // scale bar
  const bar = niceLength(120 / scale);
  g.fillRect(pad, c.height - 14, bar * scale, 3);
  g.fillText(bar >= 1000 ? `${bar / 1000} km` : `${bar} m`, pad, c.height - 18);
  if (Object.keys(tr).length > MEMBER_ROWS) drawCrowd(g, f, tr, X, Y);
  else drawEach(g, f, tr, X, Y);
  const e = ellipse(f.P, 2);  // the estimate and its 2-sigma ellipse, never below 2 px
  g.strokeStyle = "#111"; g.lineWidth = 2; g.beginPath();
  g.ellipse(X(f.estimate[0]), Y(f.estimate[1]), Math.max(e.rx * scale, 2),
            Math.max(e.ry * scale, 2), -e.angle, 0, 2 * Math.PI);
  g.stroke();
  g.fillStyle = "#111"; g.beginPath();
  g.arc(X(f.estimate[0]), Y(f.estimate[1]), 2.5, 0, 2 * Math.PI); g.fill();
  if (S.hello.truth) {  // the true source
    const [tx, ty] = [X(S.hello.truth[0]), Y(S.hello.truth[1])];
    g.strokeStyle = "#d62728"; g.lineWidth = 2; g.beginPath();
    g.moveTo(tx - 6, ty - 6); g.lineTo(tx + 6, ty + 6); g.moveTo(tx - 6, ty + 6);
    g.lineTo(tx + 6, ty - 6); g.stroke();
  }
}

function drawEach(g, f, tr, X, Y) {  // each UAV: trail, next waypoint, heading, label
  for (const [j, pts] of Object.entries(tr)) {
    const col = COLORS[(j - 1) % COLORS.length];
    g.strokeStyle = col; g.lineWidth = 1.5; g.beginPath();
    pts.forEach((p, k) => k ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1])));
    g.stroke();
    const u = f.uavs[j];
    if (!u) continue;
    const [px, py] = [X(u.position[0]), Y(u.position[1])];
    if (u.waypoint) {  // next waypoint, dashed
      g.setLineDash([3, 3]); g.beginPath(); g.moveTo(px, py);
      g.lineTo(X(u.waypoint[0]), Y(u.waypoint[1])); g.stroke(); g.setLineDash([]);
      g.beginPath(); g.arc(X(u.waypoint[0]), Y(u.waypoint[1]), 3, 0, 2 * Math.PI); g.stroke();
    }
    g.save(); g.translate(px, py); g.rotate(-u.heading);  // heading: a triangle
    g.fillStyle = col; g.beginPath(); g.moveTo(10, 0); g.lineTo(-6, 6); g.lineTo(-6, -6);
    g.closePath(); g.fill(); g.restore();
    g.fillStyle = "#1f2933"; g.fillText(`UAV ${j}`, px + 8, py - 8);
  }
}

function drawCrowd(g, f, tr, X, Y) {
  // Past MEMBER_ROWS UAVs labels and waypoints are clutter, and a stroke per UAV costs:
  // one path per colour for the trails, one for the headings (small triangles).
  const byColour = {};
  for (const j of Object.keys(tr)) (byColour[(j - 1) % COLORS.length] ||= []).push(j);
  for (const [c, ids] of Object.entries(byColour)) {
    g.strokeStyle = COLORS[c]; g.fillStyle = COLORS[c]; g.lineWidth = 1; g.beginPath();
    for (const j of ids)
      tr[j].forEach((p, k) => k ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1])));
    g.stroke();
    g.beginPath();
    for (const j of ids) {
      const u = f.uavs[j];
      if (!u) continue;
      const px = X(u.position[0]), py = Y(u.position[1]), h = -u.heading;
      const pt = (r, a) => [px + r * Math.cos(h + a), py + r * Math.sin(h + a)];
      const [a, b, d] = [pt(6, 0), pt(4, 2.4), pt(4, -2.4)];
      g.moveTo(...a); g.lineTo(...b); g.lineTo(...d); g.closePath();
    }
    g.fill();
  }
}

function niceLength(m) {
  const p = 10 ** Math.floor(Math.log10(Math.max(m, 1e-3)));
  return [1, 2, 5, 10].map(k => k * p).find(v => v >= m) || m;
}

// -- tables and lists ---------------------------------------------------------------------------
// A table row per UAV, the stale ones first, at most MEMBER_ROWS of them: a thousand rows
// cost 190 ms an update and nobody reads them (the map shows every UAV).
const MEMBER_ROWS = 50;
function drawMembers(i) {
  const f = S.frames[i], tr = trails(i), body = $("members").tBodies[0];
  const now = S.mode === "recording" ? f.t_wall : Date.now() / 1000 + S.clockOffset;
  const age = (j) => f.last_sample[j] ? Math.max(now - f.last_sample[j].t, 0) : null;
  const stale = (j) => age(j) === null || age(j) > 5;
  let shown = f.members;
  if (shown.length > MEMBER_ROWS)
    shown = [...shown.filter(stale), ...shown.filter((j) => !stale(j))].slice(0, MEMBER_ROWS);
  const rows = shown.map((j) => {
    const u = f.uavs[j], a = age(j), row = document.createElement("tr");
    row.dataset.uav = j; row.dataset.trail = (tr[j] || []).length;
    row.innerHTML = `<td style="color:${COLORS[(j - 1) % COLORS.length]}">● ${j}</td>` +
      `<td>${u ? u.position.map(v => v.toFixed(0)).join(", ") : "-"}</td>` +
      `<td>${u ? (((u.heading * 180 / Math.PI) % 360 + 360) % 360).toFixed(0) + "°" : "-"}</td>` +
      `<td class="${a !== null && a > 5 ? "stale" : ""}">` +
      `${a === null ? "never" : a.toFixed(1) + " s ago"}</td>` +
      `<td>${(tr[j] || []).length}</td>`;
    return row;
  });
  if (f.members.length > shown.length) {
    const more = document.createElement("tr");
    more.className = "more";
    more.innerHTML = `<td colspan="5">… and ${f.members.length - shown.length} more ` +
      `(the stale first, then by id)</td>`;
    rows.push(more);
  }
  body.replaceChildren(...rows);
}

function drawRejected(f) {
  const r = Object.entries(f.rejected || {});
  $("rejected").textContent = r.length ? r.map(([k, v]) => `${k} ${v}`).join(" · ") : "none";
}

function drawFaults(f) {
  const list = Object.values(S.faults);
  const ul = $("faults");
  if (!list.length) { ul.innerHTML = '<li class="none">none</li>'; return; }
  ul.replaceChildren(...list.map((x) => {
    const li = document.createElement("li");
    const open = x.end_step === null || x.end_step > f.step;
    li.className = open && x.start_step <= f.step ? "open" : "";
    li.dataset.index = x.index;
    li.textContent = `${x.index}: ${x.kind} ${x.targets.join(",")} steps ${x.start_step ?? "?"}` +
      `–${x.end_step ?? "…"}`;
    return li;
  }));
}

function drawEvents(f) {
  const shown = S.events.filter(e => e.t <= f.t + 0.5 && e.kind !== "loiter").slice(-80);  // the newest
  $("events").replaceChildren(...shown.reverse().map((e) => {
    const li = document.createElement("li");
    li.className = ["reject", "fault", "leave", "late", "clip"].includes(e.kind) ? "warn" :
      (e.kind === "fault-failed" ? "bad" : "");
    li.textContent = `[${e.step}] ${e.sender} ${e.kind}: ${e.text}`;
    return li;
  }));
}

// -- the chart (uPlot, vendored) ----------------------------------------------------------------
function faultBands(u) {
  const g = u.ctx, top = u.bbox.top, height = u.bbox.height;
  g.save(); g.fillStyle = "rgba(214, 39, 40, 0.10)";
  for (const x of Object.values(S.faults)) {
    if (x.start_step === null) continue;
    const end = x.end_step ?? (S.frames.length ? S.frames[S.frames.length - 1].step : x.start_step);
    const a = u.valToPos(x.start_step - 0.5, "x", true), b = u.valToPos(end + 0.5, "x", true);
    g.fillRect(a, top, Math.max(b - a, 2), height);
  }
  g.restore();
}

function drawChart(i) {
  const steps = S.frames.map(f => f.step);
  const pick = (k) => S.frames.map(f => (f[k] === undefined ? null : Math.max(f[k], 1e-3)));
  const data = [steps, pick("error_m"), pick("claim_m"), pick("pcrlb_m")];
  if (!chart) {
    chart = new uPlot({
      width: Math.max($("right").clientWidth - 20, 400), height: 260,
      scales: { x: { time: false }, y: { distr: 3 } },
      cursor: { y: false },  // the step's vertical line only (the legend gives its values)
      axes: [{ label: "step" }, { label: "m", size: 60 }],
      series: [{ label: "step" },
               { label: "true error", stroke: "#d62728", width: 2 },
               { label: "sqrt(tr P)", stroke: "#1f77b4", width: 2 },
               { label: "PCRLB", stroke: "#333", dash: [4, 4], width: 1.5 }],
      hooks: { drawClear: [faultBands] },
    }, data, $("chart"));
  } else {
    chart.setData(data);
  }
  chart.setCursor({ left: chart.valToPos(S.frames[i].step, "x"), top: 10 });
}

// -- controls ------------------------------------------------------------------------------------
$("slider").oninput = (e) => { S.follow = false; S.cursor = Number(e.target.value) - 1; render(); };
$("live").onclick = () => { S.follow = true; S.playing = false; render(); };
$("fit").onchange = () => render();
$("play").onclick = () => {
  S.playing = !S.playing;
  $("play").textContent = S.playing ? "⏸" : "▶";
  if (S.playing) { S.follow = false; if (S.cursor >= S.frames.length - 1) S.cursor = 0; }
};
let playAcc = 0;  // playback: 5 x speed steps per second
setInterval(() => {
  if (!S.playing || !S.frames.length) return;
  playAcc += Number($("speed").value);
  while (playAcc >= 1 && S.cursor < S.frames.length - 1) { S.cursor += 1; playAcc -= 1; }
  if (S.cursor >= S.frames.length - 1) { S.playing = false; $("play").textContent = "▶"; }
  render();
}, 200);
setInterval(() => { if (S.mode === "live" && S.frames.length) render(); }, 1000);  // ages
connect();
