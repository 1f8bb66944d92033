"""Two recordings of the same seed and schedule, step by step: the same history or not.

What is compared is what a lockstep run determines: at every step, the estimate (mean, P,
information), its members, the samples it fused (each by its content: UAV, step, pose, RSS,
and its sequence number) and the waypoints given for the next step. What is not: bus times,
wall clocks, the order messages were recorded in, events' texts. The first difference is
named by step and key, as ``swarm check --same-as`` prints it.
"""

from __future__ import annotations

from logs.history import History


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


def first_difference(a: History, b: History) -> dict | None:
    """None when ``a`` and ``b`` decided the same at every step; else the first step and key
    where they differ, with both values."""
    ha, hb = step_history(a), step_history(b)
    for k in sorted(set(ha) | set(hb)):
        if k not in ha or k not in hb:
            return {"step": k, "key": f"swarm/{a.run_id}/fusion/estimate",
                    "what": "step missing in " + ("the first" if k not in ha else "the second"),
                    "a": None, "b": None}
        da, db = ha[k], hb[k]
        if da["members"] != db["members"]:  # the causes first: who, and what was fused
            return {"step": k, "key": f"swarm/{a.run_id}/fusion/estimate", "what": "members",
                    "a": da["members"], "b": db["members"]}
        for j in sorted(set(da["fused"]) | set(db["fused"])):
            if da["fused"].get(j) != db["fused"].get(j):
                return {"step": k, "key": f"swarm/{a.run_id}/uav/{j}/rss",
                        "what": f"fused sample of uav {j}", "a": da["fused"].get(j),
                        "b": db["fused"].get(j)}
        if da["estimate"] != db["estimate"]:
            return {"step": k, "key": f"swarm/{a.run_id}/fusion/estimate", "what": "estimate",
                    "a": da["estimate"], "b": db["estimate"]}
        for j in sorted(set(da["waypoints"]) | set(db["waypoints"])):
            if da["waypoints"].get(j) != db["waypoints"].get(j):
                return {"step": k, "key": f"swarm/{a.run_id}/uav/{j}/waypoint",
                        "what": f"waypoint of uav {j} for step {k + 1}",
                        "a": da["waypoints"].get(j), "b": db["waypoints"].get(j)}
    return None


def describe(d: dict) -> str:
    return (f"step {d['step']} {d['key']}: {d['what']} differs" +
            (f" ({d['a']} vs {d['b']})" if d["a"] is not None or d["b"] is not None else ""))
