"""``swarm fusion``: gathers each step's RSS samples, estimates, plans, publishes waypoints.

Membership comes from liveliness tokens ``alive/uav/*``: a UAV may join or leave at any
step and the planner works for whoever is alive. A step closes when every member has sent
its sample or when the deadline passes (a silent or paused UAV only delays the step). It
publishes, in this order, the waypoints for step k+1, a tick for every member without one
(``fusion.ticks``: a UAV's tick is its own waypoint or tick, O(1) in N) and then the
estimate of step k. The fusion never subscribes to ``truth``.
"""

from __future__ import annotations

import math
import time

import msgspec
import numpy as np

from fusion.barrier import Barrier
from fusion.engine import FusionEngine, Sample
from fusion.gate import SampleGate
from fusion.intake import Intake
from fusion.recovery import Recovery
from fusion.ticks import Ticks
from swarm.kernel.bus import JSON, Inbox, asked_uav, reliable_publisher
from swarm.kernel.events import detail_for
from swarm.kernel.journal import LineJournal
from swarm.kernel.message_faults import Filter, from_entries
from swarm.kernel.keys import Keys
from swarm.kernel.messages import (Control, Estimate, Event, FusedRef, Sender, Waypoint, encode,
                                   flat)
from swarm.kernel.timemode import time_mode


REPEAT_TICK_S = 2.0  # lockstep: a step still missing samples after this publishes its tick again
BARRIER_TIMEOUT_S = 120.0  # a barrier the scheduler never resumes is left after this


class FusionService:
    """The loop's state; Zenoh objects are passed in, so tests can drive it with a real bus.
    Made of three components, each with its own state: ``intake`` (members, samples through
    the gate), ``barrier`` (the scheduler's barriers) and ``recovery`` (a resumed fusion's
    way back). A planted bug's variant (``fusion.mutants``) may name its own ``intake_class``."""

    intake_class = Intake

    def __init__(self, session, spec, scenario, engine=None):
        """``spec``: the fusion's ``swarm.kernel.specs.FusionSpec``; ``scenario``: its
        scenario, parsed; ``engine``: what estimates and plans (default: the built-in
        ``FusionEngine`` of the spec's estimator and planner; a program in another language:
        ``StdioEngine``)."""
        run_id = spec.run_id
        self.session = session
        self.sc = scenario
        self.keys = Keys(run_id)
        self.run = run_id
        self.me = Sender(run_id, "fusion")
        self.engine = engine or FusionEngine(scenario, spec.estimator, spec.planner,
                                             scenario.run.seed)
        if engine is not None:
            engine.members_of = lambda: sorted(self.intake.members)
        self.inbox = Inbox()
        self.deadline_s = spec.deadline_s
        t = spec.time
        self.mode = time_mode(t.realtime, scenario.uavs.period_s, t.speed, t.pace_s)
        self.converge_m = spec.converge_m
        self.last_estimate = None  # the latest estimate published (or, a standby, heard)
        self.steps = scenario.run.steps
        self.waypoint_pubs = {}
        self.pub_estimate = reliable_publisher(session, self.keys.estimate)
        self.pub_event = reliable_publisher(session, self.keys.event)
        self.t0 = time.time()
        self.step = 0
        self.step_started = 0.0
        self.inbox.on_query = self.answer
        # Steps before which the fault scheduler gets the bus to itself (lockstep faults land
        # exactly between two steps): announced on control, waited for until resumed.
        self.barrier = Barrier(spec.barrier_steps, BARRIER_TIMEOUT_S, say=self.say_barrier,
                               wait=self.wait_one, members=lambda: self.intake.members,
                               event=self.event)
        # the message faults: applied by the intake, to samples as they come in
        faults = Filter(from_entries(list(spec.message_faults), scenario.uavs.count,
                                     scenario.run.steps), scenario.run.seed)
        self.intake = self.intake_class(run_id, SampleGate(run_id, scenario.uavs.step_m),
                                        faults, next_step=lambda: self.step + 1,
                                        event=self.event, joined=self.joined,
                                        resumed=self.barrier.resume)
        self.recovery = Recovery(self)
        self.ticks = Ticks(self)
        self.pub_control = reliable_publisher(session, self.keys.control) \
            if self.barrier.steps else None
        self.published: list[tuple[str, str]] = []  # everything it sent: (key, JSON text)
        self.journal = LineJournal(spec.journal)  # ... and on disk (or $SWARM_JOURNAL), for
        # its next life
        # replicas (fusion.replica): the leader's term on every order, the check that its
        # lease still holds before each publish, and a standby's silence
        self.term = 0
        self.fence = None
        self.standby = False
        self.last_batch: list = []  # the samples fused at self.step (re-planned on resume)
        self.last_fused: list = []
        self.fused_total = 0  # samples fused over the steps (its metrics)
        self.silent_members: list[int] = []  # members without a sample this step (the fence)

    def fresh_state(self) -> None:
        """Back to the prior, before step 1 (a standby catching up re-fuses every step): a new
        engine of the same estimator and planner, a new gate."""
        e = self.engine
        self.engine = FusionEngine(self.sc, e.estimator_name, e.planner_name,
                                   self.sc.run.seed)
        self.intake.gate = SampleGate(self.run, self.sc.uavs.step_m)
        self.step = 0

    # -- publishing -------------------------------------------------------------------------
    def publish(self, publisher, key: str, data: bytes) -> None:
        """Journaled first (what is on the bus is on file, also when a kill comes between),
        then put, then kept for the history query. A standby publishes nothing; a leader
        whose lease may have run out neither (``Fenced``)."""
        self.publish_all([(publisher, key, data)])

    def publish_all(self, messages: list) -> None:
        """``publish`` for many (publisher, key, data), all or none: journaled in one write
        before the first put (a thousand lines flushed one by one: 3.3 ms here, 0.4 at once)."""
        if self.standby:
            self.me.seq -= len(messages)  # their numbers were taken just before: given back
            return
        if self.fence is not None and not self.fence():
            from fusion.replica import Fenced

            raise Fenced(f"term {self.term}: the lease was not renewed in time")
        self.put_on_file(messages)

    def put_on_file(self, messages: list) -> None:
        """(publisher, key, data) journaled in one write, put, and kept for the history
        query, in that order (a standby's own word goes this way too, with no fence)."""
        self.journal.append_all([(key, data) for _pub, key, data in messages])
        for publisher, key, data in messages:
            publisher.put(data)
            self.published.append((key, data.decode()))

    def event(self, kind: str, text: str, **detail) -> None:
        data = encode(Event(run=self.run, sender="fusion", step=self.step, seq=self.me.next(),
                            t_wall=time.time(), kind=kind, text=text,
                            detail=detail_for(kind, **detail)))
        self.publish(self.pub_event, self.keys.event, data)

    def waypoint_publisher(self, uav_id: int):
        """UAV ``uav_id``'s waypoint publisher, declared when the UAV joins: a thousand
        declared at once at step 1 held step 2 up by ~5 s (measured at N = 1000)."""
        pub = self.waypoint_pubs.get(uav_id)
        if pub is None:
            pub = self.waypoint_pubs[uav_id] = reliable_publisher(self.session,
                                                                   self.keys.waypoint(uav_id))
        return pub

    def joined(self, uav_id: int) -> None:
        """A new member: its waypoint publisher, and its first tick."""
        self.waypoint_publisher(uav_id)
        self.ticks.joined(uav_id)
        if self.last_estimate is not None and not self.barrier.holding:
            # the last close's tick, to the joiner, so it sends its sample for the step
            # being gathered now instead of waiting out the deadline
            self.repeat_tick([uav_id])

    def say_barrier(self, step: int) -> None:
        """"Barrier before ``step``", to the scheduler."""
        self.publish(self.pub_control, self.keys.control, encode(Control(
            run=self.run, sender="fusion", step=self.step, seq=self.me.next(),
            t_wall=time.time(), action="barrier", at_step=step)))

    def wait_one(self, step: int, timeout: float) -> None:
        """What the bus brings within ``timeout`` (one item at most), samples into ``step``'s."""
        item = self.inbox.get(timeout)
        if item is not None:
            self.intake.handle(item, self.intake.early_for(step))

    def publish_estimate(self, fused, final: bool = False) -> None:
        """This step's estimate, after a tick to each member the close's waypoints left out
        (``ticks.closed``; before step 1, every member)."""
        mission_steps = self.step if final else self.steps
        e = self.engine
        P = e.covariance
        info = e.information
        msg = Estimate(run=self.run, sender="fusion", step=self.step, seq=self.me.next(),
                       t_wall=time.time(), estimate=tuple(float(v) for v in e.estimate),
                       P_flat=flat(P), information_flat=flat(info),
                       members=sorted(self.intake.members), fused=fused,
                       estimator=e.estimator_name, planner=e.planner_name,
                       rejected=dict(self.intake.gate.counts),
                       mission_steps=mission_steps, t0_wall=self.t0,
                       nuisance=e.nuisance() if self.step else {}, term=self.term)
        ticks = self.ticks.to_uncommanded()
        self.publish_all([*ticks, (self.pub_estimate, self.keys.estimate, encode(msg))])
        self.last_estimate = msg

    # -- incoming ---------------------------------------------------------------------------
    def repeat_tick(self, uav_ids) -> None:
        """The last close's tick again to ``uav_ids``, and the last estimate (same content,
        new seq and members: a UAV of protocol v1 ticks on it)."""
        ticks = self.ticks.to(uav_ids)
        data = encode(msgspec.structs.replace(
            self.last_estimate, seq=self.me.next(), t_wall=time.time(),
            members=sorted(self.intake.members), term=self.term))
        self.publish_all([*ticks, (self.pub_estimate, self.keys.estimate, data)])

    def answer(self, asked) -> None:
        """``fusion/poses``: last known pose of every UAV, so that a restarted one rejoins
        there; ``fusion/estimate``: the latest estimate, for any Zenoh tool's ``get``.
        ``asked`` is (the key of the queryable that got it, the query): a wildcard get
        reaches each of them with the same key expression."""
        import json

        key, query = asked
        if key == self.keys.estimate:
            if self.last_estimate is not None and not self.barrier.holding:
                query.reply(self.keys.estimate, encode(self.last_estimate), encoding=JSON)
            return
        if key == self.keys.fusion_history:
            query.reply(self.keys.fusion_history, msgspec.json.encode(
                {"messages": self.published}), encoding=JSON)
            return
        gate, poses = self.intake.gate, self.intake.poses
        # ``?uav=J``: J's alone (a thousand starting UAVs each asked for every pose: O(N^2))
        only = asked_uav(query)
        which = poses if only is None else ({only: poses[only]} if only in poses else {})
        query.reply(self.keys.poses, json.dumps(
            {str(j): dict(p, seq=gate.highest_seq.get(j, 0))
             for j, p in which.items()}).encode(), encoding=JSON)

    def wait_for_members(self, expect: int, timeout: float, stop=None) -> None:
        """Before step 1: wait until ``expect`` UAVs hold tokens (lockstep equals ``sim``),
        or ``stop``."""
        end = time.monotonic() + timeout
        while len(self.intake.members) < expect and time.monotonic() < end and not stop:
            self.wait_one(1, 0.1)

    def gather(self, stop) -> dict:
        """Samples of step ``self.step + 1``: every member's, or whatever came by the deadline."""
        k = self.step + 1
        intake = self.intake
        pending = intake.early.pop(k, {})
        end = self.mode.gather_end(self.t0, k, self.deadline_s)
        next_ok = self.mode.not_before(self.step_started)
        if next_ok is not None:  # demo pacing: the bus is handled meanwhile
            while not stop and time.time() < next_ok:
                item = self.inbox.get(min(0.05, max(next_ok - time.time(), 0.0)))
                if item is not None:
                    intake.handle(item, pending)
            end = max(end, next_ok + self.deadline_s)
        self.step_started = time.time()
        for item in intake.message_faults.due(k):  # what a message fault held until now
            intake.take_sample(item[1], item[2], pending)
        repeat_at = time.time() + REPEAT_TICK_S
        while not stop and time.time() < end:
            held = intake.withheld.get(k, set())
            members, excused = intake.members, intake.excused
            # (the counts first: two sets of a thousand for every sample cost 0.1 s a step)
            if self.mode.closes_when_complete and \
                    len(pending) >= len(members) - len(excused) - len(held) and \
                    members - excused - held <= set(pending):
                break  # every member's sample is in (paused or held back: not waited for)
            if self.mode.repeats_ticks and time.time() >= repeat_at and \
                    self.last_estimate is not None:
                # a member whose tick went astray (a router's subscriptions arrive after its
                # token, over a mesh that just healed) gets it again
                self.repeat_tick(sorted(members - excused - held - set(pending)))
                repeat_at = time.time() + REPEAT_TICK_S
            item = self.inbox.get(min(0.1, max(end - time.time(), 0.0)))
            if item is not None:
                intake.handle(item, pending)
        return {j: s for j, s in pending.items() if j in intake.members}

    def run_step(self, pending: dict, stop=None) -> bool:
        """Fuse, plan, publish. Returns True when the mission is over."""
        self.step += 1
        k = self.step
        samples = [Sample(s.uav_id, tuple(s.position), s.heading, s.rss_db, s.seq)
                   for s in sorted(pending.values(), key=lambda s: s.uav_id)]
        missing = self.silent_members = sorted(self.intake.members - set(pending))
        if missing:
            self.event("late", f"step {k}: no sample from uav {missing} by the deadline",
                       uavs=missing)
        self.engine.update(k, samples)
        fused = [FusedRef(s.uav_id, pending[s.uav_id].seq) for s in samples]
        fused = getattr(self.engine, "fused_refs", None) or fused  # a program says its own
        return self.publish_step(samples, fused, stop)

    def publish_step(self, samples: list, fused: list, stop=None) -> bool:
        """Plan from step ``self.step``'s samples, then publish the waypoints of the next step
        and this step's estimate (the UAVs' tick). True when the mission is over."""
        k = self.step
        self.last_batch, self.last_fused = samples, fused
        self.fused_total += len(fused)
        commands = self.planned(k, samples) if k < self.steps else {}
        if len(commands) > 1:
            self.report_infeasible(k, commands)
        converged = (self.converge_m is not None and
                     math.sqrt(max(np.trace(self.engine.covariance), 0.0)) < self.converge_m)
        final = k >= self.steps or converged
        if not final:
            self.barrier.hold_before(k + 1, stop)
        orders = []
        self.ticks.closed(fused, commands, k if final else self.steps)
        for j, cmd in commands.items():
            self.intake.poses[j] = {"position": list(cmd.waypoint), "heading": cmd.heading,
                                    "step": k + 1}
            data = encode(Waypoint(run=self.run, sender="fusion", step=k + 1,
                                   seq=self.me.next(), t_wall=time.time(), uav_id=j,
                                   waypoint=cmd.waypoint, heading=cmd.heading,
                                   term=self.term, **self.ticks.word(j)))
            orders.append((self.waypoint_publisher(j), self.keys.waypoint(j), data))
        self.publish_all(orders)
        self.publish_estimate(fused, final=final)
        if converged and k < self.steps:
            self.event("converged", f"sqrt(trace P) under {self.converge_m} m at step {k}")
        return final

    def planned(self, k: int, samples: list) -> dict:
        """The commands for step ``k + 1`` (the engine's plan)."""
        return self.engine.plan(k, samples)

    def declare_queryables(self, session) -> list:
        """What the fusion answers (poses, estimate, its history), handled on its loop."""
        return [session.declare_queryable(
            key, lambda q, key=key: self.inbox.put(("query", "", (key, q), False, None)))
            for key in (self.keys.poses, self.keys.estimate, self.keys.fusion_history)]

    def run_to_end(self, stop, done: bool = False) -> None:
        """Gather and fuse step after step until the mission is over; then say goodbye."""
        while not stop and not done:
            pending = self.gather(stop)
            if stop:
                break
            done = self.run_step(pending, stop)
        self.event("bye", f"fusion done at step {self.step}", sent=self.me.seq + 1,
                   rejected=dict(self.intake.gate.counts))

    def report_infeasible(self, k: int, commands: dict) -> None:
        """Say when the planned waypoints break a distance limit: no heading set met them all
        (the planner returned the least-violating one), so a checker knows it was not a bug."""
        from fusion.planners.constraints import close_pairs

        ids = sorted(commands)
        wp = np.array([commands[j].waypoint for j in ids])
        lim = self.engine.limits
        a, b = close_pairs(wp, lim.r_min_m, lim.r_max_m)  # (not all 499 500 pairs of 1000)
        d = np.linalg.norm(wp[a] - wp[b], axis=-1)
        out = np.flatnonzero((d < lim.r_min_m - 1e-6) | (d > lim.r_max_m + 1e-6))
        bad = [(ids[a[e]], ids[b[e]], float(d[e])) for e in out]
        if bad:
            self.event("infeasible", f"step {k}: no heading set keeps every pair within "
                                     f"[{lim.r_min_m:g}, {lim.r_max_m:g}] m for step {k + 1}; "
                                     f"{len(bad)} pair(s) outside", for_step=k + 1,
                       pairs=[[a, b, dist] for a, b, dist in bad[:50]])
