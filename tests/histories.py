"""Run histories built in memory, message by message, for the checker's tests: a clean
lockstep mission computed by the real fusion engine (so that re-fusion agrees bit for bit),
which a test then edits (drop, duplicate, move, add) to break one invariant at a time."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agents.kinematics import follow
from fusion.engine import FusionEngine, Sample
from logs.checks import RunView
from logs.history import History
from logs.reader import RecordedMessage
from swarm.kernel.channel import draw_source, measure
from swarm.kernel.messages import (Estimate, Event, FusedRef, RssSample, Truth, Waypoint, flat,
                                   encode)
from swarm.kernel.scenario import from_dict

RUN = "mem"
T0 = 1_700_000_000_000_000_000  # log times in ns; one step every STEP_NS
STEP_NS = 1_000_000_000


@dataclass
class Built:
    """A history being built: messages as (topic, payload object or dict, log time)."""

    scenario: object
    items: list = field(default_factory=list)
    schedule: list | None = None

    def add(self, topic: str, msg, t: int) -> None:
        self.items.append([topic, msg, t])

    def drop(self, pred) -> int:
        before = len(self.items)
        self.items = [it for it in self.items if not pred(*it)]
        return before - len(self.items)

    def find(self, pred) -> list:
        return [it for it in self.items if pred(*it)]

    def view(self, **facts) -> RunView:
        h = History(RUN)
        for n, (topic, msg, t) in enumerate(sorted(self.items, key=lambda it: it[2])):
            data = msg if isinstance(msg, bytes) else encode(msg)
            h.add(RecordedMessage(topic, "", "json", t, t, n, data))
        from fusion.numerics import fingerprint

        facts.setdefault("numerics", (fingerprint(),))  # fused here, by this machine
        return RunView(history=h, scenario=self.scenario, schedule=self.schedule, **facts)


def key(tail: str) -> str:
    return f"swarm/{RUN}/{tail}"


def alive(j: int, up: bool) -> bytes:
    return (b'{"alive": true}' if up else b'{"alive": false}')


def mission(steps: int = 6, uavs: int = 3, seed: int = 4) -> Built:
    """A clean lockstep run: tokens, samples, estimates, waypoints, truth, as a run records."""
    sc = from_dict({"run": {"steps": steps, "seed": seed}, "uavs": {"count": uavs}}, "test")
    b = Built(sc)
    truth = draw_source(seed, sc.area)
    engine = FusionEngine(sc, "grid", "fim", seed)
    seqs = {"fusion": 0, **{j: 0 for j in range(1, uavs + 1)}}

    def seq(who):
        seqs[who] += 1
        return seqs[who]

    b.add(key("truth"), Truth(run=RUN, sender="launcher", step=0, seq=1, source=(float(truth[0]), float(truth[1])),
                              seed=seed, scenario=sc.to_dict()), T0)
    poses = {j: (p, sc.start_heading(p)) for j, p in sc.start_positions().items()}
    for j in poses:
        b.add(key(f"alive/uav/{j}"), alive(j, True), T0 + 1)
    lim = engine.limits
    for k in range(1, steps + 1):
        t = T0 + k * STEP_NS
        samples, fused = [], []
        for j, (pos, head) in poses.items():
            s = RssSample(run=RUN, sender=f"uav/{j}", step=k, seq=seq(j), uav_id=j,
                          position=(float(pos[0]), float(pos[1])), heading=float(head),
                          rss_db=float(measure(seed, j, k, truth, pos, sc.sensor_channel)))
            b.add(key(f"uav/{j}/rss"), s, t + j)
            samples.append(Sample(j, tuple(pos), head, s.rss_db))
            fused.append(FusedRef(j, s.seq))
        engine.update(k, samples)
        commands = engine.plan(k, samples) if k < steps else {}
        for j, cmd in commands.items():
            b.add(key(f"uav/{j}/waypoint"),
                  Waypoint(run=RUN, sender="fusion", step=k + 1, seq=seq("fusion"), uav_id=j,
                           waypoint=cmd.waypoint, heading=cmd.heading), t + 500_000_000 + j)
            pos, head = poses[j]
            new_pos, new_head, _ = follow(pos, head, cmd.waypoint, cmd.heading, lim.step_m,
                                          lim.max_turn_rad)
            poses[j] = (new_pos, new_head)
        P = tuple(tuple(float(v) for v in row) for row in engine.covariance)
        info = tuple(tuple(float(v) for v in row) for row in engine.information)
        b.add(key("fusion/estimate"),
              Estimate(run=RUN, sender="fusion", step=k, seq=seq("fusion"),
                       estimate=tuple(float(v) for v in engine.estimate), P_flat=flat(P),
                       information_flat=flat(info), members=sorted(poses), fused=fused,
                       estimator="grid", planner="fim", mission_steps=steps), t + 600_000_000)
    return b


def event(b: Built, sender: str, kind: str, t: int, step: int = 0, **detail) -> None:
    b.add(key("event"), Event(run=RUN, sender=sender, step=step, seq=len(b.items) + 1000,
                              kind=kind, text=kind, detail=detail), t)


def step_time(k: int) -> int:
    return T0 + k * STEP_NS


def is_estimate(step: int | None = None):
    def pred(topic, msg, t):
        return topic.endswith("/fusion/estimate") and (step is None or msg.step == step)
    return pred


def distance(a, b) -> float:
    return math.dist(a, b)
