"""UAV kinematics: constant speed, limited turn (paper eq. 11-12). Pure, math only.

A UAV is commanded with a waypoint and the heading that reaches it. A feasible command
(turn within the limit, waypoint one step ahead along that heading) is followed exactly, so
the UAV lands bit for bit where the planner put it. An infeasible one is never obeyed
blindly: the UAV turns towards the waypoint as far as it may and flies one step.
"""

from __future__ import annotations

import math

POSITION_TOL_M = 1e-3  # the commanded waypoint may be off its heading by rounding only


def wrap(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def advance(position, heading: float, step_m: float) -> tuple[float, float]:
    return (position[0] + step_m * math.cos(heading), position[1] + step_m * math.sin(heading))


def follow(position, heading: float, waypoint, cmd_heading: float, step_m: float,
           max_turn_rad: float):
    """Fly one step towards a commanded waypoint.

    Returns ``(new_position, new_heading, problem)``: ``problem`` is None for a feasible
    command, else a short text saying why the command was clipped.
    """
    turn = wrap(cmd_heading - heading)
    reach = advance(position, cmd_heading, step_m)
    off = math.hypot(reach[0] - waypoint[0], reach[1] - waypoint[1])
    if abs(turn) <= max_turn_rad * (1 + 1e-9) and off <= POSITION_TOL_M:
        return (float(waypoint[0]), float(waypoint[1])), float(cmd_heading), None
    bearing = math.atan2(waypoint[1] - position[1], waypoint[0] - position[0])
    want = wrap(bearing - heading)
    new_heading = heading + max(-max_turn_rad, min(max_turn_rad, want))
    problem = (f"turn {math.degrees(turn):.1f} deg exceeds {math.degrees(max_turn_rad):.1f}"
               if abs(turn) > max_turn_rad * (1 + 1e-9) else
               f"waypoint {off:.1f} m off a {step_m:.1f} m step")
    return advance(position, new_heading, step_m), new_heading, problem


def loiter(position, heading: float, step_m: float, max_turn_rad: float):
    """Safe behaviour without a fresh command: keep turning left at the maximum rate."""
    new_heading = heading + max_turn_rad
    return advance(position, new_heading, step_m), new_heading
