"""A native UAV of protocol v1 (it ticks on the fusion's estimate, still served): it joins
the bus itself (docs/design/protocol.md, "The native protocol"), with nothing but the
`zenoh` package and the standard library. examples/native_uav.py is today's protocol (its
own waypoint or tick, O(1) in N).

    swarm run --uav-exec 'native:python3 examples/native_uav_v1.py'

Implemented: identity and sequence numbers (continued after a restart, from its journal),
the token, step 1 at the start pose, lockstep ticks and real time, waypoints (feasible flown
exactly, infeasible clipped, none: loiter) with their terms, the events join, loiter, clip
and bye, recorder/flush before leaving, fusion/poses on a restart, a journal, and the
history queryable; with --secure the spec's zenoh_config (TLS, its certificate) is all it
needs.  Left out: the real-time clock fault's `clock_file` (the page does not say what is in
it), so a `clock` fault does not move this UAV's clock.
"""
import json, math, os, queue, random, signal, sys, threading, time

import zenoh

spec = json.load(open(os.environ["SWARM_SPEC"]))
sc, J, RUN = spec["scenario"], spec["uav_id"], spec["run_id"]
P, ME = f"swarm/{RUN}", f"uav/{J}"
U = sc["uavs"]
STEP_M, MAX_TURN = U["speed_mps"] * U["period_s"], math.radians(U["max_turn_deg"])
CH = {**sc["channel"], **{k: v for k, v in sc.get("truth", {}).items() if v is not None}}
SEED = sc["run"]["seed"]
JOURNAL = spec.get("journal") or os.environ.get("SWARM_JOURNAL")
lock = threading.RLock()                    # the history queryable reads what main writes
state = {"seq": 0, "samples": [], "events": [], "fused": {}, "last_fusion_seq": 0}
estimates, waypoints, wp_ready = queue.Queue(), {}, threading.Condition()


def log(msg):
    print(f"native_uav {J}: {msg}", file=sys.stderr, flush=True)


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def rss(x, y, step):
    """Pt - PL(d0) - 10 lambda log10(d / d0) + eta: the sensors' channel, [truth] over [channel]."""
    d = max(math.hypot(x - spec["source"][0], y - spec["source"][1]), CH["d0_m"])
    eta = random.Random(f"{SEED}:{J}:{step}").gauss(0.0, CH["sigma_db"])  # same run, same noise
    return CH["pt_dbm"] - CH["pl0_db"] - 10 * CH["path_loss_exponent"] * math.log10(d / CH["d0_m"]) + eta


def journal(entry):
    if JOURNAL:
        with open(JOURNAL, "a") as f:
            f.write(json.dumps(entry) + "\n")


def publish(pub, key, body):
    """Every message: run, sender, seq (one counter for all), t_wall; kept in the journal."""
    with lock:
        state["seq"] += 1
        msg = {"run": RUN, "sender": ME, "seq": state["seq"], "t_wall": time.time(), **body}
        (state["samples"] if key.endswith("/rss") else state["events"]).append(msg)
        journal({"key": key, "msg": msg})   # first: a kill after the put must not reuse a seq
    pub.put(json.dumps(msg))


def event(kind, text, step, detail=None):
    publish(event_pub, f"{P}/event", {"step": step, "kind": kind, "text": text, "detail": detail or {}})


def on_estimate(sample):
    estimates.put(json.loads(sample.payload.to_bytes()))


def on_waypoint(sample):
    w = json.loads(sample.payload.to_bytes())
    with wp_ready:
        waypoints[w["step"]] = w
        wp_ready.notify_all()


def on_history(query):
    with lock:
        body = {"uav_id": J, "samples": state["samples"], "fused": state["fused"],
                "events": [json.dumps(e) for e in state["events"]],
                "last_fusion_seq": state["last_fusion_seq"], "pose": [pose[0], pose[1], pose[2]]}
    query.reply(f"{P}/uav/{J}/history", json.dumps(body))


def fly(k, max_term):
    """Fly one step towards the waypoint for step k; return the term of the order flown."""
    global pose
    x, y, h = pose
    with wp_ready:
        w = waypoints.pop(k, None)
        for s in [s for s in waypoints if s < k]:
            del waypoints[s]
    if w is not None and w.get("term", 0) < max_term:
        w = None                            # a deposed leader's order
    if w is None:
        event("loiter", f"uav {J}: no command for step {k}, loitering", k - 1, {"for_step": k})
        h = wrap(h + MAX_TURN)
    else:
        wx, wy = w["waypoint"]
        ahead = (x + STEP_M * math.cos(w["heading"]), y + STEP_M * math.sin(w["heading"]))
        if abs(wrap(w["heading"] - h)) <= MAX_TURN + 1e-9 and math.dist((wx, wy), ahead) <= 1e-3 * STEP_M:
            pose = (wx, wy, wrap(w["heading"]))   # feasible: flown exactly
            return w.get("term", 0)
        turn = max(-MAX_TURN, min(MAX_TURN, wrap(math.atan2(wy - y, wx - x) - h)))
        h = wrap(h + turn)
        event("clip", f"uav {J}: infeasible waypoint for step {k}, clipped", k - 1, {"for_step": k})
    pose = (x + STEP_M * math.cos(h), y + STEP_M * math.sin(h), h)
    return max_term if w is None else w.get("term", 0)


def measure(k, term):
    publish(rss_pub, f"{P}/uav/{J}/rss", {"step": k, "uav_id": J, "position": [pose[0], pose[1]],
                                          "heading": pose[2], "rss_db": rss(pose[0], pose[1], k), "term": term})


def restore():
    """A restarted UAV: seq, samples and events from its journal; its pose from the fusion."""
    global pose
    if not JOURNAL or not os.path.exists(JOURNAL):
        return 0
    last_step = 0
    for line in open(JOURNAL):
        e = json.loads(line)
        if "fused" in e:
            state["fused"].update(e["fused"])
            continue
        m = e["msg"]
        state["seq"] = max(state["seq"], m["seq"])
        if e["key"].endswith("/rss"):
            state["samples"].append(m)
            last_step, pose = m["step"], (m["position"][0], m["position"][1], m["heading"])
        else:
            state["events"].append(m)
    for reply in session.get(f"{P}/fusion/poses", timeout=5):
        if reply.ok:
            me = json.loads(reply.ok.payload.to_bytes()).get(str(J))
            if me:
                pose = (me["position"][0], me["position"][1], me["heading"])
    log(f"restarted after step {last_step}, seq {state['seq']}, at {pose}")
    return last_step


def leave(step):
    """bye (counting itself), then wait for the recorder to have it all, then go."""
    event("bye", f"uav {J} done at step {step}", step, {"sent": state["seq"] + 1})
    for _ in session.get(f"{P}/recorder/flush", timeout=10):
        pass
    token.undeclare()
    session.close()
    sys.exit(0)


def next_tick(last_step):
    """Lockstep: the newest estimate (of the leader's term) is the tick of its step + 1."""
    global max_term
    while True:
        batch = [estimates.get()]
        while not estimates.empty():        # after a pause: the newest of those queued counts
            batch.append(estimates.get_nowait())
        tick = None
        for est in batch:
            if est.get("term", 0) < max_term:
                continue                    # a deposed leader's
            max_term = est.get("term", 0)
            with lock:
                state["last_fusion_seq"] = max(state["last_fusion_seq"], est["seq"])
                for f in est["fused"]:
                    if f["uav_id"] == J:
                        state["fused"][str(est["step"])] = f["seq"]
                        journal({"fused": {str(est["step"]): f["seq"]}})
            if tick is None or est["step"] >= tick["step"]:
                tick = est
        if tick is None:
            continue
        if tick["step"] >= (tick.get("mission_steps") or MISSION):
            return tick, None               # the mission is over
        if J in tick["members"] and tick["step"] + 1 > last_step:
            return tick, tick["step"] + 1   # (not listed yet: the fusion repeats the tick)


# Join: subscribe before the token, so the tick the fusion repeats for us is not missed.
if spec["bus"].get("zenoh_config"):
    conf = zenoh.Config.from_file(spec["bus"]["zenoh_config"])
else:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps(spec["bus"]["connect"]))
    conf.insert_json5("scouting/multicast/enabled", "false")   # this run's router only
session = zenoh.open(conf)
qos = dict(reliability=zenoh.Reliability.RELIABLE, congestion_control=zenoh.CongestionControl.BLOCK)
rss_pub = session.declare_publisher(f"{P}/uav/{J}/rss", **qos)
event_pub = session.declare_publisher(f"{P}/event", **qos)
cx, cy = sc["area"]["center_m"]
start = spec.get("start") or U["starts_m"][J - 1]
heading = spec["heading"] if spec.get("heading") is not None else math.atan2(cy - start[1], cx - start[0])
pose, max_term, MISSION = (start[0], start[1], heading), 0, sc["run"]["steps"]
subs = [session.declare_subscriber(f"{P}/fusion/estimate", on_estimate),
        session.declare_subscriber(f"{P}/uav/{J}/waypoint", on_waypoint),
        session.declare_queryable(f"{P}/uav/{J}/history", on_history)]
last_step = restore()
token = session.liveliness().declare_token(f"{P}/alive/uav/{J}")
event("join", f"uav {J} up at ({pose[0]:.1f}, {pose[1]:.1f})", 0, {"position": [pose[0], pose[1]]})
signal.signal(signal.SIGTERM, lambda *_: leave(last_step))   # a `stop` fault: a clean exit

tm = spec.get("time") or {}
if tm.get("realtime"):
    # Real time: step k at t0_wall + (k - 1) T / speed, whatever the fusion did.
    t0 = None
    while not t0:
        t0 = estimates.get().get("t0_wall")
    period = U["period_s"] / (tm.get("speed") or 1.0)
    k = last_step + 1
    while t0 + (k - 1) * period < time.time() - period:
        k += 1                              # back from a fault: the steps missed are gone
    while k <= MISSION:
        time.sleep(max(0.0, t0 + (k - 1) * period - time.time()))
        measure(k, fly(k, max_term) if k > 1 else max_term)  # step 1: the start pose
        last_step, k = k, k + 1
    leave(last_step)

while True:
    est, k = next_tick(last_step)
    if k is None:
        leave(last_step)
    term = max_term
    if k > 1:
        # Our sample fused: a waypoint is on its way (Zenoh orders per key, not across keys).
        mine = any(f["uav_id"] == J for f in est["fused"])
        with wp_ready:
            wp_ready.wait_for(lambda: k in waypoints, timeout=5.0 if mine else 0.5)
        term = fly(k, max_term)
    measure(k, term)
    last_step = k
