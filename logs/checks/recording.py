"""Invariants about the recording itself: read whole, the mission to its end, every order
the fusion gave on file."""

from __future__ import annotations

from logs.checks.base import invariant


@invariant("recording")
def recording(view, res) -> None:
    """Every chunk is read; a file cut before its footer is checked up to the cut, and what
    may lie past the cut is unknown."""
    for d in view.damaged:
        res.fail(None, view.path, None, f"damaged: {d} (the checks saw only the rest)")
    for n in view.missing_pieces:
        res.fail(None, view.path, None, f"piece {n} of the run is not among the files given "
                 "(a later piece is)")
    if not view.footer_seen:
        res.cannot_see(f"the recording is cut ({view.cut or 'no footer'}): what came after "
                       "the cut")
    res.detail = "every chunk read, footer seen" + (
        f" (cut pieces continued by later ones: {'; '.join(view.earlier_cuts)})"
        if view.earlier_cuts else "")


@invariant("complete")
def complete(view, res) -> None:
    """The recording holds the mission from step 1 to its last step (the scenario's steps,
    or the step at which the fusion said it converged)."""
    steps = view.scenario.run.steps
    ests = view.ests
    last = max(ests) if ests else 0
    converged = [e.step for e in view.history.events()
                 if e.kind == "converged" and e.sender == "fusion"]
    end = min([steps] + converged)
    if last < end:
        res.fail(last + 1, view.keys.estimate, None,
                 f"the recording ends at step {last} of {end}: a piece is missing, or the "
                 "mission did not finish")
    res.detail = f"steps 1..{last} of {end}"


@invariant("waypoints_recorded")
def waypoints_recorded(view, res) -> None:
    """After every step but the last, the fusion's waypoint for every UAV it fused is in the
    recording (the refusion check compares them; one that is missing cannot be checked)."""
    have = view.history.waypoints()
    end = view.scenario.run.steps
    checked = 0
    for k, e in view.ests.items():
        if k >= end:
            continue
        for ref in e.fused:
            checked += 1
            if (k + 1, ref.uav_id) not in have:
                res.fail(k + 1, view.keys.waypoint(ref.uav_id), None,
                         f"no waypoint of step {k + 1} for uav {ref.uav_id} in the recording, "
                         f"although step {k} fused it")
    res.detail = f"{checked} waypoints, all recorded"
