"""``swarm fusion``'s process: its session, what it waits for before step 1, its start, the
steps until the mission's end, its goodbye. The state and the loop are ``FusionService``
(``fusion.service``); one replica of several runs ``fusion.replica`` instead."""

from __future__ import annotations

import time

from fusion.numerics import fingerprint
from fusion.service import FusionService
from swarm.kernel.bus import StopFlag, flush, leave, open_session, refuse_if_live
from swarm.kernel.keys import Keys


def main(config, spec, stop: StopFlag, service=None, on_service=None) -> int:
    """The fusion of run ``spec.run_id`` (a ``swarm.kernel.specs.FusionSpec``) on the bus
    ``config`` opens, until the mission's end or ``stop``. With ``spec.exec``, a program in
    another language estimates and plans (``fusion.stdio_engine``); with ``spec.replica``, one
    replica of several, elected through etcd (``fusion.replica``). ``service``: the class of
    the service (a planted bug's variant: ``fusion.mutants``, swarm mutants' testing aid);
    ``on_service(svc)``: told the service once it is made (its metrics read it)."""
    from swarm.kernel.scenario import from_dict

    service = service or FusionService
    scenario = from_dict(spec.scenario, "spec")
    run_id, estimator, planner = spec.run_id, spec.estimator, spec.planner
    session = open_session(config)
    engine = None
    try:
        if spec.replica is None:
            refuse_if_live(session, Keys(run_id).alive("fusion", "*"),
                           f"a fusion of run {run_id}")
        engine = _foreign_engine(spec, scenario)
        if engine is not None:
            estimator = planner = engine.estimator_name
        svc = service(session, spec, scenario, engine=engine)
        if on_service is not None:
            on_service(svc)
        if spec.resume:
            svc.recovery.take_journal()
        if spec.replica is not None:  # one replica of several: elected through etcd
            from fusion.replica import run_replica

            r = spec.replica
            return run_replica(session, svc, stop, etcd=r.etcd, replica=r.replica,
                               ttl=r.lease_ttl_s, expect=spec.expect, resume=spec.resume,
                               etcd_tls=r.etcd_tls)
        keys = svc.keys
        subs = _subscribe(svc, session)
        resumed = _gather_members(svc, spec, session, stop)
        queryables = svc.declare_queryables(session)
        token = session.liveliness().declare_token(keys.alive("fusion", 0))
        _say_start(svc, spec, estimator, planner, resumed)
        done = False
        if resumed:
            done = svc.recovery.republish_tick(stop)
        else:
            svc.barrier.hold_before(1, stop)
            svc.publish_estimate([])  # step 0: the prior, and the UAVs' first tick
        svc.run_to_end(stop, done)
        if engine is not None:
            engine.finish(svc.step)
        leave(token, *queryables, *subs, flushed=flush(  # (its goodbye, recorded)
            session, keys.recorder_flush, 10.0, upto=(svc.me.sender, svc.me.seq)))
        svc.journal.close()
    finally:
        if engine is not None:
            engine.close()
        session.close()
    return stop.exit_code


def _subscribe(svc, session) -> list:
    """The samples, the members' tokens, and (with barriers) the scheduler's controls."""
    keys = svc.keys
    subs = [session.declare_subscriber(keys.rss("*"), svc.inbox.callback("rss")),
            session.liveliness().declare_subscriber(keys.alive("uav", "*"),
                                                    svc.inbox.callback("alive"), history=True)]
    if svc.barrier.steps:
        subs.append(session.declare_subscriber(keys.control, svc.inbox.callback("ctl")))
    return subs


def _foreign_engine(spec, scenario):
    """A program of another language behind the stdio protocol (None: the built-in)."""
    if not spec.exec:
        return None
    from fusion.stdio_engine import StdioEngine

    return StdioEngine(scenario, spec.run_id, spec.exec)


def _gather_members(svc, spec, session, stop):
    """Before step 1: the recorder (if asked), the members; a resumed fusion's state."""
    keys = svc.keys
    if spec.wait_recorder_s > 0:
        _wait_token(session, keys.alive("recorder", "*"), spec.wait_recorder_s, stop)
    if spec.resume:  # collect the tokens that are there, whatever their number
        svc.wait_for_members(spec.expect or 10**9, timeout=1.0)
    else:
        svc.wait_for_members(spec.expect, 60.0, stop)
    return svc.recovery.resume() if spec.resume else None


def _say_start(svc, spec, estimator: str, planner: str, resumed) -> None:
    mode, members = svc.mode, svc.intake.members
    svc.t0 = time.time() + mode.start_delay_s
    svc.event("start", f"fusion up: {estimator}/{planner}, {len(members)} UAVs, "
                       f"{mode.label}" + (f", resumed at step {svc.step}" if resumed else ""),
              members=sorted(members), resumed=bool(resumed),
              numerics=fingerprint(),  # (what "bit for bit" is measured against)
              program=list(spec.exec or []))  # (a fusion in another language: its own)


def _wait_token(session, key: str, timeout: float, stop) -> bool:
    """Wait until some process holds a liveliness token matching ``key``."""
    end = time.monotonic() + timeout
    while not stop and time.monotonic() < end:
        for reply in session.liveliness().get(key, timeout=1.0):
            if reply.ok is not None:
                return True
        time.sleep(0.2)
    return False


