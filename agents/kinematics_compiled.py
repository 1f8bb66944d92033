"""``kinematics.follow`` for every UAV of many missions at once, compiled (numba): the
batched Monte Carlo's kinematics (``swarm.sim.batch``), in ``follow``'s floats: the C
library's cos, sin and atan2 (which Python's ``math`` calls), Python's float modulo (numba's
``%`` is CPython's). One value is not: CPython's ``math.hypot`` is its own algorithm, not the
C library's, and may differ in the last bit, so a command whose waypoint lies within a
billionth of the tolerance from the reached point is left to ``follow`` itself.
"""

from __future__ import annotations

import math

from numba import njit

from agents.kinematics import POSITION_TOL_M

FEASIBLE, CLIPPED, UNDECIDED = 0, 1, 2


@njit(inline="always")
def wrap(angle):
    """``kinematics.wrap``: the angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@njit(inline="always")
def follow_one(x, y, heading, wx, wy, cmd, step_m, max_turn_rad):
    """(x, y, heading, outcome) after one step towards the waypoint (wx, wy) commanded with
    heading ``cmd``: ``follow`` for one UAV."""
    turn = wrap(cmd - heading)
    off = math.hypot(x + step_m * math.cos(cmd) - wx, y + step_m * math.sin(cmd) - wy)
    turn_ok = abs(turn) <= max_turn_rad * (1 + 1e-9)
    if turn_ok and abs(off - POSITION_TOL_M) <= 1e-9 * POSITION_TOL_M:
        return x, y, heading, UNDECIDED
    if turn_ok and off <= POSITION_TOL_M:
        return wx, wy, cmd, FEASIBLE
    want = wrap(math.atan2(wy - y, wx - x) - heading)
    new_heading = heading + max(-max_turn_rad, min(max_turn_rad, want))
    return (x + step_m * math.cos(new_heading), y + step_m * math.sin(new_heading),
            new_heading, CLIPPED)


@njit(cache=True, nogil=True)
def follow_all(pos, head, waypoints, commands, step_m, max_turn_rad, outcome):
    """Every UAV (R, N) flies one step: pos (R, N, 2) and head (R, N) updated in place,
    ``outcome`` (R, N) set to FEASIBLE, CLIPPED or UNDECIDED (left as it was: the caller
    runs ``follow``)."""
    runs, n = head.shape
    for r in range(runs):
        for a in range(n):
            x, y, h, o = follow_one(pos[r, a, 0], pos[r, a, 1], head[r, a],
                                    waypoints[r, a, 0], waypoints[r, a, 1], commands[r, a],
                                    step_m, max_turn_rad)
            pos[r, a, 0], pos[r, a, 1], head[r, a], outcome[r, a] = x, y, h, o
