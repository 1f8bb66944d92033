"""How a mission's steps are clocked, one object for the fusion and the UAVs.

``Lockstep``: the fusion is the clock. A step closes the moment every member's sample is in
(or a deadline passes), so a run does not depend on how fast the machine is and equals
``swarm sim``. ``RealTime`` is the same with the wall clock overridden, as SimPy's
``RealtimeEnvironment`` overrides one method of its ``Environment``: step k is measured at
``t0 + (k - 1) T / speed`` and closes just before the next, whoever is missing.
"""

from __future__ import annotations

import time


class Lockstep:
    realtime = False
    label = "lockstep"
    start_delay_s = 0.0  # from the fusion's start to its t0
    closes_when_complete = True  # a step ends once every member's sample is in
    repeats_ticks = True  # a member whose tick went astray is sent it again

    def __init__(self, period_s: float, speed: float = 1.0, pace_s: float = 0.0):
        self.speed = speed
        self.period = period_s / speed
        self.pace_s = pace_s  # demo pacing: at most one step per pace_s (0: as fast as it can)

    def gather_end(self, t0: float, k: int, deadline_s: float) -> float:
        """When gathering step ``k``'s samples gives up (a wall-clock time)."""
        return time.time() + deadline_s

    def not_before(self, last_start: float) -> float | None:
        """The earliest wall-clock time the next step may start (None: at once)."""
        return last_start + self.pace_s if self.pace_s > 0 else None

    def args(self) -> list[str]:
        """The command-line options that give a child process this mode."""
        return []


class RealTime(Lockstep):
    realtime = True
    label = "real time"
    start_delay_s = 0.5
    closes_when_complete = False
    repeats_ticks = False

    def gather_end(self, t0: float, k: int, deadline_s: float) -> float:
        return t0 + k * self.period - 0.05 * self.period

    def not_before(self, last_start: float) -> float | None:
        return None

    def args(self) -> list[str]:
        return ["--realtime", "--speed", str(self.speed)]


def time_mode(realtime: bool, period_s: float, speed: float = 1.0,
              pace_s: float = 0.0) -> Lockstep:
    """The mode a command line asks for."""
    return RealTime(period_s, speed) if realtime else Lockstep(period_s, speed, pace_s)
