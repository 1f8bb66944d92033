"""Two recordings of the same seed and schedule, step by step: the same history or not.

What is compared is what a lockstep run determines: at every step, the estimate (mean, P,
information), its members, the samples it fused (each by its content: UAV, step, pose, RSS,
and its sequence number) and the waypoints given for the next step. What is not: bus times,
wall clocks, the order messages were recorded in, events' texts. The first difference is
named by step and key, as ``swarm check --same-as`` prints it.
"""

from __future__ import annotations

from logs.history import History
from swarm.kernel.keys import Keys


def step_history(h: History) -> dict[int, dict]:
    """Step -> what the run decided at that step (the last estimate of each step)."""
    samples = h.samples()
    waypoints = h.waypoints()
    out = {}
    for k, e in h.last_estimate_per_step().items():
        fused = {}
        for ref in sorted(e.fused, key=lambda r: r.uav_id):
            s = samples.get((ref.uav_id, ref.seq))
            fused[ref.uav_id] = (ref.seq, None if s is None else
                                 (s.step, tuple(s.position), s.heading, s.rss_db))
        out[k] = {"estimate": (tuple(e.estimate), tuple(map(tuple, e.P)),
                               tuple(map(tuple, e.information))),
                  "members": tuple(sorted(e.members)), "fused": fused,
                  "waypoints": {j: (tuple(w.waypoint), w.heading)
                                for (s, j), w in sorted(waypoints.items()) if s == k + 1}}
    return out


def setup_difference(a: History, b: History, rec_a=None, rec_b=None) -> dict | None:
    """What two runs were given, before any step: a different seed or scenario is named
    first (their histories then differ from step 1, and for that reason)."""
    sa, sb = a.scenario(rec_a), b.scenario(rec_b)
    if sa is None or sb is None:
        return None
    if sa.run.seed != sb.run.seed:
        return {"step": None, "key": "scenario: run.seed", "what": "seed",
                "a": sa.run.seed, "b": sb.run.seed}
    da, db = sa.to_dict(), sb.to_dict()
    for section in sorted(set(da) | set(db)):
        xa, xb = da.get(section) or {}, db.get(section) or {}
        if not isinstance(xa, dict) or not isinstance(xb, dict):
            if xa != xb:
                return {"step": None, "key": f"scenario: {section}", "what": "scenario",
                        "a": xa, "b": xb}
            continue
        for key in sorted(set(xa) | set(xb)):
            if xa.get(key) != xb.get(key):
                return {"step": None, "key": f"scenario: {section}.{key}", "what": "scenario",
                        "a": xa.get(key), "b": xb.get(key)}
    return None


def first_difference(a: History, b: History) -> dict | None:
    """None when ``a`` and ``b`` decided the same at every step; else the first step and key
    where they differ, with both values."""
    ha, hb = step_history(a), step_history(b)
    keys = Keys(a.run_id)
    for k in sorted(set(ha) | set(hb)):
        if k not in ha or k not in hb:
            return {"step": k, "key": keys.estimate,
                    "what": "step missing in " + ("the first" if k not in ha else "the second"),
                    "a": None, "b": None, "missing_in": 0 if k not in ha else 1}
        da, db = ha[k], hb[k]
        for j in sorted(set(da["fused"]) | set(db["fused"])):  # the causes first
            if da["fused"].get(j) != db["fused"].get(j):
                return {"step": k, "key": keys.rss(j),
                        "what": f"fused sample of uav {j}", "a": da["fused"].get(j),
                        "b": db["fused"].get(j)}
        if da["estimate"] != db["estimate"]:
            return {"step": k, "key": keys.estimate, "what": "estimate",
                    "a": da["estimate"], "b": db["estimate"]}
        # An estimate is the tick of the next step: its members are who measures then (a
        # fault at the barrier before step k + 1 shows in them), as are its waypoints. A
        # difference there is step k + 1's, where the schedules first differ.
        if da["members"] != db["members"]:
            return {"step": k + 1, "key": keys.estimate,
                    "what": f"members at the tick of step {k + 1}",
                    "a": da["members"], "b": db["members"]}
        for j in sorted(set(da["waypoints"]) | set(db["waypoints"])):
            if da["waypoints"].get(j) != db["waypoints"].get(j):
                return {"step": k + 1, "key": keys.waypoint(j),
                        "what": f"waypoint of uav {j} for step {k + 1}",
                        "a": da["waypoints"].get(j), "b": db["waypoints"].get(j)}
    return None


def describe(d: dict) -> str:
    if d["step"] is None:  # what the runs were given
        return (f"not runs of one set-up: {d['key']} differs ({d['a']!r} vs {d['b']!r}); "
                "a history is the same only for the same seed and scenario")
    return (f"step {d['step']} {d['key']}: {d['what']} differs" +
            (f" ({d['a']} vs {d['b']})" if d["a"] is not None or d["b"] is not None else ""))
