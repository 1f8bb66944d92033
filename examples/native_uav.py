#!/usr/bin/env python3
"""A native UAV for the swarm bench, written from docs/design/protocol.md only (by a
helper session that did not read the tool's source; examples/native_uav_v1.py is the same
for protocol v1, ticking on the estimate).

It joins the Zenoh bus itself: spec from SWARM_SPEC, per-UAV ticks on
swarm/R/uav/J/waypoint and swarm/R/uav/J/tick (protocol "v2": no estimate
subscription), its own journal, a history queryable, term fencing, bye, SIGTERM,
and real time.
"""
import collections
import json
import math
import os
import queue
import random
import signal
import sys
import threading
import time

import zenoh

WAIT_COMMANDED_S = 5.0      # "the built-in waits up to 5 s"
QUERY_TIMEOUT_S = 3.0
GAP_WAIT_S = 5.0            # a word known to be sent (`since`) but not here yet


def enc(obj):
    """The encoding we publish with (and re-encode history samples with)."""
    return json.dumps(obj, separators=(",", ":"))


def wrap(a):
    """An angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


class Uav:
    def __init__(self, spec):
        self.spec = spec
        self.run = spec["run_id"]
        self.uid = int(spec["uav_id"])
        self.me = "uav/%d" % self.uid
        sc = spec["scenario"]
        self.sc = sc
        u = sc.get("uavs", {})
        self.L = float(u["speed_mps"]) * float(u["period_s"])
        self.period = float(u["period_s"])
        self.tmax = math.radians(float(u["max_turn_deg"]))
        self.steps = int(spec.get("steps") or sc.get("run", {}).get("steps") or 0)
        self.seed = int(spec.get("seed") or sc.get("run", {}).get("seed") or 0)
        ch = dict(sc.get("channel", {}))
        ch.update({k: v for k, v in (sc.get("truth") or {}).items() if v is not None})
        self.ch = ch
        area = sc.get("area", {})
        centre = area.get("center_m") or [0.0, 0.0]
        start = spec.get("start")
        if start is None:
            starts = u.get("starts_m") or []
            if len(starts) >= self.uid:
                start = starts[self.uid - 1]
            else:  # the lattice rule is not on the protocol page: a guess
                start = [centre[0] + 1000.0 * self.uid, centre[1]]
        heading = spec.get("heading")
        if heading is None:
            heading = math.atan2(centre[1] - start[1], centre[0] - start[0])
        src = spec.get("source")
        if src is None:  # "the source of the scenario's seed": not specified; a guess
            src = list(centre)
        self.start = (float(start[0]), float(start[1]), float(heading))
        self.source = (float(src[0]), float(src[1]))
        t = spec.get("time") or {}
        self.realtime = bool(t.get("realtime", False))
        self.speed = float(t.get("speed", 1.0) or 1.0)
        self.journal_path = spec.get("journal") or os.environ.get("SWARM_JOURNAL")
        self.clock_file = spec.get("clock_file") or os.environ.get("SWARM_CLOCK_FILE")

        self.k = "swarm/%s" % self.run
        self.key_rss = "%s/uav/%d/rss" % (self.k, self.uid)
        self.key_wp = "%s/uav/%d/waypoint" % (self.k, self.uid)
        self.key_tick = "%s/uav/%d/tick" % (self.k, self.uid)
        self.key_hist = "%s/uav/%d/history" % (self.k, self.uid)
        self.key_alive = "%s/alive/uav/%d" % (self.k, self.uid)
        self.key_event = "%s/event" % self.k

        self.lock = threading.RLock()
        self.seq = 0
        self.samples = []        # dicts, as published
        self.events = []         # JSON texts, as published
        self.fused = {}          # "k" -> seq
        self.last_fusion_seq = 0
        self.max_term = 0
        self.last_measured = 0
        self.pose = self.start
        self.pose_step = 0       # the step the pose is for
        self.rejected = 0
        self.lives = 0
        self.waypoints = {}      # step -> message
        self.q = queue.Queue()
        self.pending = collections.deque()
        self.stop = False
        self.t0_wall = 0.0
        self.jf = None
        self.rng = None
        self.parent = int(os.environ.get("SWARM_PARENT_PID") or 0)

    # ----- clock -----
    def offset(self):
        if not self.clock_file:
            return 0.0
        try:
            with open(self.clock_file) as f:
                text = f.read().strip()
        except OSError:
            return 0.0
        if not text:
            return 0.0
        try:
            return float(text)
        except ValueError:
            try:
                v = json.loads(text)
                if isinstance(v, dict):
                    v = v.get("offset_s", v.get("offset", 0.0))
                return float(v)
            except (ValueError, TypeError):
                return 0.0

    def now(self):
        return time.time() + self.offset()

    def log(self, *a):
        print("native-uav %d:" % self.uid, *a, file=sys.stderr, flush=True)

    # ----- journal -----
    def load_journal(self):
        if not self.journal_path:
            return
        try:
            with open(self.journal_path) as f:
                lines = f.read().splitlines()
        except OSError:
            lines = []
        for line in lines:
            try:
                r = json.loads(line)
            except ValueError:
                continue  # a torn last line after a kill
            t = r.get("t")
            if t == "pub":
                obj = json.loads(r["text"])
                self.seq = max(self.seq, int(obj.get("seq", 0)))
                if r["key"].endswith("/rss"):
                    self.samples.append(obj)
                    if obj["step"] >= self.last_measured:
                        self.last_measured = obj["step"]
                        self.pose = (obj["position"][0], obj["position"][1], obj["heading"])
                        self.pose_step = obj["step"]
                else:
                    self.events.append(r["text"])
            elif t == "fused":
                self.fused[str(r["step"])] = int(r["seq"])
            elif t == "fseq":
                self.last_fusion_seq = max(self.last_fusion_seq, int(r["v"]))
            elif t == "term":
                self.max_term = max(self.max_term, int(r["v"]))
            elif t == "life":
                self.lives += 1
            elif t == "rejected":
                self.rejected = int(r["v"])
        if self.journal_path:
            d = os.path.dirname(self.journal_path)
            if d:
                os.makedirs(d, exist_ok=True)
            self.jf = open(self.journal_path, "a")

    def jwrite(self, rec):
        if self.jf is None:
            return
        self.jf.write(json.dumps(rec, separators=(",", ":")) + "\n")
        self.jf.flush()
        os.fsync(self.jf.fileno())

    # ----- bus -----
    def open_bus(self):
        bus = self.spec.get("bus") or {}
        if bus.get("zenoh_config"):
            conf = zenoh.Config.from_file(bus["zenoh_config"])
        else:
            conf = zenoh.Config()
            conf.insert_json5("mode", json.dumps("client"))
            if bus.get("connect"):
                conf.insert_json5("connect/endpoints", json.dumps(list(bus["connect"])))
            if bus.get("listen"):
                conf.insert_json5("listen/endpoints", json.dumps(list(bus["listen"])))
        self.z = zenoh.open(conf)
        kw = dict(reliability=zenoh.Reliability.RELIABLE,
                  congestion_control=zenoh.CongestionControl.BLOCK)
        self.pub_rss = self.z.declare_publisher(self.key_rss, **kw)
        self.pub_event = self.z.declare_publisher(self.key_event, **kw)

    def query_json(self, key):
        out = []
        try:
            for reply in self.z.get(key, timeout=QUERY_TIMEOUT_S):
                ok = reply.ok
                if ok is None:
                    continue
                try:
                    out.append(json.loads(ok.payload.to_string()))
                except ValueError:
                    pass
        except Exception as e:  # noqa: BLE001
            self.log("query %s failed: %s" % (key, e))
        return out

    def recover(self):
        """seq = max(journal, fusion/poses seq, recorder max_seq) + 1; pose from poses."""
        j = str(self.uid)
        for poses in self.query_json("%s/fusion/poses" % self.k):
            p = poses.get(j) if isinstance(poses, dict) else None
            if not p:
                continue
            self.seq = max(self.seq, int(p.get("seq") or 0))
            st = int(p.get("step") or 0)
            if st > self.pose_step and p.get("position") is not None:
                self.pose = (float(p["position"][0]), float(p["position"][1]),
                             float(p["heading"]))
                self.pose_step = st
                self.log("rejoining at the fusion's pose for step %d" % st)
        for status in self.query_json("%s/recorder/status" % self.k):
            ms = status.get("max_seq") if isinstance(status, dict) else None
            if isinstance(ms, dict) and ms.get(self.me) is not None:
                self.seq = max(self.seq, int(ms[self.me]))

    def on_history(self, query):
        with self.lock:
            x, y, h = self.pose
            body = {"uav_id": self.uid, "samples": list(self.samples),
                    "events": list(self.events), "fused": dict(self.fused),
                    "last_fusion_seq": self.last_fusion_seq, "pose": [x, y, h]}
        try:
            query.reply(self.key_hist, enc(body))
        except Exception as e:  # noqa: BLE001
            self.log("history reply failed: %s" % e)

    def on_msg(self, kind):
        def cb(sample):
            self.q.put((kind, sample.payload.to_string()))
        return cb

    def publish(self, pub, key, obj):
        """obj without seq: fills seq and t_wall, puts, journals."""
        with self.lock:
            self.seq += 1
            obj["seq"] = self.seq
            text = enc(obj)
            pub.put(text)
            if key.endswith("/rss"):
                self.samples.append(json.loads(text))
            else:
                self.events.append(text)
            self.jwrite({"t": "pub", "key": key, "text": text})
        return obj["seq"]

    def event(self, kind, text, detail):
        obj = {"run": self.run, "sender": self.me, "step": self.last_measured,
               "seq": 0, "t_wall": self.now(), "kind": kind, "text": text,
               "detail": detail}
        return self.publish(self.pub_event, self.key_event, obj)

    # ----- flight and measurement -----
    def fly_to(self, n):
        """Fly one step towards the waypoint for step n (or loiter); return the term flown."""
        x, y, h = self.pose
        wp = self.waypoints.get(n)
        if wp is None:
            h2 = wrap(h + self.tmax)
            self.pose = (x + self.L * math.cos(h2), y + self.L * math.sin(h2), h2)
            self.event("loiter", "uav %d loiters for step %d (no waypoint)" % (self.uid, n),
                       {"for_step": n})
            return self.max_term
        w = wp["waypoint"]
        hc = float(wp["heading"])
        turn = wrap(hc - h)
        ax, ay = x + self.L * math.cos(hc), y + self.L * math.sin(hc)
        miss = math.hypot(ax - w[0], ay - w[1])
        if abs(turn) <= self.tmax * (1.0 + 1e-9) and miss <= 1e-3:
            self.pose = (float(w[0]), float(w[1]), hc)
        else:
            b = math.atan2(w[1] - y, w[0] - x)
            d = max(-self.tmax, min(self.tmax, wrap(b - h)))
            h2 = wrap(h + d)
            self.pose = (x + self.L * math.cos(h2), y + self.L * math.sin(h2), h2)
            reason = ("turn %.3f deg over the limit" % math.degrees(abs(turn))
                      if abs(turn) > self.tmax * (1.0 + 1e-9)
                      else "waypoint %.3f m off one step ahead" % miss)
            self.event("clip", "uav %d clipped the waypoint for step %d: %s"
                       % (self.uid, n, reason), {"reason": reason, "for_step": n})
        return int(wp.get("term", 0) or 0)

    def measure(self, n):
        if n <= self.last_measured:
            return
        if n == 1 and self.pose_step == 0:
            term = self.max_term            # step 1: at the start pose, no flight
        elif self.pose_step >= n:
            term = self.max_term            # restarted on the fusion's waypoint for n
        else:
            term = self.fly_to(n)
        x, y, h = self.pose
        ch = self.ch
        d0 = float(ch["d0_m"])
        d = max(math.hypot(x - self.source[0], y - self.source[1]), d0)
        rss = (float(ch["pt_dbm"]) - float(ch["pl0_db"])
               - 10.0 * float(ch["path_loss_exponent"]) * math.log10(d / d0)
               + self.rng.gauss(0.0, float(ch["sigma_db"])))
        obj = {"run": self.run, "sender": self.me, "step": n, "seq": 0,
               "t_wall": self.now(), "uav_id": self.uid, "position": [x, y],
               "heading": h, "rss_db": rss, "term": term}
        self.last_measured = n
        self.pose_step = n
        self.publish(self.pub_rss, self.key_rss, obj)

    # ----- incoming -----
    def digest(self, kind, text):
        """Bookkeeping of one waypoint or tick; queue the close it means."""
        try:
            m = json.loads(text)
            if m.get("run") != self.run or int(m.get("uav_id", -1)) != self.uid:
                raise ValueError("not mine")
            term = int(m.get("term", 0) or 0)
            step = int(m["step"])
        except (ValueError, KeyError, TypeError) as e:
            self.rejected += 1
            self.log("refused a %s: %s: %r" % (kind, e, text[:200]))
            return
        with self.lock:
            if term < self.max_term:
                self.rejected += 1
                self.jwrite({"t": "rejected", "v": self.rejected})
                self.log("fenced a %s of term %d (< %d)" % (kind, term, self.max_term))
                return
            if term > self.max_term:
                self.max_term = term
                self.jwrite({"t": "term", "v": term})
            fseq = int(m.get("seq", 0) or 0)
            if fseq > self.last_fusion_seq:
                self.last_fusion_seq = fseq
                self.jwrite({"t": "fseq", "v": fseq})
            if kind == "wp":
                self.waypoints[step] = m
                closed = step - 1
            else:
                closed = step
            fused_seq = int(m.get("fused_seq", 0) or 0)
            if fused_seq > 0 and self.fused.get(str(closed)) != fused_seq:
                self.fused[str(closed)] = fused_seq
                self.jwrite({"t": "fused", "step": closed, "seq": fused_seq})
            if m.get("t0_wall"):
                self.t0_wall = float(m["t0_wall"])
        ms = int(m.get("mission_steps", 0) or 0) or self.steps
        since = int(m.get("since", 0) or 0)
        self.pending.append((closed, bool(m.get("commanded", False)), ms, since))

    def pump(self, timeout):
        try:
            kind, text = self.q.get(timeout=timeout)
        except queue.Empty:
            return False
        if kind == "wake":
            return True
        self.digest(kind, text)
        return True

    def parent_gone(self):
        if not self.parent:
            return False
        try:
            os.kill(self.parent, 0)
            return False
        except ProcessLookupError:
            return True
        except PermissionError:
            return False

    # ----- the mission -----
    def lockstep(self):
        while not self.stop:
            if not self.pending:
                if not self.pump(0.5) and self.parent_gone():
                    self.log("launcher gone; leaving")
                    return
                continue
            # Zenoh orders per key, not across keys: after a pause the waypoint of
            # step k+1 may come after the tick of step k+1. Take all that queued, in
            # the order of the steps they close.
            while self.pump(0.0):
                pass
            first = min(self.pending, key=lambda c: c[0])
            if first[0] > self.last_measured > 0 and first[3] <= self.last_measured:
                # a gap (after a pause): the word of the close we wait for was sent (we
                # were a member since `since`) and is in flight on the other key
                end = time.monotonic() + GAP_WAIT_S
                while (time.monotonic() < end and not self.stop and
                       min(c[0] for c in self.pending) > self.last_measured):
                    self.pump(max(0.0, end - time.monotonic()))
            self.pending = collections.deque(sorted(self.pending, key=lambda c: c[0]))
            k, commanded, ms, _since = self.pending.popleft()
            if k >= ms > 0:
                return  # the mission's end
            n = k + 1
            if n <= self.last_measured:
                continue  # answered already (a repeated tick, or a waypoint after it)
            if commanded and n not in self.waypoints:
                deadline = time.monotonic() + WAIT_COMMANDED_S
                while n not in self.waypoints and not self.stop:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self.pump(left)
            if self.stop:
                return
            self.measure(n)

    def realtime_loop(self):
        # wait for the first tick (it carries t0_wall)
        while not self.stop and not self.pending:
            if not self.pump(0.5) and self.parent_gone():
                return
        if self.stop:
            return
        while not self.t0_wall and not self.stop:  # a waypoint came first: wait a bit
            if not self.pump(1.0):
                break
        t0 = self.t0_wall or self.now()
        dt = self.period / self.speed
        first_close = self.pending[0][0]
        n = max(self.last_measured + 1, first_close + 1,
                int(math.floor((self.now() - t0) / dt)) + 1 if self.last_measured else 1)
        while not self.stop:
            # the end: a close at mission_steps, or past the last step
            for k, _c, ms in self.pending:
                if k >= ms > 0:
                    return
            self.pending.clear()
            if self.steps and n > self.steps:
                # measured everything: wait a little for the final tick, then leave
                end = time.monotonic() + 2 * dt + 5.0
                while time.monotonic() < end and not self.stop:
                    self.pump(0.2)
                    if any(k >= ms > 0 for k, _c, ms in self.pending):
                        return
                return
            due = t0 + (n - 1) * dt
            while not self.stop:
                left = due - self.now()
                if left <= 0:
                    break
                self.pump(min(left, 0.2))
            if self.stop:
                return
            if n > self.last_measured:
                self.measure(n)
            n += 1

    def main(self):
        self.load_journal()
        self.rng = random.Random(hash((self.seed, self.uid, self.lives, os.getpid())))
        self.open_bus()
        self.recover()
        restarted = self.seq > 0 or self.lives > 0
        self.jwrite({"t": "life", "pid": os.getpid()})
        self.log("life %d: seq %d, last measured %d, pose %s (for step %d), term %d"
                 % (self.lives + 1, self.seq, self.last_measured,
                    [round(v, 3) for v in self.pose], self.pose_step, self.max_term))
        # history queryable, subscriptions, then the token
        self.qbl = self.z.declare_queryable(self.key_hist, self.on_history)
        self.sub_wp = self.z.declare_subscriber(self.key_wp, self.on_msg("wp"))
        self.sub_tick = self.z.declare_subscriber(self.key_tick, self.on_msg("tick"))
        self.token = self.z.liveliness().declare_token(self.key_alive)
        x, y, _h = self.pose
        self.event("join", "uav %d %s at (%.1f, %.1f)"
                   % (self.uid, "rejoins" if restarted else "joins", x, y),
                   {"position": [x, y]})
        try:
            if self.realtime:
                self.realtime_loop()
            else:
                self.lockstep()
        finally:
            self.leave()

    def leave(self):
        try:
            sent = self.seq + 1
            self.event("bye", "uav %d leaves: %d messages sent" % (self.uid, sent),
                       {"sent": sent, "rejected": self.rejected})
            for _ in self.z.get("%s/recorder/flush" % self.k, timeout=5.0):
                pass
        except Exception as e:  # noqa: BLE001
            self.log("leaving: %s" % e)
        try:
            self.token.undeclare()
        except Exception:  # noqa: BLE001
            pass
        try:
            self.z.close()
        except Exception:  # noqa: BLE001
            pass
        if self.jf:
            self.jf.close()
        self.log("bye after step %d, seq %d" % (self.last_measured, self.seq))


def main():
    path = os.environ.get("SWARM_SPEC")
    if not path:
        print("native_uav: SWARM_SPEC is not set", file=sys.stderr)
        return 2
    with open(path) as f:
        spec = json.load(f)
    uav = Uav(spec)

    def on_term(signum, _frame):
        uav.stop = True
        uav.q.put(("wake", ""))

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    uav.main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
