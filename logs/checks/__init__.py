"""``swarm check``: invariants over a run's recorded history, one function each.

Like a Jepsen checker it reads the recorded history and never the system's own counters or
verdicts (an estimate's ``rejected`` counts, a ``bye``'s claims, the launcher's "lost 0"), so
it can disagree with the system; where the system's own events would excuse something (a
loiter, a clipped command, an infeasible plan), the claim is checked against the recording
first. Each invariant returns ok, failed or unknown (``logs.checks.base``); a violation names
the check, the step, the key and the sequence number it is about.

Invariants, in the order they run (their modules). These hold for any UAV and any fusion,
ours or a program of another language (the stdio protocol, a native node):
- ``recording``, ``complete``, ``waypoints_recorded`` (recording.py): the file read whole
  (a cut last piece: unknown past the cut; a damaged chunk or a missing piece: failed), the
  mission to its last step, every waypoint the fusion gave on file;
- ``schedule`` (schedule.py): every scheduled fault injected, every window healed;
- ``acknowledged_recorded``, ``fused_once``, ``members_only``, ``steps``, ``members_heard``,
  ``nothing_after_end`` (fusion.py): each sample fused at most once, only from members, one
  estimate per step, a live member heard, nothing past the mission's last step;
- ``membership`` (membership.py): members follow the recorded liveliness;
- ``speed_turn``, ``distance``, ``flew_waypoint``, ``commanded_feasible`` (motion.py): the
  flown paths within the limits, a feasible waypoint flown, every command flyable;
- ``rss_plausible`` (sensing.py): every sample, and each UAV's mean, within 6 sigma of the
  channel model;
- ``single_leader``, ``failover`` (leadership.py): one leader per term, a failover led on.
These hold only for the built-in fusion, and say "not applicable" of a foreign one:
- ``refusion`` (refusion.py): bit-for-bit re-fusion; ``standby_state`` (leadership.py): a
  standby's state equal to the leader's; ``nees`` (refusion.py): consistency (a warning).

To add one: a function ``name(view, res)`` in one of these modules (or a new one imported
below), decorated with ``@invariant("name")``; it reads ``view`` (``logs.checks.view``) and
calls ``res.fail(...)`` for what it refutes and ``res.cannot_see(...)`` for what it cannot see.
"""

from __future__ import annotations

# importing a module registers its invariants; this order is the order they run and print
from logs.checks import recording
from logs.checks import schedule
from logs.checks import fusion
from logs.checks import membership
from logs.checks import motion
from logs.checks import sensing
from logs.checks import refusion
from logs.checks import leadership
from logs.checks.base import FAILED, INVARIANTS, OK, UNKNOWN, Result, Verdict, run_checks
from logs.checks.view import RunView
from swarm.kernel.errors import RecordingError, Undecided

__all__ = ["FAILED", "INVARIANTS", "OK", "UNKNOWN", "Result", "RunView", "Verdict", "check",
           "run_checks", "fusion", "leadership", "membership", "motion", "recording",
           "refusion", "schedule", "sensing"]


def check(rec, names=None) -> Verdict:
    """The verdict on a recording (its pieces merged by ``logs.reader.read_pieces``)."""
    view = RunView.of(rec)
    if not view.history.estimates() and not rec.complete:
        raise Undecided(f"UNKNOWN: {rec.path}: {rec.problem}, before any fusion estimate: "
                        "nothing of the run can be checked")
    if view.run is None or not view.history.estimates():
        raise RecordingError(f"{rec.path}: not a swarm recording (no fusion estimates of any run)")
    if view.scenario is None:
        raise RecordingError(f"{rec.path}: no scenario recorded: the limits cannot be checked")
    verdict = run_checks(view, names)
    verdict.security = SECURITY.get(rec.metadata.get("swarm.run", {}).get("security"),
                                    "not recorded (a recording of an earlier version)")
    return verdict


SECURITY = {"open": "open: plain TCP, no certificates, no access control",
            "tls-acl": "tls-acl: TLS on every link, a certificate per process, access control"}
