"""Hostile bus input, one kind for each rejection the fusion's gate knows.

``forge(kind, template, run_id, step)`` makes one message modelled on a real UAV sample
(``template``, decoded): the same fields with one thing wrong. ``main`` is the injector
process of an ``inject`` fault: it waits for the target UAV's next sample, then publishes
``count`` forgeries of that kind on the run's keys and exits, saying how many it sent.
"""

from __future__ import annotations

import json
import math
import time

from swarm.kernel.keys import Keys

FORGED_SEQ = 10**7  # forged sequence numbers start here: never one a real UAV reaches
STALE_WAYPOINT = "stale_waypoint"  # a fusion's order of an older term (not the gate's)


def forge(kind: str, template: dict, run_id: str, step: int) -> tuple[str, bytes]:
    """(key, payload) of one hostile message of ``kind`` for the step being gathered."""
    j = int(template["uav_id"])
    keys = Keys(run_id)
    key = keys.rss(j)
    base = dict(template, step=step, seq=template["seq"] + FORGED_SEQ)

    def sample(**changes) -> bytes:
        return json.dumps(dict(base, **changes)).encode()

    if kind == "malformed":
        return key, b"{not json"
    if kind == "schema":
        return key, sample(rss_db="loud")
    if kind == "non_finite":
        return key, sample(rss_db=math.nan)  # json writes the bare token NaN
    if kind == "out_of_range":
        return key, sample(rss_db=5000.0)
    if kind == "jump":
        x, y = template["position"]
        return key, sample(position=[x + 50000.0, y])
    if kind == "duplicate":
        return key, json.dumps(template).encode()
    if kind == "stale":
        return key, sample(step=max(step - 3, 0))
    if kind == "future":
        return key, sample(step=step + 7)
    if kind == "spoofed":  # another UAV's key with this one's sample
        return keys.rss(j + 1), sample()
    if kind == "unknown_sender":
        return keys.rss(9999), sample(uav_id=9999, sender="uav/9999")
    if kind == "wrong_run":
        return key, sample(run=f"{run_id}-not")
    raise ValueError(f"unknown input kind {kind!r}")


def main(config, run_id: str, uav_id: int, kind: str, count: int, stop,
         timeout_s: float = 30.0) -> int:
    """Publish ``count`` forgeries once UAV ``uav_id`` has sent a sample; exit 0 when all
    were sent, 1 when no template came within ``timeout_s``."""
    import sys

    from swarm.kernel.bus import Inbox, open_session, reliable_publisher

    keys = Keys(run_id)
    session = open_session(config)
    if kind == STALE_WAYPOINT:
        try:
            return stale_waypoint(session, keys, uav_id, count, timeout_s)
        finally:
            session.close()
    inbox = Inbox()
    pubs = {}
    sent = 0
    try:
        subs = [session.declare_subscriber(keys.rss(uav_id), inbox.callback("rss"))]
        # listening now: the nemesis waits for this token before it lets the step go on
        token = session.liveliness().declare_token(keys.alive("injector", uav_id))
        end = time.monotonic() + timeout_s
        template = None
        while template is None and not stop and time.monotonic() < end:
            item = inbox.get(0.1)
            if item is None:
                continue
            try:
                d = json.loads(item[2])
            except ValueError:
                continue
            if isinstance(d, dict) and d.get("sender") == f"uav/{uav_id}" and \
                    d.get("seq", FORGED_SEQ) < FORGED_SEQ:
                template = d
        if template is None:
            print(f"swarm inject: error: no sample of uav {uav_id} within {timeout_s:g} s",
                  file=sys.stderr)
            return 1
        for _ in range(count):
            # for the step after the template's: the one the fusion gathers (or is about to)
            # when they arrive, so that the gate sees what is wrong with them, not staleness
            key, payload = forge(kind, template, run_id, template["step"] + 1)
            pub = pubs.get(key) or pubs.setdefault(key, reliable_publisher(session, key))
            pub.put(payload)
            sent += 1
        time.sleep(0.05)  # let the reliable queue drain before the session closes
        for s in subs:
            s.undeclare()
        token.undeclare()
    finally:
        session.close()
    print(f"swarm inject: sent {sent} {kind} messages modelled on uav {uav_id}",
          file=sys.stderr)
    return 0


def stale_waypoint(session, keys, uav_id: int, count: int, timeout_s: float) -> int:
    """Between two steps (at the barrier of the step the fault names, before the fusion gives
    its orders for it): an order for the coming step from an older term than any leader's
    (-1), straight ahead of the UAV (feasible, and not where the fusion sends it), published
    before this injector says it is ready, so that the UAV has it before the real one. A UAV
    that fences orders of old terms refuses it; one that does not flies it."""
    import math
    import sys

    from swarm.kernel.bus import reliable_publisher
    from swarm.kernel.messages import Waypoint, encode

    samples = []
    for reply in session.get(keys.history(uav_id), timeout=timeout_s):
        if reply.ok is not None:
            samples = json.loads(reply.ok.payload.to_bytes()).get("samples", [])
    samples = sorted(samples, key=lambda s: s["step"])[-2:]
    if len(samples) < 2 or samples[1]["step"] != samples[0]["step"] + 1:
        print(f"swarm inject: error: uav {uav_id} has no two consecutive samples to model "
              "an order on", file=sys.stderr)
        return 1
    a, b = samples
    step_m = math.dist(a["position"], b["position"])  # what it flies in one step
    h = b["heading"]
    pub = reliable_publisher(session, keys.waypoint(uav_id))
    for i in range(count):
        pub.put(encode(Waypoint(run=keys.run, sender="fusion", step=b["step"] + 1,
                                seq=FORGED_SEQ + i, t_wall=time.time(), uav_id=uav_id,
                                waypoint=(b["position"][0] + step_m * math.cos(h),
                                          b["position"][1] + step_m * math.sin(h)),
                                heading=h, term=-1)))
    token = session.liveliness().declare_token(keys.alive("injector", uav_id))
    time.sleep(0.05)  # (the reliable queue drains before the session closes)
    token.undeclare()
    print(f"swarm inject: sent {count} stale-term orders to uav {uav_id}", file=sys.stderr)
    return 0
