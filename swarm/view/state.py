"""What the viewer knows of a run, built from its bus messages (live, or from a recording).

Messages are taken into a ``logs.history.History`` (the same typed, run-checked decoding as
every analysis), and every fused estimate becomes a *frame*: the step, the estimate and P,
every fused UAV's pose and next waypoint, the members with the time of their last sample,
the true error and the PCRLB when the truth is known, the rejected-input counts. The page
draws frames; a page that connects mid-run gets every frame so far (``snapshot``), then the
new ones (``take`` returns them). Pure: no I/O, no Zenoh.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from fusion.fim import Pcrlb
from logs.fault_traits import traits_of
from logs.history import History
from swarm.kernel.events import detail_of

EVENT_KEEP = 2000  # events kept for a page (the recording keeps them all)


@dataclass
class BusMessage:
    """The fields of a recorded message that History reads, for a live one."""

    topic: str
    data: bytes
    log_time: int
    publish_time: int = 0
    sequence: int = 0
    encoding: str = "json"


class RunView:
    def __init__(self, run_id: str | None):
        self.run_id = run_id
        self.history = History(run_id)
        self.frames: list[dict] = []
        self.events: list[dict] = []
        self.scenario = None
        self.truth = None
        self.last_sample: dict[int, dict] = {}  # uav -> {"t": wall s, "step": k, "seq": n}
        self.samples: dict[tuple[int, int], object] = {}  # (uav, seq) -> sample, as it comes
        self.waypoints: dict[tuple[int, int], tuple] = {}  # (step, uav) -> (x, y, heading)
        self._j_true = None
        self._seen = 0
        self.faults: dict[int, dict] = {}  # fault index -> {"entry", "start", "end"}
        self.messages = 0

    # -- input ------------------------------------------------------------------------------
    def take(self, topic: str, data: bytes, log_time_ns: int | None = None) -> list[dict]:
        """Take one bus message; returns the updates it makes for the page."""
        t = log_time_ns if log_time_ns is not None else time.time_ns()
        before = len(self.history.entries)
        self.history.add(BusMessage(topic, data, t))
        self.messages += 1
        out = []
        for e in self.history.entries[before:]:
            out += self._entry(e)
        return out

    def _entry(self, e) -> list[dict]:
        msg = e.msg
        if e.kind == "truth":
            self.truth = [float(v) for v in msg.source]
            self._load_scenario(msg.scenario)
            return [{"type": "hello", **self.header()}]
        if e.kind == "rss":
            self.samples.setdefault((msg.uav_id, msg.seq), msg)
            self.last_sample[msg.uav_id] = {"t": msg.t_wall, "step": msg.step, "seq": msg.seq,
                                            "position": list(msg.position),
                                            "heading": msg.heading}
            return []
        if e.kind == "waypoint":
            self.waypoints[(msg.step, msg.uav_id)] = (*msg.waypoint, msg.heading)
            return []
        if e.kind == "event":
            ev = {"t": e.log_time / 1e9, "step": msg.step, "sender": msg.sender,
                  "kind": msg.kind, "text": msg.text}
            self.events.append(ev)
            del self.events[:-EVENT_KEEP]
            out = [{"type": "event", **ev}]
            d = detail_of(msg) if msg.sender == "launcher" else None
            if d is not None and getattr(d, "index", None) is not None:
                out += self._fault(msg, d, e.log_time)
            return out
        if e.kind == "estimate":
            return self._estimate(msg, e.log_time)
        return []

    def _load_scenario(self, data: dict) -> None:
        from swarm.kernel.scenario import ScenarioError, from_dict

        try:
            self.scenario = from_dict(data, "recorded scenario")
        except ScenarioError:
            self.scenario = None

    def _fault(self, ev, d, t_ns: int) -> list[dict]:
        i = d.index
        f = self.faults.setdefault(i, {"index": i, "entry": getattr(d, "entry", None) or {},
                                       "targets": getattr(d, "targets", None) or [],
                                       "kind": getattr(d, "action", None), "start_step": None,
                                       "end_step": None})
        entry = f["entry"]
        step = self.frames[-1]["step"] if self.frames else 0
        if ev.kind == "fault" and f["start_step"] is None:
            # lockstep: the step it lands before (the schedule's); real time: the next one
            f["start_step"] = entry.get("step", step + 1)
            if "instant" in traits_of(d):  # a moment (an injection): no window
                f["end_step"] = f["start_step"]
        elif ev.kind == "heal":
            f["end_step"] = entry.get("until_step", step + 1)
        return [{"type": "fault", **f}]

    def _estimate(self, est, t_ns: int) -> list[dict]:
        samples = self.samples
        uavs = {}
        for ref in est.fused:
            s = samples.get((ref.uav_id, ref.seq))
            if s is None:
                continue
            wp = self.waypoints.get((est.step + 1, ref.uav_id))
            uavs[str(ref.uav_id)] = {"position": list(s.position), "heading": s.heading,
                                     "waypoint": list(wp) if wp else None}
        frame = {"type": "frame", "step": est.step, "t": t_ns / 1e9, "t_wall": est.t_wall,
                 "estimate": list(est.estimate), "P": [list(r) for r in est.P],
                 "claim_m": math.sqrt(max(est.P[0][0] + est.P[1][1], 0.0)),
                 "members": list(est.members), "uavs": uavs,
                 "rejected": dict(est.rejected), "mission_steps": est.mission_steps,
                 "last_sample": {str(j): dict(v) for j, v in self.last_sample.items()
                                 if j in est.members}}
        if self.truth is not None:
            frame["error_m"] = math.dist(est.estimate, self.truth)
            if self.scenario is not None and est.step >= 1:
                if self._j_true is None:
                    self._j_true = Pcrlb(self.scenario)
                pos = [u["position"] for u in uavs.values()]
                bound = (self._j_true.add(np.array(self.truth), np.array(pos)) if pos else
                         self._j_true.current())
                frame["pcrlb_m"] = math.sqrt(bound)
        if est.nuisance:
            frame["nuisance"] = {n: list(v) for n, v in est.nuisance.items()}
        if self.frames and self.frames[-1]["step"] == est.step:
            self.frames[-1] = frame  # a step published again (a joiner's tick): the newer one
        else:
            self.frames.append(frame)
        return [frame]

    # -- output -----------------------------------------------------------------------------
    def header(self) -> dict:
        area = None
        if self.scenario is not None:
            a = self.scenario.area
            area = {"center": list(a.center_m), "radius": a.radius_m}
        return {"run": self.run_id, "truth": self.truth, "area": area,
                "steps": self.scenario.run.steps if self.scenario is not None else None}

    def snapshot(self) -> list[dict]:
        """Everything a page that connects now needs, in order."""
        return ([{"type": "hello", **self.header()}] + list(self.frames) +
                [{"type": "event", **e} for e in self.events] +
                [{"type": "fault", **f} for f in self.faults.values()])

    def state(self) -> dict:
        """``GET /state.json``: the current picture, for scripts."""
        last = self.frames[-1] if self.frames else None
        out = {"run": self.run_id, "messages": self.messages, "step": last["step"] if last
               else None, "truth": self.truth}
        if last is not None:
            out.update(estimate=last["estimate"], P=last["P"], claim_m=last["claim_m"],
                       members={j: self.last_sample.get(int(j), {}) for j in
                                map(str, last["members"])},
                       error_m=last.get("error_m"), rejected=last["rejected"])
        return out
