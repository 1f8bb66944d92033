"""What a run leaves: its summary (from the recording, as any reader would compute it) and
the promises an exit 0 makes ("complete", "lost 0"), checked."""

from __future__ import annotations

import math
import time
from pathlib import Path

from swarm.kernel.errors import SwarmError


def count_lost_goodbyes(loss: dict, due=()) -> dict:
    """``loss`` (``logs.analysis.loss_report``) with each goodbye that was due and is not in
    the recording counted as lost: its sender exited cleanly, so it published one."""
    for sender in sorted(due):
        per = loss["senders"].setdefault(sender, {"sent": 0, "recorded": 0, "lost": 0,
                                                  "declared": False})
        if not per["declared"]:
            per["sent"] += 1
            per["lost"] += 1
            per["goodbye_lost"] = True
            loss["lost"] += 1
    return loss


def run_summary(pieces: list[Path], sc, args, wall: float, first_step_s, interrupted: bool,
                goodbyes_due=(), rec=None) -> dict:
    from fusion.metrics import per_step_stats, steps_to_converge
    from logs.analysis import events_of, loss_report, members_of, result_of, trace_of
    from logs.reader import read_pieces

    mcap_path = pieces[0]
    rec = rec if rec is not None else read_pieces(pieces)
    res = result_of(rec)
    loss = count_lost_goodbyes(loss_report(rec), goodbyes_due)
    per = per_step_stats([res]) if res is not None else []
    out = {"uavs": sc.uavs.count, "runs": 1, "steps": sc.run.steps, "seed": sc.run.seed,
           "estimator": args.estimator, "planner": args.planner, "per_step": per,
           "final": ({"median_error_m": per[-1]["median_error_m"],
                      "frac_within_100m": per[-1]["frac_within_100m"],
                      "median_steps_to_100m": (lambda s: s if math.isfinite(s) else None)(
                          steps_to_converge(res.errors))} if per else {}),
           "wall_s": wall, "first_step_s": first_step_s, "mcap": str(mcap_path),
           "messages": len(rec.messages), "lost": loss["lost"], "loss": loss["senders"],
           "members": members_of(rec), "events": events_of(rec),
           "complete": rec.whole_run, "recording_problem": rec.problem,
           "pieces": [str(p) for p in pieces],
           "interrupted": interrupted, "mode": "realtime" if args.realtime else "lockstep"}
    if res is not None:
        out["truth"] = [float(v) for v in res.truth]
    if getattr(args, "trace", False):
        out["trace"] = trace_of(rec)
    if not getattr(args, "no_check", False):
        out["check"] = checked(rec)
    return out


def checked(rec) -> dict:
    """The checker's verdict on the run's recording (``logs.checks``, what ``swarm check``
    says of it), so that the run's word and the checker's are one: status, what it refutes,
    what it could not see."""
    from logs.checks import check

    try:
        v = check(rec).as_dict()
    except SwarmError as exc:  # nothing of the run could be checked
        return {"status": "unknown", "violations": [], "unknown": [str(exc)], "warnings": []}
    return {"status": v["status"], "violations": v["violations"][:20],
            "violation_count": len(v["violations"]), "unknown": v["unknown"],
            "warnings": v["warnings"]}


def check_promises(summary: dict, failures=()) -> None:
    """Exit 0 promises "complete" and "lost 0": a run that cannot keep them fails, with
    one line that says what was lost."""
    if summary["lost"]:
        who = ", ".join(f"{k} {v['lost']}" + (" (its goodbye)" if v.get("goodbye_lost") else "")
                        for k, v in sorted(summary["loss"].items()) if v.get("lost"))
        raise SwarmError(f"data lost: {summary['lost']} message(s) sent are not in the "
                         f"recording ({who}); see {summary['mcap']}")
    if not summary["complete"]:
        raise SwarmError(f"recording not complete: {summary['recording_problem']}")
    if failures:
        raise SwarmError(f"a fault was not healed: {failures[0]}")
    verdict = summary.get("check")
    if verdict is not None and verdict["status"] == "failed":
        v = verdict["violations"][0]
        raise SwarmError(f"the checker refutes the run: {v['check']} step {v['step']}: "
                         f"{v['text']} ({verdict['violation_count']} violation(s); swarm check "
                         f"{summary['mcap']} names them)")


def summarize(mission) -> dict:
    """The summary of a finished ``Mission`` from its recording (every piece), and its report
    (a report that could not be written is ``report_error``: the run does not exit 0)."""
    wall = time.perf_counter() - mission.t_start
    from logs.reader import read_pieces

    pieces = [p for p in mission.pieces or [mission.mcap_path] if p.exists()]
    # every piece: a recorder killed early leaves most of the run in later ones
    rec = read_pieces(pieces)
    summary = run_summary(pieces, mission.sc, mission.args, wall, mission.first_step_s,
                          mission.interrupted, mission.goodbyes_due, rec=rec)
    summary["security"] = security_of(mission.args, mission.log_path)
    if mission.live.metrics is not None:  # (--metrics: served until the end)
        mission.live.metrics.set_lost(summary["lost"])
    if not mission.args.no_report:
        from logs.run_report import report_recording

        try:
            rec.path = mission.mcap_path
            summary["report"] = [str(p) for p in report_recording(rec, mission.out,
                                                                   json_mode=True)]
        except (OSError, SwarmError) as exc:  # said, and the exit code is not 0
            summary["report_error"] = str(exc)
    return summary


def security_of(args, log_path: Path) -> dict:
    """What the bus was, and (--secure) what its routers refused, from their own lines in
    the run's log (``swarm router --log-denials``: one line per refusal)."""
    from collections import Counter

    from swarm.runtime.router import DENIED_PREFIX, REFUSED_PREFIX

    if not getattr(args, "secure", False):
        return {"mode": "open"}
    by, links = Counter(), 0
    try:
        text = Path(log_path).read_text(errors="replace")
    except OSError:
        return {"mode": "tls-acl", "denied": None, "refused_links": None}
    for line in text.splitlines():
        if DENIED_PREFIX in line:
            who = line.split(DENIED_PREFIX, 1)[1].split()
            by[who[0] if who else "?"] += 1
        elif REFUSED_PREFIX in line:
            links += 1
    return {"mode": "tls-acl", "denied": sum(by.values()), "denied_by": dict(by),
            "refused_links": links}
