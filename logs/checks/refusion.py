"""The fusion's numbers: re-fused offline bit for bit, and (indicatively) consistent."""

from __future__ import annotations

import math

from logs.checks.base import invariant
from swarm.kernel.errors import RecordingError
from swarm.kernel.events import detail_of


@invariant("refusion")
def refusion(view, res) -> None:
    """Every estimate and waypoint is what an offline re-fusion of the recorded samples
    gives, bit for bit; a waypoint not recorded was not compared (``waypoints_recorded``
    names it)."""
    from logs.rerun import rerun_history

    program = foreign_fusion(view)
    if program:
        res.detail = (f"not applicable: the fusion is a program of another language "
                      f"({program}); its estimates are its own (the invariants of any fusion "
                      "still hold)")
        return
    try:
        out = rerun_history(view.history, view.scenario, view.path)
    except RecordingError as exc:
        res.fail(None, view.keys.estimate, None, f"cannot re-fuse the recording: {exc}")
        return
    d = out["first_difference"]
    if d is not None and not same_numerics(view):
        res.cannot_see(
            f"re-fusing here differs at step {d['step']} ({d['what']}), but the recording was "
            f"fused {elsewhere(view)}: bit for bit is a promise of one machine's floating "
            "point (check it where it was fused)")
        return
    if d is not None:
        est = view.ests.get(d["step"])
        res.fail(d["step"], view.keys.estimate, est.seq if est is not None else None,
                 f"step {d['step']}: the recorded {d['what']} {d['recorded']} is not what "
                 f"re-fusing the recorded samples gives {d['rerun']}")
        return
    c = out["compared"]
    res.detail = f"{c['estimates']} estimates and {c['waypoints']} waypoints, bit for bit"
    if c["waypoints_not_recorded"]:
        res.cannot_see(f"{c['waypoints_not_recorded']} planned waypoints are not in the "
                       "recording, so they could not be compared")


def foreign_fusion(view) -> str | None:
    """The command line of the fusion, when it was a program of another language."""
    for e in view.history.events():
        d = detail_of(e) if e.sender == "fusion" and e.kind == "start" else None
        if d is not None and d.program:
            return " ".join(d.program)
    return None


def same_numerics(view) -> bool:
    """Every fusion of the run computed with this machine's floating point."""
    from fusion.numerics import fingerprint

    return bool(view.numerics) and all(n == fingerprint() for n in view.numerics)


def elsewhere(view) -> str:
    from fusion.numerics import fingerprint

    if not view.numerics:
        return "where no numerics fingerprint was recorded (before 0.2)"
    return (f"with numerics {', '.join(view.numerics)}, and this machine's are "
            f"{fingerprint()}")


@invariant("nees", warning=True)
def nees(view, res) -> None:
    """The run's mean NEES within the chi-square band of a consistent filter (a warning)."""
    from fusion.metrics import nees as nees_of

    program = foreign_fusion(view)
    if program:
        res.detail = (f"not applicable: the fusion is a program of another language "
                      f"({program}): whether its covariance is honest is its own business")
        return
    truth = view.history.truth()
    if truth is None or not view.ests:
        res.cannot_see("no truth recorded")
        res.detail = "nees: no truth recorded"
        return
    values = [float(nees_of(e.estimate, e.P, truth.source)) for e in view.ests.values()]
    values = [v for v in values if math.isfinite(v)]
    if not values:
        res.detail = "no finite NEES"
        return
    k = len(values)
    mean = sum(values) / k
    lo, hi = chi2_band(2 * k)
    res.detail = (f"mean NEES {mean:.2f} over {k} steps; 95 % band of a consistent filter "
                  f"[{lo / k:.2f}, {hi / k:.2f}] (steps are correlated: indicative)")
    if not lo / k <= mean <= hi / k:
        res.fail(None, view.keys.estimate, None, res.detail)


def chi2_band(dof: int, z: float = 1.959964) -> tuple[float, float]:
    """2.5 % and 97.5 % points of chi-square with ``dof`` degrees of freedom
    (Wilson-Hilferty: within a percent for dof >= 10)."""
    def point(sign):
        c = 2.0 / (9.0 * dof)
        return dof * max(1.0 - c + sign * z * math.sqrt(c), 0.0) ** 3

    return point(-1), point(+1)
