#!/usr/bin/env node
// A fusion for the swarm bench, speaking the stdio protocol v1 (docs/design/protocol.md).
// Node.js standard library only:  swarm run --fusion-exec 'node examples/fusion.js'
//
// Estimator: least squares over a grid covering the search disc (coarse, then refined
// around the best cell), on every sample so far.  Information: the Fisher information of
// the RSS model at the estimate, summed over the samples, plus the prior's.  Planner: each
// member heads for the estimate, its turn clamped to the limit, one step ahead, avoiding
// headings that break the inter-UAV distance limits.
'use strict';
const readline = require('readline');

let sc = null;           // the scenario, whole
let samples = [];        // every sample fused so far: {x, y, z}
let pending = [];        // samples given since the last close: {uav_id, seq, x, y, z}
let poses = {};          // uav_id -> {step, x, y, h}: the latest pose each UAV reported
let estimate = null;     // [x, y]

const log = (msg) => process.stderr.write(`fusion.js: ${msg}\n`);
const send = (obj) => process.stdout.write(JSON.stringify(obj) + '\n');
const wrap = (a) => Math.atan2(Math.sin(a), Math.cos(a));

// The estimator's model is [channel] (the fusion does not know [truth]).
function meanRss(x, y, px, py) {
  const ch = sc.channel;
  const d = Math.max(Math.hypot(x - px, y - py), ch.d0_m);
  return ch.pt_dbm - ch.pl0_db - 10 * ch.path_loss_exponent * Math.log10(d / ch.d0_m);
}

function cost(x, y) {
  let c = 0;
  for (const s of samples) { const r = s.z - meanRss(x, y, s.x, s.y); c += r * r; }
  return c;
}

// Least squares on an n x n grid of half-width `half` around (cx, cy), inside the disc.
function gridSearch(cx, cy, half, n) {
  const [ax, ay] = sc.area.center_m, R = sc.area.radius_m;
  let best = null, bestCost = Infinity;
  for (let i = 0; i < n; i++) {
    for (let j = 0; j < n; j++) {
      const x = cx - half + (2 * half * i) / (n - 1), y = cy - half + (2 * half * j) / (n - 1);
      if (Math.hypot(x - ax, y - ay) > R) continue;
      const c = cost(x, y);
      if (c < bestCost) { bestCost = c; best = [x, y]; }
    }
  }
  return best || [cx, cy];
}

function estimateSource() {
  const [ax, ay] = sc.area.center_m, R = sc.area.radius_m;
  if (samples.length === 0) return [ax, ay];
  let half = R, n = 61, e = gridSearch(ax, ay, half, n);
  for (let r = 0; r < 3; r++) {                  // refine: a finer grid around the best cell
    half = (4 * half) / (n - 1); n = 21;
    e = gridSearch(e[0], e[1], half, n);
  }
  return e;
}

// Fisher information of the RSS model at (x, y): the prior's (a uniform disc of radius R
// has covariance R^2 / 4) plus, per sample, g g^T / sigma^2, g the gradient of the mean.
function information(x, y) {
  const ch = sc.channel, R = sc.area.radius_m;
  let a = 4 / (R * R), b = 0, c = 4 / (R * R);
  const k = (10 * ch.path_loss_exponent) / Math.LN10;
  for (const s of samples) {
    const dx = x - s.x, dy = y - s.y, d2 = Math.max(dx * dx + dy * dy, ch.d0_m * ch.d0_m);
    const gx = (-k * dx) / d2, gy = (-k * dy) / d2;
    const w = 1 / (ch.sigma_db * ch.sigma_db);
    a += w * gx * gx; b += w * gx * gy; c += w * gy * gy;
  }
  return [[a, b], [b, c]];
}

// One waypoint per member for step k + 1.
function plan(step, members) {
  const u = sc.uavs;
  const stepM = u.speed_mps * u.period_s, maxTurn = (u.max_turn_deg * Math.PI) / 180;
  const planned = [];                            // waypoints already given this step
  const keepsDistance = (p) => planned.every((q) => {
    const d = Math.hypot(p[0] - q[0], p[1] - q[1]);
    return d >= u.r_min_m && d <= u.r_max_m;
  });
  for (const id of members) {
    const p = poses[id];
    if (!p) {
      // Never heard: we do not know where it is.  An order it cannot fly is clipped by
      // the UAV, which is the best we can do.
      log(`uav ${id} never heard: waypoint at the estimate`);
      send({ type: 'waypoint', uav_id: id, step: step + 1, waypoint: estimate, heading: 0 });
      continue;
    }
    // The heading towards the estimate, clamped to the turn limit; if its waypoint breaks
    // a distance limit, the nearest allowed heading that does not.
    const want = wrap(Math.atan2(estimate[1] - p.y, estimate[0] - p.x) - p.h);
    const turn0 = Math.max(-maxTurn, Math.min(maxTurn, want));
    const turns = [turn0];
    for (let i = 0; i <= 8; i++) turns.push(-maxTurn + (2 * maxTurn * i) / 8);
    turns.sort((t1, t2) => Math.abs(t1 - turn0) - Math.abs(t2 - turn0));
    let choice = null;
    for (const t of turns) {
      const h = wrap(p.h + t), w = [p.x + stepM * Math.cos(h), p.y + stepM * Math.sin(h)];
      if (choice === null) choice = { h, w };    // the fallback: the clamped heading
      if (keepsDistance(w)) { choice = { h, w }; break; }
    }
    planned.push(choice.w);
    send({ type: 'waypoint', uav_id: id, step: step + 1, waypoint: choice.w, heading: choice.h });
  }
}

function onMessage(m) {
  switch (m.type) {
    case 'init':
      sc = m.scenario;
      estimate = sc.area.center_m.slice();
      break;
    case 'rss': {
      const [x, y] = m.position;
      pending.push({ uav_id: m.uav_id, seq: m.seq, x, y, z: m.rss_db });
      const last = poses[m.uav_id];
      if (!last || m.step >= last.step) poses[m.uav_id] = { step: m.step, x, y, h: m.heading };
      break;
    }
    case 'close': {
      // Fuse what was given for this step (each sample once), then estimate on all of them.
      for (const s of pending) samples.push(s);
      const fused = pending.map((s) => ({ uav_id: s.uav_id, seq: s.seq }));
      pending = [];
      estimate = estimateSource();
      send({ type: 'estimate', step: m.step, estimate, information: information(...estimate), fused });
      plan(m.step, m.members);
      break;
    }
    case 'stop':
      process.exit(0);
    default:
      log(`unknown message ${m.type}: ignored`);
  }
}

const rl = readline.createInterface({ input: process.stdin });
rl.on('line', (line) => { if (line.trim()) onMessage(JSON.parse(line)); });
rl.on('close', () => process.exit(0));
