"""Members follow the recorded liveliness."""

from __future__ import annotations

from logs.checks.base import invariant
from logs.checks.view import SLACK_S, step_ranges


@invariant("membership")
def membership(view, res) -> None:
    """A member holds a token; a UAV that held one for ``SLACK_S`` before an estimate is a
    member. While the recorder or the router was under a fault, or between the pieces of a
    recording, the recording cannot say: those estimates are unknown, and so is what looks
    wrong within ``SLACK_S`` of such a window (a token change in it may be what the fusion
    followed)."""
    slack = SLACK_S * 1e9
    checked, blind = 0, set()
    for e in view.history.estimates():
        t, est = e.log_time, e.msg
        if view.blind_at(t):
            blind.add(est.step)
            continue
        checked += 1
        wrong = []
        for j in est.members:
            spans = view.token_spans.get(j, [])
            if not any(up - slack <= t and down >= t - slack for up, down in spans):
                wrong.append(f"uav {j} is a member of step {est.step}'s estimate without a "
                             "liveliness token")
        for j, spans in view.token_spans.items():
            held = any(up <= t - slack and down >= t for up, down in spans)
            if held and j not in est.members:
                wrong.append(f"uav {j} held its token for {SLACK_S:g} s before step "
                             f"{est.step}'s estimate but is not a member")
        if wrong and view.near_unseen(t):
            blind.add(est.step)
            continue
        for text in wrong:
            res.fail(est.step, e.topic, est.seq, text)
    if blind:
        res.cannot_see(f"estimates of steps {step_ranges(blind)}: the recording did not see "
                       "the tokens then (a fault on the recorder or the router, or a gap "
                       "between pieces)")
    res.detail = f"{checked} estimates against the recorded tokens"
