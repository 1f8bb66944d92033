"""Invariants of what the fusion fused: recorded, once, from members, step after step."""

from __future__ import annotations

from collections import Counter

from logs.checks.base import invariant
from logs.checks.view import SLACK_S, step_ranges


@invariant("acknowledged_recorded")
def acknowledged_recorded(view, res) -> None:
    """Every sample an estimate lists as fused is in the recording (the set checker's
    lost = {}). In a file that is not whole, a missing one may be in the part not read."""
    acked = 0
    for k, e in view.ests.items():
        for ref in e.fused:
            acked += 1
            if (ref.uav_id, ref.seq) in view.samples:
                continue
            text = (f"step {k} fused uav {ref.uav_id}'s sample {ref.seq}, which is not in the "
                    "recording")
            if view.whole:
                res.fail(k, view.keys.rss(ref.uav_id), ref.seq, text)
            else:
                res.cannot_see(f"{text} (the file is not whole: lost or unread)")
    res.detail = f"{acked} acknowledged samples, all recorded"


@invariant("fused_once")
def fused_once(view, res) -> None:
    """No sample fused at two steps, no UAV fused twice in one step."""
    first_step = {}
    for k, e in view.ests.items():
        seen = set()
        for ref in e.fused:
            key = view.keys.rss(ref.uav_id)
            if ref.uav_id in seen:
                res.fail(k, key, ref.seq, f"step {k} fused two samples of uav {ref.uav_id}")
            seen.add(ref.uav_id)
            where = first_step.setdefault((ref.uav_id, ref.seq), k)
            if where != k:
                res.fail(k, key, ref.seq, f"uav {ref.uav_id}'s sample {ref.seq} fused at step "
                                          f"{where} and again at step {k}")
    res.detail = f"{len(first_step)} samples, each fused once"


@invariant("members_only")
def members_only(view, res) -> None:
    """A fused UAV held its liveliness token while its step was gathered (the recorded tokens
    say so, not the estimate's own member list). Steps the recording was blind for are
    unknown."""
    slack = SLACK_S * 1e9
    prev, checked, blind = None, 0, []
    for k, t in sorted(view.first_estimate_time.items()):
        start = (prev if prev is not None else t) - slack
        prev = t
        if k not in view.ests:
            continue
        if view.blind_at(t):
            blind.append(k)
            continue
        wrong = []
        for ref in view.ests[k].fused:
            checked += 1
            spans = view.token_spans.get(ref.uav_id, [])
            if not any(up <= t + slack and down >= start for up, down in spans):
                wrong.append(ref)
        if wrong and (view.near_unseen(t) or view.near_unseen(start)):
            blind.append(k)  # a token change the recording did not see may explain it
            continue
        for ref in wrong:
            res.fail(k, view.keys.rss(ref.uav_id), ref.seq,
                     f"step {k} fused uav {ref.uav_id}, which held no liveliness token "
                     "while the step was gathered")
    if blind:
        res.cannot_see(f"steps {step_ranges(blind)}: the recording did not see the tokens "
                       "then (a fault on the recorder or the router, or a gap between "
                       "pieces)")
    res.detail = f"{checked} fused samples, each from a UAV holding its token"


@invariant("steps")
def steps(view, res) -> None:
    """The fusion's steps advance by one, without gaps; a step published again (for a joiner,
    or by a resumed fusion) is the same estimate."""
    latest, top = {}, 0
    for e in view.history.estimates():
        est = e.msg
        if est.step > top + 1:
            for missing in range(top + 1, est.step):
                res.fail(missing, e.topic, est.seq,
                         f"no estimate of step {missing} (from step {top} to {est.step})")
        if est.step in latest:
            a = latest[est.step]
            if (a.estimate, a.P, [(f.uav_id, f.seq) for f in a.fused]) != \
                    (est.estimate, est.P, [(f.uav_id, f.seq) for f in est.fused]):
                res.fail(est.step, e.topic, est.seq,
                         f"step {est.step} published again with a different estimate "
                         f"(seq {a.seq} then {est.seq})")
        elif est.step < top:
            res.fail(est.step, e.topic, est.seq, f"step {est.step} published after step {top}")
        latest.setdefault(est.step, est)
        top = max(top, est.step)
    res.detail = f"steps 0..{top}, each once"



@invariant("members_heard")
def members_heard(view, res) -> None:
    """A member is heard: a UAV that was a member of two or more steps and published on its
    RSS key had a sample fused. One whose every sample was refused (a sender name that is
    not its own, a message its key's schema refuses) is a UAV the swarm flew blind with,
    however well the rest went."""
    member_of: dict[int, list[int]] = {}
    for k, e in view.ests.items():
        for j in e.members:
            member_of.setdefault(j, []).append(k)
    fused = {ref.uav_id for e in view.ests.values() for ref in e.fused}
    sent = Counter(s.uav_id for s in view.samples.values())
    refused: dict[int, list] = {}
    for p in view.history.problems:
        parts = p.topic.split("/")
        if len(parts) == 5 and parts[2] == "uav" and parts[4] == "rss" and parts[3].isdigit():
            refused.setdefault(int(parts[3]), []).append(p)
    for j, steps in sorted(member_of.items()):
        bad = refused.get(j, [])
        if j in fused or len(steps) < 2 or not (sent[j] or bad):
            continue
        why = f"; {len(bad)} of them not valid on its key: {bad[0].reason}" if bad else ""
        res.fail(steps[0], view.keys.rss(j), bad[0].sequence if bad else None,
                 f"uav {j} was a member of steps {step_ranges(steps)} but none of its "
                 f"{sent[j] + len(bad)} samples was fused{why}")
    res.detail = f"{len(member_of)} members, each with samples fused"


@invariant("nothing_after_end")
def nothing_after_end(view, res) -> None:
    """Nothing of the mission after its end: no sample, waypoint or estimate for a step past
    the mission's last (the final estimate's ``mission_steps``) recorded after the final
    estimate. (One stamped with such a step while the mission ran is a forgery or garbage
    the gate refused and counted: hostile input, not the swarm's doing after its end.)"""
    finals = [e for e in view.history.estimates()
              if e.msg.mission_steps and e.msg.step == e.msg.mission_steps]
    if not finals:
        res.detail = "no final estimate: nothing to hold anything against"
        return
    last = max(e.msg.mission_steps for e in finals)
    t_end = min(e.log_time for e in finals)
    late = [(e.msg.step, e) for e in view.history.entries
            if e.kind in ("rss", "waypoint", "estimate") and e.msg.step > last
            and e.log_time > t_end]
    for step, e in late[:50]:
        res.fail(step, e.topic, e.msg.seq, f"{e.kind} for step {step} from {e.msg.sender}, "
                                           f"after the mission's last step {last}")
    res.detail = f"nothing past step {last}"
