#!/usr/bin/env node
// A UAV for the swarm bench, speaking the stdio protocol v1 (docs/design/protocol.md).
// Node.js standard library only:  swarm run --uav-exec 'node examples/uav.js'
//
// The adapter owns the bus; this program only flies and measures.  It reads one JSON
// object per line on stdin and answers each `tick` with one `rss` line on stdout.
// Anything meant for a human goes to stderr (the run's log).
'use strict';
const readline = require('readline');

let sc = null;           // the scenario, whole
let id = 0;              // this UAV's id
let seed = 0;            // the run's seed
let source = null;       // the true source position (a simulated sensor needs it)
let pose = null;         // {x, y, h}: where the UAV is now
let waypoints = {};      // step -> {waypoint, heading}: the orders not flown yet
let answered = 0;        // the last step answered (a tick is answered once)

const log = (msg) => process.stderr.write(`uav.js ${id}: ${msg}\n`);
const send = (obj) => process.stdout.write(JSON.stringify(obj) + '\n');

// Wrap an angle to (-pi, pi].
function wrap(a) {
  while (a > Math.PI) a -= 2 * Math.PI;
  while (a <= -Math.PI) a += 2 * Math.PI;
  return a;
}

// The sensors' channel: [truth] over [channel] (a key absent or null in [truth] is as in
// [channel]).
function sensorChannel() {
  const ch = Object.assign({}, sc.channel);
  for (const [k, v] of Object.entries(sc.truth || {})) if (v !== null && v !== undefined) ch[k] = v;
  return ch;
}

// A small deterministic PRNG (mulberry32), seeded per (run seed, UAV, step): the same run
// gives the same noise, also for a UAV restarted halfway.
function mulberry32(a) {
  return function () {
    a = (a + 0x6D2B79F5) | 0;
    let t = Math.imul(a ^ (a >>> 15), 1 | a);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}
function gaussian(step) {
  const s = (Number(BigInt.asUintN(32, BigInt(Math.trunc(seed)))) * 2654435761 + id * 40503 + step * 97) >>> 0;
  const rnd = mulberry32(s);
  const u1 = 1 - rnd(), u2 = rnd();            // u1 in (0, 1]: log(u1) is finite
  return Math.sqrt(-2 * Math.log(u1)) * Math.cos(2 * Math.PI * u2);
}

// RSS in dB at (x, y): Pt - PL(d0) - 10 lambda log10(d / d0) + eta, d at least d0.
function measure(step) {
  const ch = sensorChannel();
  const d = Math.max(Math.hypot(pose.x - source[0], pose.y - source[1]), ch.d0_m);
  const mean = ch.pt_dbm - ch.pl0_db - 10 * ch.path_loss_exponent * Math.log10(d / ch.d0_m);
  return mean + ch.sigma_db * gaussian(step);
}

// Fly one step towards the order for this step (or loiter without one).
function fly(order) {
  const u = sc.uavs;
  const stepM = u.speed_mps * u.period_s;
  const maxTurn = (u.max_turn_deg * Math.PI) / 180;
  if (!order) {                                  // no waypoint: loiter (turn left, fly a step)
    pose.h = wrap(pose.h + maxTurn);
  } else {
    const [wx, wy] = order.waypoint;
    const turn = wrap(order.heading - pose.h);
    const aheadX = pose.x + stepM * Math.cos(order.heading);
    const aheadY = pose.y + stepM * Math.sin(order.heading);
    // Feasible: the turn within the limit (with room for rounding) and the waypoint one step
    // ahead along the commanded heading (to a millimetre per metre flown).
    const feasible = Math.abs(turn) <= maxTurn + 1e-9 && Math.hypot(wx - aheadX, wy - aheadY) <= 1e-3 * stepM;
    if (feasible) {                              // flown exactly
      pose = { x: wx, y: wy, h: wrap(order.heading) };
      return;
    }
    // Infeasible: turn as far as allowed towards the waypoint, then fly one step.
    const want = wrap(Math.atan2(wy - pose.y, wx - pose.x) - pose.h);
    pose.h = wrap(pose.h + Math.max(-maxTurn, Math.min(maxTurn, want)));
    log(`step ${order.step}: infeasible waypoint, clipped`);
  }
  pose.x += stepM * Math.cos(pose.h);
  pose.y += stepM * Math.sin(pose.h);
}

function onMessage(m) {
  switch (m.type) {
    case 'init':
      sc = m.scenario; id = m.uav_id; seed = m.seed; source = m.source;
      pose = { x: m.position[0], y: m.position[1], h: m.heading };
      break;
    case 'waypoint':
      waypoints[m.step] = m;
      break;
    case 'tick': {
      const k = m.step;
      if (k <= answered) { log(`tick ${k} again: ignored`); break; }
      // Step 1 is measured at the start pose, without flying; every later step flies first
      // (after a restart too: init's pose is where the fusion last saw us).
      if (k > 1) fly(waypoints[k]);
      for (const s of Object.keys(waypoints)) if (Number(s) <= k) delete waypoints[s];
      answered = k;
      send({ type: 'rss', step: k, position: [pose.x, pose.y], heading: pose.h, rss_db: measure(k) });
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
rl.on('close', () => process.exit(0));           // the adapter is gone: nothing more to do
