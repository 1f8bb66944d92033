"""``swarm uav --id J``: one UAV as its own process.

It owns its pose and heading, simulates its RSS sensor from the scenario's ground truth
(noise a pure function of seed, J, step), publishes ``uav/J/rss`` and follows
``uav/J/waypoint`` within its own speed and turn limits (an infeasible command is clipped and
reported as an event). It holds the liveliness token ``alive/uav/J``.

Clock: in lockstep the UAV's tick is its own word from the fusion that step k closed: its
waypoint for step k+1 when its sample was fused, else ``uav/J/tick`` (a few dozen bytes
whatever the swarm's size; it no longer reads the estimate, which lists every member). It
flies the waypoint (none: it loiters, turning at the maximum rate, the documented safe
behaviour), then measures and publishes step k+1. In real time (``--realtime``) the UAV
measures on its own clock every T / speed seconds from the fusion's t0.

Imports: zenoh, numpy, msgspec and the shared kernel only: it must start fast and stay small.
"""

from __future__ import annotations

import math
import sys
import time

from agents.agent import UavAgent
from agents.clock import Clock
from agents.journal import Journal
from agents.words import Words, close_of
from swarm.kernel.bus import (JSON, Inbox, StopFlag, flush, leave, open_session,
                              refuse_if_live, reliable_publisher)
from swarm.kernel.keys import Keys
from swarm.kernel.messages import encode
from swarm.kernel.timemode import RealTime, time_mode

__all__ = ["UavAgent", "main"]  # (the agent lives in agents.agent; tests import it here)


def main(config, spec, stop: StopFlag) -> int:
    """UAV ``spec.uav_id`` of run ``spec.run_id`` (a ``swarm.kernel.specs.UavSpec``), on the
    bus ``config`` opens, until the mission's end or ``stop``. With ``spec.exec``, a program
    in another language does the flying and the measuring (``agents.stdio_uav``)."""
    from swarm.kernel.scenario import from_dict

    scenario = from_dict(spec.scenario, "spec")
    run_id, uav_id = spec.run_id, spec.uav_id
    session = open_session(config)
    keys = Keys(run_id)
    inbox = Inbox()
    inbox.wake_on_signals()  # (a stop ends the long waits of the lockstep loop at once)
    pubs = {}
    journal = Journal(spec.journal)  # (None: $SWARM_JOURNAL, if set)
    agent = None
    try:
        refuse_if_live(session, keys.alive("uav", uav_id), f"uav {uav_id} of run {run_id}")
        pubs["rss"] = reliable_publisher(session, keys.rss(uav_id))
        pubs["event"] = reliable_publisher(session, keys.event)

        def publish(kind, msg):
            data = encode(msg)
            journal.append(kind, data)  # first: what is on the bus is on file
            pubs[kind].put(data)

        agent = _agent(spec, scenario, publish, journal, _previous_life(session, keys, uav_id))
        subs = [session.declare_subscriber(keys.waypoint(uav_id), inbox.callback("wp")),
                session.declare_subscriber(keys.tick(uav_id), inbox.callback("tick"))]
        queryable = session.declare_queryable(keys.history(uav_id),
                                              lambda q: inbox.put(("query", "", q, False, None)))
        inbox.on_query = lambda q: q.reply(keys.history(uav_id), agent.history(), encoding=JSON)
        token = session.liveliness().declare_token(keys.alive("uav", uav_id))
        agent.event("join", f"uav {uav_id} up at ({agent.pos[0]:.1f}, {agent.pos[1]:.1f})",
                    position=list(agent.pos))
        mode = time_mode(spec.time.realtime, scenario.uavs.period_s, spec.time.speed)
        if mode.realtime:  # the wall clock ticks
            _realtime_loop(agent, inbox, stop, mode)
        else:  # the fusion's word that a step closed ticks
            _lockstep_loop(agent, inbox, stop)
        agent.finish()
        agent.event("bye", f"uav {uav_id} done at step {agent.step}",
                    sent=agent.me.seq + 1, rejected=agent.rejected)
        flush_s = max(FLUSH_S, FLUSH_PER_UAV_S * scenario.uavs.count)
        flushed = flush(session, keys.recorder_flush, flush_s, upto=(agent.me.sender,
                                                                     agent.me.seq))
        if not flushed:  # (the run counts the goodbye lost if it never comes: said here why)
            print(f"uav {uav_id}: the recorder did not confirm our goodbye within "
                  f"{flush_s:g} s", file=sys.stderr, flush=True)
        leave(token, queryable, *subs, flushed=flushed)
    finally:
        if agent is not None:
            agent.close()
        journal.close()
        session.close()
    return stop.exit_code


def _agent(spec, scenario, publish, journal, previous) -> UavAgent:
    """The UAV as its spec says (a program of another language: its adapter), where its
    previous life was (a restart rejoins where the fusion last saw it; the spec's start is a
    fresh UAV's), continuing that life's sequence numbers and journal."""
    (pose, last_seq), start, heading = previous, spec.start, spec.heading
    if pose is not None:
        start, heading = pose
    if spec.exec:
        from agents.stdio_uav import StdioUav

        agent = StdioUav(scenario, spec.run_id, spec.uav_id, publish, start=start,
                         heading=heading, argv=spec.exec)
    else:
        kind = UavAgent
        if spec.mutant:  # a planted bug (swarm mutants): a testing aid, never by default
            from agents.mutants import MUTANTS

            kind = MUTANTS[spec.mutant]
        agent = kind(scenario, spec.run_id, spec.uav_id, publish, start=start,
                     heading=heading)
    if spec.clock_file:
        agent.clock = Clock(spec.clock_file)
    agent.samples, agent.events = journal.earlier()  # what our earlier lives published
    agent.continue_from(last_seq, [*agent.samples, *agent.events])
    return agent


def _previous_life(session, keys: Keys, uav_id: int):
    """What a restarted UAV takes from its previous life: ((position, heading) the fusion has
    for it, or None for a fresh start; the highest sequence number it used, from the fusion's
    gate and the recorder, so that (uav, seq) names one sample over the whole run)."""
    import json

    pose, seq = None, 0
    for key, pick in ((keys.poses, lambda d: d.get(str(uav_id))),
                      (keys.recorder_status, lambda d: d)):
        try:
            for reply in session.get(f"{key}?uav={uav_id}", timeout=1.0):  # (J's alone)
                if reply.ok is None:
                    continue
                d = pick(json.loads(reply.ok.payload.to_bytes())) or {}
                if key == keys.poses:
                    if d and all(math.isfinite(v) for v in (*d["position"], d["heading"])):
                        pose = (tuple(d["position"]), float(d["heading"]))
                    seq = max(seq, int(d.get("seq", 0)))
                else:
                    seq = max(seq, int(d.get("max_seq", {}).get(f"uav/{uav_id}", 0)))
        except Exception:  # nobody answers, or a garbled answer: nothing to continue from
            continue
    return pose, seq


FLUSH_S = 10.0  # the recorder says when it has our goodbye (a thousand end at once) ...
FLUSH_PER_UAV_S = 0.01  # ... or longer in a larger swarm: at N = 2000 here the goodbyes of
# UAVs ending at once reached the recorder up to 14 s after they were sent (p95 12 s), and
# those still on their way when a UAV gave up waiting at 10 s and closed were lost
IDLE_WAKE_S = 30.0  # lockstep: a UAV waiting for its tick wakes this often (a stop: at once)
POLL_S = 0.2  # ... and without a signal wake-up (not the main thread): a stop waits this long


def _lockstep_loop(agent: UavAgent, inbox: Inbox, stop: StopFlag) -> None:
    # (every wake-up costs ~0.2 ms of CPU on this machine's VM: at 5 a second, a thousand
    # waiting UAVs burnt ~0.9 core doing nothing; a signal wakes the inbox instead)
    steps = agent.sc.run.steps
    words = Words()
    idle = IDLE_WAKE_S if inbox.wakes_on_signals else POLL_S
    while not stop:
        item = words.next(agent.step, time.monotonic())
        if item is None:
            got = inbox.get(words.wait_s(time.monotonic(), idle))
            if got is not None:
                words.add(got)
            continue
        # every tick, in order, even a backlog after a pause: what a UAV does is then a
        # function of the ticks it got, not of how many had arrived when it looked (the
        # samples of steps already closed are refused as stale, deterministically). Only a
        # member hears one: the fusion ticks a joiner the moment it sees its token (tokens
        # and samples travel apart: a sample before that would be refused as unknown).
        closed = _closed(agent, item)
        if closed is None:
            continue
        k, mission_steps, commanded = closed
        steps = mission_steps or steps
        if k < agent.step:
            continue  # an old one (e.g. a replay): not our clock
        if k >= steps:
            return
        if agent.step > 0:
            if commanded:  # a repeated tick: our waypoint was sent too
                _await_command(agent, inbox, stop, k + 1)
            agent.advance_to(k + 1)
        agent.measure_and_publish(k + 1)


def _closed(agent: UavAgent, item):
    """(step closed, the mission's steps, a waypoint on its way) of a waypoint or tick that
    says a step closed; None for anything else."""
    tag, payload = item[0], item[2]
    if tag == "wp":
        wp = agent.on_waypoint(payload)
        return None if wp is None else (close_of(tag, wp.step), wp.mission_steps, False)
    if tag == "tick":
        tick = agent.on_tick(payload)
        return None if tick is None else (tick.step, tick.mission_steps, tick.commanded)
    return None


def _await_command(agent: UavAgent, inbox: Inbox, stop: StopFlag, step: int,
                   timeout: float = 5.0) -> None:
    """A repeated tick says our waypoint was sent: Zenoh orders messages per key, not across
    keys, and it may arrive just after the tick. Wait for it (bounded)."""
    end = time.monotonic() + timeout
    later = []
    while not stop and (agent.command is None or agent.command.step != step):
        left = end - time.monotonic()
        if left <= 0:
            break
        item = inbox.get(min(left, 0.2))
        if item is not None and item[0] == "wp":
            agent.on_waypoint(item[2])
        elif item is not None:
            later.append(item)
    inbox.put_back(later)  # not ours to drop: back, ahead of what came since, in order


def _realtime_loop(agent: UavAgent, inbox: Inbox, stop: StopFlag, mode: RealTime) -> None:
    """Measure every T/speed s from the fusion's t0; fly whatever command is fresh, else loiter."""
    period = mode.period
    clock = agent.clock
    t0 = None
    steps = agent.sc.run.steps
    while not stop and t0 is None:
        item = inbox.get(0.2)
        if item and item[0] == "tick":
            tick = agent.on_tick(item[2])
            if tick is not None:  # the fusion knows us: start
                t0, steps = tick.t0_wall, tick.mission_steps or steps
                agent.step = tick.step
        elif item and item[0] == "wp":
            agent.on_waypoint(item[2])
    if t0 is None:
        return
    k = max(agent.step, int((clock.now() - t0) / period)) + 1
    while not stop and k <= steps:
        tick = t0 + (k - 1) * period
        while not stop and clock.now() < tick:
            item = inbox.get(max(0.0, min(0.2, tick - clock.now())))
            if item:  # a waypoint kept as the command, a fused sample noted
                _closed(agent, item)
        if stop:
            return
        if agent.step > 0:
            agent.advance_to(k)
        agent.measure_and_publish(k)
        k += 1
    # wait for the last step's close so the mission's end is seen by everyone
    end = clock.now() + period
    while not stop and clock.now() < end:
        item = inbox.get(0.2)
        closed = _closed(agent, item) if item else None
        if closed is not None and closed[0] >= (closed[1] or steps):
            return
