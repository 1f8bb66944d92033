"""A UAV's state machine, free of I/O except through its ``publish``: its pose and heading,
its simulated RSS sensor (noise a pure function of seed, J, step), what it accepts of
waypoints and estimates (terms fence a deposed leader's orders), and what it keeps for a
restarted fusion or a recorder that missed something (its history).

The service loop around it is ``agents.uav``; a body in another program is
``agents.stdio_uav``.
"""

from __future__ import annotations

import math
import time

import msgspec

from agents.clock import Clock
from agents.kinematics import follow, loiter
from swarm.kernel.channel import draw_source, noise_series, rss_mean
from swarm.kernel.events import detail_for
from swarm.kernel.keys import Keys
from swarm.kernel.messages import Event, RssSample, Sender, Tick, Waypoint, decode, encode


class UavAgent:
    """The UAV's state machine, free of I/O except through ``publish``."""

    def __init__(self, scenario, run_id: str, uav_id: int, publish, start=None, heading=None):
        self.sc = scenario
        self.run = run_id
        self.id = uav_id
        self.publish = publish  # publish(kind, message)
        self.keys = Keys(run_id)
        self.me = Sender(run_id, f"uav/{uav_id}")
        self.truth = draw_source(scenario.run.seed, scenario.area)
        self.sensor_ch = scenario.sensor_channel  # [truth] on [channel]: what it measures with
        self.noise = ()  # the mission's noise series, drawn at the first measurement
        pos = start if start is not None else scenario.start_positions().get(uav_id)
        if pos is None:
            from swarm.kernel.scenario import start_position

            pos = start_position(scenario, uav_id)
        self.pos = (float(pos[0]), float(pos[1]))
        self.heading = float(heading) if heading is not None else scenario.start_heading(self.pos)
        self.command: Waypoint | None = None
        self.clock = Clock()
        self.step = 0  # last step measured
        self.rejected = 0
        # What a restarted fusion needs to resume exactly: our samples, and which were fused.
        self.samples: list[RssSample] = []
        self.events: list[Event] = []
        self.fused: dict[int, int] = {}  # step -> seq of our sample fused at that step
        self.last_fusion_seq = 0
        self.term = 0  # the highest leader term seen: orders of an older one are fenced off
        self.flown_term = 0  # the term of the waypoint flown to the pose now

    # -- outgoing ---------------------------------------------------------------------------
    def event(self, kind: str, text: str, **detail) -> None:
        ev = Event(run=self.run, sender=self.me.sender, step=self.step, seq=self.me.next(),
                   t_wall=time.time(), kind=kind, text=text, detail=detail_for(kind, **detail))
        self.events.append(ev)  # kept, like the samples, for a recorder that missed them
        self.publish("event", ev)

    def measure(self, step: int) -> float:
        """The sensor's reading here at ``step`` (eq. 3; noise a pure function of seed, id,
        step: ``swarm.kernel.channel.measure``'s very numbers)."""
        ch = self.sensor_ch
        mean = rss_mean(self.truth, self.pos, ch.pt_dbm, ch.pl0_db, ch.d0_m,
                        ch.path_loss_exponent)
        return float(mean) + self.noise_at(step)

    def noise_at(self, step: int) -> float:
        """The noise of ``step`` from the mission's series, drawn once (the stream is read in
        step order, so a longer draw begins with the shorter one: drawing it again every
        step cost ~30 us, half of a UAV's own work a step)."""
        if step < 1:
            raise ValueError(f"steps count from 1, not {step}")
        if step > len(self.noise):
            self.noise = noise_series(self.sc.run.seed, self.id,
                                      max(step, self.sc.run.steps, 2 * len(self.noise)),
                                      self.sensor_ch.sigma_db)
        return float(self.noise[step - 1])

    def continue_from(self, last_seq: int, earlier: list) -> None:
        """A new life goes on after every sequence number an earlier one used (from the
        fusion, the recorder, its journal): (uav, seq) names one message over the run."""
        self.me.seq = max([last_seq, *(m.seq for m in earlier)])

    def measure_and_publish(self, step: int) -> None:
        self.step = step
        z = self.measure(step)
        sample = RssSample(run=self.run, sender=self.me.sender, step=step, seq=self.me.next(),
                           t_wall=self.clock.now(), uav_id=self.id, position=self.pos,
                           heading=self.heading, rss_db=z, term=self.flown_term)
        self.samples.append(sample)
        self.publish("rss", sample)

    def history(self) -> bytes:
        """Reply to ``uav/J/history``: our samples and which steps fused them."""
        return msgspec.json.encode({"uav_id": self.id, "samples": self.samples,
                                    "events": [encode(e).decode() for e in self.events],
                                    "fused": {str(k): v for k, v in self.fused.items()},
                                    "last_fusion_seq": self.last_fusion_seq,
                                    "pose": [*self.pos, self.heading]})

    # -- incoming ---------------------------------------------------------------------------
    def reject(self, kind: str, text: str) -> None:
        """Count a rejected input; report it (the first 50, then every 100th)."""
        self.rejected += 1
        if self.rejected <= 50 or self.rejected % 100 == 0:
            self.event("reject", f"uav {self.id}: {text}"[:300], reason=kind,
                       count=self.rejected)

    def from_fusion(self, payload: bytes, cls, what: str):
        """A ``cls`` message for us from the fusion (decoded), or None: refused and counted."""
        try:
            msg = decode(payload, cls)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            self.reject("malformed", f"malformed {what}: {exc}")
            return None
        if msg.uav_id != self.id or msg.run != self.run or msg.sender != "fusion":
            self.reject("invalid", f"{what} rejected (sender {msg.sender!r}, uav {msg.uav_id})")
            return None
        return msg

    def admits(self, what: str, term: int) -> bool:
        """The fence: nothing of a term older than the newest seen (a deposed leader's)."""
        if term < self.term:
            self.reject("fenced", f"{what} of term {term} after term {self.term}: an old "
                                  "leader's word, not applied")
            return False
        self.term = term
        return True

    def on_waypoint(self, payload: bytes) -> Waypoint | None:
        """The fusion's order for a step, kept as ``command``; in lockstep also the tick of
        the step before (its ``fused_seq`` says which of our samples it fused). None:
        refused, or nothing new (an older copy, an older term's for the same step)."""
        wp = self.from_fusion(payload, Waypoint, "waypoint")
        if wp is None:
            return None
        if not (math.isfinite(wp.heading) and all(math.isfinite(v) for v in wp.waypoint)):
            self.reject("invalid", f"waypoint rejected (not finite: {wp.waypoint})")
            return None
        if not self.admits("waypoint", wp.term):
            return None
        if wp.step <= self.step:
            return None  # for a step already flown: a resumed fusion's copy of what it sent
        if self.command is not None and self.command.step == wp.step and \
                self.command.term > wp.term:
            return None
        self.command = wp
        self.heard(wp.step - 1, wp.fused_seq, wp.seq)
        return wp

    def on_tick(self, payload: bytes) -> Tick | None:
        """The fusion's word that a step closed with no waypoint for us, or None."""
        tick = self.from_fusion(payload, Tick, "tick")
        if tick is None or not self.admits("tick", tick.term):
            return None
        self.heard(tick.step, tick.fused_seq, tick.seq)
        return tick

    def heard(self, step: int, fused_seq: int, fusion_seq: int) -> None:
        """What a restarted fusion asks of our history: our sample it fused at ``step``."""
        if fused_seq:
            self.fused[step] = fused_seq
        self.last_fusion_seq = max(self.last_fusion_seq, fusion_seq)

    def finish(self) -> None:
        """The mission is over (a body in another program is told so here)."""

    def close(self) -> None:
        """Whatever way the UAV ends: nothing of it may outlive it (a program: killed)."""

    def advance_to(self, step: int) -> None:
        """Fly to the pose of ``step``: the command for that step if there is one, else loiter."""
        u = self.sc.uavs
        step_m, turn = u.step_m, math.radians(u.max_turn_deg)
        cmd = self.command
        if cmd is not None and cmd.step == step:
            self.flown_term = cmd.term
            self.pos, self.heading, problem = follow(self.pos, self.heading, cmd.waypoint,
                                                     cmd.heading, step_m, turn)
            if problem:
                self.event("clip", f"uav {self.id}: command for step {step} clipped: {problem}",
                           reason=problem, for_step=step)
        else:
            self.pos, self.heading = loiter(self.pos, self.heading, step_m, turn)
            self.event("loiter", f"uav {self.id}: no command for step {step}, loitering",
                       for_step=step)
        self.command = None
