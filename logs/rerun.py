"""``swarm rerun FILE``: feed the recorded RSS samples to a fresh fusion engine, offline.

For each recorded step it fuses exactly the samples the live fusion fused (the estimate's
``fused`` list names them by UAV id and sequence number), then compares the estimate, P and
the planned waypoints with the recorded ones, bit for bit. Exit 0 when identical, 1 with the
first difference. ``--estimator``/``--planner`` make it a counterfactual: what another
estimator would have made of the same measurements, reported side by side with the recorded
run (waypoints are then not compared: the UAVs flew the recorded path).
"""

from __future__ import annotations


import numpy as np

from fusion.engine import FusionEngine, Sample
from logs.analysis import decoded, sample_index, scenario_of
from swarm.kernel.errors import RecordingError


def _last_per_step(estimates):
    out = {}
    for e in estimates:
        if isinstance(e.get("step"), int) and e["step"] >= 1 and e.get("sender") == "fusion":
            out[e["step"]] = e
    return [out[k] for k in sorted(out)]


def rerun(rec, estimator: str | None = None, planner: str | None = None) -> dict:
    sc = scenario_of(rec)
    if sc is None:
        raise RecordingError(f"{rec.path}: no scenario recorded (no truth message, no metadata)")
    ests = _last_per_step(decoded(rec, "/fusion/estimate"))
    if not ests:
        raise RecordingError(f"{rec.path}: no fused estimates recorded")
    rec_est, rec_plan = ests[0].get("estimator", "grid"), ests[0].get("planner", "fim")
    est_name = estimator or rec_est
    plan_name = planner or rec_plan
    counterfactual = (est_name, plan_name) != (rec_est, rec_plan)
    samples = sample_index(rec)
    waypoints = {}
    for w in decoded(rec, "/waypoint"):
        if w.get("sender") == "fusion":
            waypoints[(w.get("step"), w.get("uav_id"))] = w
    truths = decoded(rec, "/truth")
    truth = np.array(truths[0]["source"], float) if truths else None
    engine = FusionEngine(sc, est_name, plan_name, sc.run.seed)
    first_diff = None
    rows = []
    compared = {"estimates": 0, "waypoints": 0}
    for e in ests:
        k = e["step"]
        batch = []
        for ref in e.get("fused", []):
            s = samples.get((int(ref[0]), int(ref[1])))
            if s is None:
                raise RecordingError(f"{rec.path}: step {k} fused uav {ref[0]} seq {ref[1]}, "
                                     "which is not in the recording")
            batch.append(Sample(int(s["uav_id"]), tuple(s["position"]), float(s["heading"]),
                                float(s["rss_db"])))
        engine.update(k, batch)
        mine = [float(v) for v in engine.estimate]
        mine_p = [[float(v) for v in row] for row in engine.covariance]
        row = {"step": k, "recorded": list(e["estimate"]), "rerun": mine}
        if truth is not None:
            row["recorded_error_m"] = float(np.linalg.norm(np.array(e["estimate"]) - truth))
            row["rerun_error_m"] = float(np.linalg.norm(np.array(mine) - truth))
        rows.append(row)
        if counterfactual:
            continue
        compared["estimates"] += 1
        recorded_p = [list(r) for r in e["P"]]
        if first_diff is None and (mine != list(e["estimate"]) or mine_p != recorded_p):
            first_diff = {"step": k, "what": "estimate", "recorded": list(e["estimate"]),
                          "rerun": mine, "recorded_P": e["P"], "rerun_P": mine_p}
        if k < sc.run.steps:  # the live fusion plans after every step but the last
            for j, cmd in engine.plan(k, batch).items():
                w = waypoints.get((k + 1, j))
                if w is None:
                    continue  # not recorded (e.g. the run ended): nothing to compare
                compared["waypoints"] += 1
                if first_diff is None and (list(cmd.waypoint) != list(w["waypoint"]) or
                                           cmd.heading != w["heading"]):
                    first_diff = {"step": k, "what": f"waypoint of uav {j} for step {k + 1}",
                                  "recorded": [*w["waypoint"], w["heading"]],
                                  "rerun": [*cmd.waypoint, cmd.heading]}
    return {"file": str(rec.path), "recorded": {"estimator": rec_est, "planner": rec_plan},
            "rerun": {"estimator": est_name, "planner": plan_name},
            "counterfactual": counterfactual, "steps": len(ests), "compared": compared,
            "identical": (first_diff is None) if not counterfactual else None,
            "first_difference": first_diff, "per_step": rows}
