"""A fusion replica (``swarm fusion --standby --etcd URL``): hot standby until etcd makes it
leader (``fusion.leadership``), then the fusion; a leader that loses its lease stops.

A standby follows the bus in shadow: it keeps every RSS sample it hears and, for each
estimate the leader publishes, re-fuses exactly the samples that estimate lists, in its
order, so that its state equals the leader's at every step; a difference is an event
(``standby-diverged``, which ``swarm check`` counts). On becoming leader (a new term) it
continues from that state: it publishes its tick again (the same estimate and waypoints,
with its term) and fuses the next step from the samples it kept. In lockstep, with no sample
lost, the estimates and waypoints after a failover equal those of an undisturbed run.

A leader whose lease was not renewed in time (``Leadership.valid``) publishes nothing more:
it says so on its own key and exits with ``EXIT_FENCED``; the launcher starts it again as a
standby, which rebuilds its state from the UAVs' histories like a resumed fusion.
"""

from __future__ import annotations

import os
import time

import msgspec

from fusion.engine import Sample
from swarm.kernel.events import detail_for
from swarm.kernel.messages import (Estimate, Event, RssSample, Sender, decode, encode,
                                   read_stamp)

DEPOSE_AGAIN_S = 0.25  # a deposing that did not take is asked again this soon
FOLLOW_EVERY_S = 0.02  # a standby reads the bus in batches: one wake-up, not one a message
HOLD_S = 1.0  # an estimate whose samples have not come waits this long before a catch-up
EXIT_FENCED = 4  # a leader that lost its lease: fenced off, restarted as a standby
STANDBY_NICE = 10


class Fenced(Exception):
    """The leader's lease may have run out: it must not publish again."""


class Shadow:
    """The standby's bookkeeping over a ``FusionService``: the samples it heard, the
    leader's estimates re-fused on its own engine, its own events (sender ``standby/R``)."""

    def __init__(self, svc, replica: int, pub_event):
        self.svc = svc
        self.replica = replica
        self.pool: dict[tuple[int, int], RssSample] = {}
        self.me = Sender(svc.run, f"standby/{replica}")
        self.me.seq = svc.recovery.seqs.get(self.me.sender, 0)  # (a life after a fence)
        self.pub_event = pub_event
        self.diverged = 0
        self.complete = True  # the shadow equals the leader's state (a fresh one: the prior)
        self.leader_term = 0
        self.leader_seq = 0  # the highest sequence number heard from the leader
        self.leader_gone = False  # the leader's liveliness token went (not yet acted on)
        self.leader_token = False  # the leader's token is held (as its last change said)
        self.deposed = None  # the term whose lease we ended to lead (None: it ran out)
        self.held: list = []  # [estimate, until when, how many of its samples are here]:
        # heard before the samples it lists (counted on, not rescanned on each sample)

    def event(self, kind: str, text: str, **detail) -> None:
        """Journaled before it is put, like the leader's word: one said while cut off (a
        fenced leader's last) is answered for after the heal, by this life or the next."""
        svc = self.svc
        data = encode(Event(run=svc.run, sender=self.me.sender, step=svc.step,
                            seq=self.me.next(), t_wall=time.time(), kind=kind, text=text,
                            detail=detail_for(kind, **detail)))
        svc.put_on_file([(self.pub_event, svc.keys.event, data)])

    def seen(self, payload: bytes) -> None:
        """Any message of the leader's: where its sequence is (a successor goes on after)."""
        stamp = read_stamp(payload)
        if stamp is not None and stamp.sender == "fusion" and stamp.run == self.svc.run:
            self.leader_seq = max(self.leader_seq, stamp.seq)

    def on_rss(self, payload: bytes) -> None:
        try:
            s = decode(payload, RssSample)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return  # the leader's gate counts what is malformed
        self.pool.setdefault((s.uav_id, s.seq), s)
        if self.held:
            self.advance()

    def on_estimate(self, payload: bytes) -> None:
        """The leader's estimate: re-fuse what it lists and compare (once its samples are
        here: Zenoh orders messages per key, not across keys)."""
        svc = self.svc
        try:
            est = decode(payload, Estimate)
        except (msgspec.ValidationError, msgspec.DecodeError):
            return
        if est.sender != "fusion" or est.run != svc.run or est.term < self.leader_term:
            return
        self.leader_term = est.term
        svc.intake.members = set(est.members)
        if est.step <= svc.step and not self.held:
            if est.step == svc.step:  # a repeated tick: the leader's latest word on it
                svc.last_estimate = est
            return
        self.held.append([est, time.monotonic() + HOLD_S, 0])
        self.advance()

    def advance(self, *, now: bool = False) -> None:
        """Re-fuse the held estimates in order while their samples are here. One whose
        samples are still missing waits up to ``HOLD_S`` (or not at all when ``now``: we
        are about to lead) for them, then the state is rebuilt from the UAVs' histories."""
        svc = self.svc
        while self.held:
            est, until, here = self.held[0]
            if est.step <= svc.step:  # (a catch-up got past it, or a repeated tick)
                self.held.pop(0)
                if est.step == svc.step:
                    svc.last_estimate = est
                continue
            if est.step != svc.step + 1:
                self.event("standby-gap", f"standby {self.replica}: leader at step {est.step},"
                                          f" we at {svc.step}: catching up",
                           leader_step=est.step)
                self.catch_up()
                if est.step > svc.step + 1:
                    self.held.pop(0)  # behind still (the UAVs had not seen it yet): a later
                continue  # estimate catches up
            refs = est.fused
            while here < len(refs) and (refs[here].uav_id, refs[here].seq) in self.pool:
                here += 1
            self.held[0][2] = here
            if here == len(refs):
                self.held.pop(0)
                self.fuse_as_leader(est)
                continue
            missing = refs[here]
            if not now and time.monotonic() < until:
                return  # in flight still, most likely: wait for it
            self.held.pop(0)  # not heard (we subscribed late?): the UAVs' histories have it
            self.event("standby-gap", f"standby {self.replica}: step {est.step} fused uav "
                                      f"{missing.uav_id} seq {missing.seq}, which we did not "
                                      "hear: catching up", leader_step=est.step)
            self.catch_up()
            if svc.step == est.step:
                svc.last_estimate = est

    def fuse_as_leader(self, est) -> None:
        """Fuse the samples ``est`` lists, as the leader did, and compare its state."""
        svc = self.svc
        batch = [self.pool[(ref.uav_id, ref.seq)] for ref in est.fused]
        samples = [Sample(s.uav_id, tuple(s.position), s.heading, s.rss_db, s.seq)
                   for s in batch]
        svc.step = est.step
        for s in batch:
            svc.intake.gate.accept(s)
            svc.intake.poses[s.uav_id] = {"position": list(s.position), "heading": s.heading,
                                          "step": s.step}
        svc.engine.update(est.step, samples)
        # what is before this step is in the state now, or was refused as stale: the pool
        # keeps the steps still to come (a standby's memory stays a step or two of samples)
        self.pool = {key: s for key, s in self.pool.items() if s.step > est.step}
        svc.last_batch, svc.last_fused = samples, list(est.fused)
        svc.last_estimate = est
        mine = (tuple(float(v) for v in svc.engine.estimate),
                tuple(tuple(float(v) for v in row) for row in svc.engine.covariance))
        if self.complete and mine != (tuple(est.estimate), tuple(tuple(r) for r in est.P)):
            self.diverged += 1
            self.event("standby-diverged", f"standby {self.replica}: step {est.step} "
                                           f"re-fused to {list(mine[0])}, the leader has "
                                           f"{list(est.estimate)}", step_of=est.step,
                       mine=list(mine[0]), leader=list(est.estimate))

    def catch_up(self) -> None:
        """Behind the leader (started late, or missed an estimate): the state rebuilt from
        the UAVs' histories and the recorder's, as a resumed fusion does."""
        svc = self.svc
        svc.fresh_state()  # resume() re-fuses every step: on a fresh engine and gate
        svc.recovery.resume()
        # samples fused that nobody can give us now (their UAVs and the recorder out of
        # reach): a state that is not the leader's; such a standby must not lead until a
        # later catch-up finds them
        self.complete = svc.recovery.gaps == 0


def stand_by(svc, shadow, lead, stop, ttl: float) -> int:
    """Follow the leader, campaigning while our state is complete, until elected (the
    term), or the mission is over or we are stopped (0)."""
    term, retry_at, deposing = 0, time.monotonic() + 2.0, False
    while not stop and not term and not over(svc) and not lead.done():
        if not shadow.complete:  # not eligible: try again to find what its state lacks
            if time.monotonic() >= retry_at:
                shadow.catch_up()
                retry_at = time.monotonic() + 2.0
        else:
            term = lead.campaign()
        if term:
            drain(svc, shadow, 0.2)  # all the last leader said, to its last word
            if over(svc) or lead.done():  # (one that missed the final estimate)
                lead.resign()
                term = 0
            break
        end = time.monotonic() + (DEPOSE_AGAIN_S if deposing else ttl / 4)
        while not stop and time.monotonic() < end and not shadow.leader_gone:
            time.sleep(FOLLOW_EVERY_S)
            while (item := svc.inbox.get(0)) is not None:
                follow(svc, shadow, item)
            if shadow.held:
                shadow.advance()  # (one that waited long enough for its samples)
        if shadow.leader_gone and shadow.complete:
            shadow.leader_gone, deposing = False, True
        # again until it takes, while no leader's token is back: etcd may have no quorum
        # leader for a moment (its member went with the leader's host, and a new one renews
        # every lease for its whole TTL), or the router's answer came late on a loaded machine
        if deposing and shadow.leader_token:
            deposing = False  # (it is back, or another leads)
        elif deposing and leader_lost(svc) and lead.depose(shadow.leader_term):
            shadow.deposed, deposing = shadow.leader_term, False  # (not us cut off)
    return term


def leader_lost(svc, timeout: float = 0.5) -> bool:
    """Is the leader gone from a bus we still reach? Its token is absent and some UAV's
    present, asked of the router now (a standby cut off itself sees every token go: it
    must not depose a leader the UAVs still hear)."""
    keys = svc.keys
    live = svc.session.liveliness()
    if any(r.ok is not None for r in live.get(keys.alive("fusion", 0), timeout=timeout)):
        return False
    return any(r.ok is not None for r in live.get(keys.alive("uav", "*"), timeout=timeout))


def run_replica(session, svc, stop, *, etcd: str, replica: int, ttl: float, expect: int,
                resume: bool, etcd_tls=None) -> int:
    """One replica's life: shadow until elected, lead until done or fenced."""
    from fusion.leadership import Leadership
    from fusion.numerics import fingerprint
    from swarm.kernel.bus import leave, reliable_publisher

    keys = svc.keys
    pub_event = reliable_publisher(session, keys.event)
    shadow = Shadow(svc, replica, pub_event)
    lead = Leadership(etcd, svc.run, f"fusion-{replica}", ttl, tls=etcd_tls)
    subs = [session.declare_subscriber(keys.rss("*"), svc.inbox.callback("rss")),
            session.liveliness().declare_subscriber(keys.alive("uav", "*"),
                                                    svc.inbox.callback("alive"), history=True),
            session.declare_subscriber(keys.control, svc.inbox.callback("ctl"))]
    watching = [session.declare_subscriber(keys.estimate, svc.inbox.callback("est")),
                session.declare_subscriber(keys.event, svc.inbox.callback("evt")),
                session.declare_subscriber(keys.waypoint("*"),
                                           svc.inbox.callback("wp")),  # the leader's, heard
                session.declare_subscriber(keys.tick("*"), svc.inbox.callback("wp")),
                # its token: a leader gone is deposed at once, not a lease TTL later
                session.liveliness().declare_subscriber(keys.alive("fusion", 0),
                                                        svc.inbox.callback("lead")),
                *earlier_lives(session, svc)]
    svc.standby = True
    priority = os.getpriority(os.PRIO_PROCESS, 0)
    renice(priority + STANDBY_NICE)  # a standby's re-fusion gives way to the leader's step
    token = session.liveliness().declare_token(keys.alive("standby", replica))
    svc.wait_for_members(expect, 1.0 if resume else 60.0, stop)
    if not resume and (svc.recovery.ask(keys.estimate, timeout=1.0) or
                       svc.recovery.recorded_seq() > 0):
        resume = True  # someone led already: we come late, the state is not the prior
    if resume:  # a replica started again (after a fence or a crash), or late
        shadow.catch_up()
    shadow.event("standby", f"fusion-{replica} up as a standby at step {svc.step}",
                 replica=replica, numerics=fingerprint())
    term = stand_by(svc, shadow, lead, stop, ttl)
    if stop or not term:
        lead.resign()
        leave(token, *subs, *watching)
        return stop.exit_code
    leave(token, *watching)
    renice(priority)  # back to a leader's priority (not root: it leads niced, which only
    # costs it time)
    try:
        return lead_from_shadow(session, svc, shadow, lead, stop, subs)
    finally:
        lead.resign()


def renice(value: int) -> None:
    """Every thread of this process at niceness ``value``: Linux gives each thread its own,
    and Zenoh's threads, where every message's callback runs, were started before."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.setpriority(os.PRIO_PROCESS, int(tid), value)
        except (PermissionError, ProcessLookupError):  # (raising it back needs root)
            pass


def earlier_lives(session, svc) -> list:
    """What a standby published (its own word) and what its earlier lives did (their
    journal, when it was started again after it led), answered on ``fusion/history`` while
    it stands by: a recorder's backfill finds a message that was still on its way when a
    life was cut off or killed (a fenced leader's last word is said while cut off)."""
    from swarm.kernel.bus import JSON

    key = svc.keys.fusion_history
    return [session.declare_queryable(key, lambda q: q.reply(
        key, msgspec.json.encode({"messages": list(svc.published)}), encoding=JSON))]


def drain(svc, shadow: Shadow, quiet_s: float, most_s: float = 3.0) -> None:
    """Follow everything queued, until the bus has been quiet for ``quiet_s`` (at most
    ``most_s``: in real time the UAVs never fall quiet): a standby that lags (it runs niced)
    must have shadowed every estimate before it leads."""
    end = time.monotonic() + most_s
    while time.monotonic() < end:
        item = svc.inbox.get(quiet_s)
        if item is None:
            break
        follow(svc, shadow, item)
    shadow.advance(now=True)  # what never came will not: the histories have it


def over(svc) -> bool:
    """The mission is over (its last step fused, or converged early): nothing to lead."""
    est = svc.last_estimate
    last = est.mission_steps if est is not None and est.mission_steps else svc.steps
    return svc.step >= last


def follow(svc, shadow: Shadow, item) -> None:
    """One bus item, as a standby: samples kept, the leader's estimates re-fused, tokens and
    the scheduler's resumes noted (nothing published)."""
    tag = item[0]
    if tag == "lead":
        shadow.leader_gone = bool(item[3])  # (a token deleted: gone; put: one leads)
        shadow.leader_token = not item[3]
        return
    if tag in ("est", "ctl", "evt", "wp"):
        shadow.seen(item[2])
    if tag == "rss":
        shadow.on_rss(item[2])
    elif tag == "est":
        shadow.on_estimate(item[2])
    elif tag in ("alive", "ctl"):
        svc.intake.handle(item, {})


def lead_from_shadow(session, svc, shadow: Shadow, lead, stop, subs) -> int:
    from swarm.kernel.bus import flush, leave

    keys = svc.keys
    svc.term, svc.standby = lead.term, False
    # a step whose members went silent may mean we are the ones cut off (and deposed): etcd
    # is asked before anything of it is published
    svc.fence = lambda: lead.valid() and (not svc.silent_members or lead.confirm())
    # go on after every number the fusion used (a standby's own publishing took none)
    svc.me.seq = max(svc.me.seq, shadow.leader_seq, svc.recovery.recorded_seq())
    queryables = svc.declare_queryables(session)
    token = session.liveliness().declare_token(keys.alive("fusion", 0))
    try:
        svc.event("leader", f"fusion-{shadow.replica} leads from step {svc.step}, term "
                            f"{svc.term}" + (f", term {shadow.deposed} deposed"
                                             if shadow.deposed else ""),
                  replica=shadow.replica, term=svc.term, ttl=lead.ttl,
                  deadline=svc.deadline_s, deposed=shadow.deposed)
        k = svc.step + 1
        pending = svc.intake.early_for(k)
        for (_, _), s in sorted(shadow.pool.items()):  # what the UAVs sent for the next step
            if s.step == k:
                svc.intake.take_sample(keys.rss(s.uav_id), encode(s), pending)
        # step 0: the prior (a first leader: the start)
        svc.run_to_end(stop, svc.recovery.republish_tick(stop))
        if over(svc):  # no standby that missed the final estimate leads after it
            lead.mark_done(svc.step)
    except Fenced as exc:
        shadow.event("fenced", f"fusion-{shadow.replica} stops leading: {exc}",
                     term=svc.term, step=svc.step)
        return EXIT_FENCED
    finally:
        leave(token, *queryables, *subs, flushed=flush(session, keys.recorder_flush))
        svc.journal.close()
    return stop.exit_code

