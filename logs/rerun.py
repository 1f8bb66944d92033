"""``swarm rerun FILE``: feed the recorded RSS samples to a fresh fusion engine, offline.

For each recorded step it fuses exactly the samples the live fusion fused (the estimate's
``fused`` list names them by UAV id and sequence number), then compares the estimate, P and
the planned waypoints with the recorded ones, bit for bit. ``--estimator``/``--planner`` make
it a counterfactual: what another estimator would have made of the same measurements,
reported side by side with the recorded run (waypoints are then not compared: the UAVs flew
the recorded path).

It reads the run's ``History``: a message that is not valid for its key, or not the run's, is
named and left out (it cannot be the fusion's); a step whose estimate is missing, or a fused
sample that is not in the recording, makes the comparison impossible past it, which is a
``RecordingError`` (exit 2), never "identical".
"""

from __future__ import annotations

import numpy as np

from fusion.engine import FusionEngine, Sample
from logs.analysis import history_of, scenario_of
from swarm.kernel.errors import RecordingError


def rerun(rec, estimator: str | None = None, planner: str | None = None) -> dict:
    return rerun_history(history_of(rec), scenario_of(rec), str(rec.path), estimator, planner)


def rerun_history(h, sc, path: str, estimator: str | None = None,
                  planner: str | None = None) -> dict:
    """``rerun`` of a run's ``History`` (``path`` names it in errors and in the result)."""
    if sc is None:
        raise RecordingError(f"{path}: no scenario recorded (no truth message, no metadata)")
    ests = recorded_estimates(h, path)
    first = next(iter(ests.values()))
    rec_est, rec_plan = first.estimator, first.planner
    est_name = estimator or rec_est
    plan_name = planner or rec_plan
    counterfactual = (est_name, plan_name) != (rec_est, rec_plan)
    samples = h.samples()
    waypoints = h.waypoints()
    t = h.truth()
    truth = np.array(t.source, float) if t is not None else None
    engine = FusionEngine(sc, est_name, plan_name, sc.run.seed)
    first_diff = None
    rows = []
    compared = {"estimates": 0, "waypoints": 0, "waypoints_not_recorded": 0}
    for k, e in ests.items():
        batch = fused_batch(e, samples, path)
        engine.update(k, batch)
        mine = [float(v) for v in engine.estimate]
        row = {"step": k, "recorded": list(e.estimate), "rerun": mine}
        if truth is not None:
            row["recorded_error_m"] = float(np.linalg.norm(np.array(e.estimate) - truth))
            row["rerun_error_m"] = float(np.linalg.norm(np.array(mine) - truth))
        rows.append(row)
        if not counterfactual:
            compared["estimates"] += 1
            diff = compare_step(engine, e, k, batch, waypoints, compared,
                                plans=k < sc.run.steps)  # the last step is not planned after
            first_diff = first_diff or diff
    return {"file": path, "recorded": {"estimator": rec_est, "planner": rec_plan},
            "rerun": {"estimator": est_name, "planner": plan_name},
            "counterfactual": counterfactual, "steps": len(ests), "compared": compared,
            "identical": (first_diff is None) if not counterfactual else None,
            "first_difference": first_diff, "per_step": rows,
            "skipped": {"count": len(h.problems), "first": [str(p) for p in h.problems[:5]]}}


def recorded_estimates(h, path: str) -> dict:
    """The fusion's last estimate of every step, from step 1 on without a gap (a state
    cannot be re-computed past a step it does not have)."""
    ests = h.last_estimate_per_step()
    unreadable = [p for p in h.problems if p.topic.endswith("/fusion/estimate")]
    hint = f" (unreadable: {unreadable[0]})" if unreadable else ""
    if not ests:
        raise RecordingError(f"{path}: no fused estimates recorded{hint}")
    missing = [k for k in range(1, max(ests) + 1) if k not in ests]
    if missing:
        raise RecordingError(f"{path}: no readable estimate of step {missing[0]}, so the "
                             f"fusion's state cannot be re-computed past it{hint}")
    return ests


def fused_batch(e, samples: dict, path: str) -> list:
    """The samples estimate ``e`` lists as fused, as the engine takes them."""
    batch = []
    for ref in e.fused:
        s = samples.get((ref.uav_id, ref.seq))
        if s is None:
            raise RecordingError(f"{path}: step {e.step} fused uav {ref.uav_id} seq "
                                 f"{ref.seq}, which is not in the recording")
        batch.append(Sample(s.uav_id, tuple(s.position), s.heading, s.rss_db))
    return batch


def compare_step(engine, e, k: int, batch: list, waypoints: dict, compared: dict,
                 plans: bool) -> dict | None:
    """The first difference between the re-computed step ``k`` and the recorded one (its
    estimate and covariance, its channel posterior, then with ``plans`` its waypoints, each
    counted in ``compared``); None when they agree bit for bit."""
    mine = [float(v) for v in engine.estimate]
    mine_p = [[float(v) for v in row] for row in engine.covariance]
    recorded_p = [list(r) for r in e.P]
    diff = None
    if mine != list(e.estimate) or mine_p != recorded_p:
        diff = {"step": k, "what": "estimate", "recorded": list(e.estimate),
                "rerun": mine, "recorded_P": recorded_p, "rerun_P": mine_p}
    if diff is None and e.nuisance:
        again = {n: list(v) for n, v in engine.nuisance().items()}
        if again != {n: list(v) for n, v in e.nuisance.items()}:
            diff = {"step": k, "what": "channel-parameter posterior",
                    "recorded": dict(e.nuisance), "rerun": again}
    if not plans:
        return diff
    for j, cmd in engine.plan(k, batch).items():
        w = waypoints.get((k + 1, j))
        if w is None:
            compared["waypoints_not_recorded"] += 1
            continue
        compared["waypoints"] += 1
        if diff is None and (list(cmd.waypoint) != list(w.waypoint) or
                             cmd.heading != w.heading):
            diff = {"step": k, "what": f"waypoint of uav {j} for step {k + 1}",
                    "recorded": [*w.waypoint, w.heading], "rerun": [*cmd.waypoint, cmd.heading]}
    return diff
