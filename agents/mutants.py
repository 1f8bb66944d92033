"""Planted bugs in the built-in UAV: a testing aid for the checker (``swarm mutants``),
reachable only through a spec's ``mutant`` (``swarm run --mutant NAME``), never by default.
Each is the built-in ``UavAgent`` with one method wrong, as a real bug would be."""

from __future__ import annotations

from agents.agent import UavAgent


class BiasedSensor(UavAgent):
    """Its sensor reads 5 dB high (within the noise sample by sample: only the mean shows)."""

    def measure(self, step: int) -> float:
        return super().measure(step) + 5.0


class SeqReuse(UavAgent):
    """A restarted life numbers its messages from 1 again."""

    def continue_from(self, last_seq: int, earlier: list) -> None:
        self.me.seq = 0


class AfterEnd(UavAgent):
    """Sends one more sample after the mission's end."""

    def finish(self) -> None:
        self.measure_and_publish(self.step + 1)


class StaleTerm(UavAgent):
    """Obeys the first order it gets for a step, whatever its term (no fence: an order of a
    deposed leader, or a forged old one, is flown)."""

    def admits(self, what: str, term: int) -> bool:
        return what == "waypoint" or super().admits(what, term)


class IgnoresWaypoints(UavAgent):
    """Loiters whatever it is told, and says nothing of it."""

    def advance_to(self, step: int) -> None:
        import math

        from agents.kinematics import loiter

        u = self.sc.uavs
        self.pos, self.heading = loiter(self.pos, self.heading, u.step_m,
                                        math.radians(u.max_turn_deg))
        self.command = None


MUTANTS = {"biased-sensor": BiasedSensor, "seq-reuse": SeqReuse, "after-end": AfterEnd,
           "stale-term": StaleTerm, "ignores-waypoints": IgnoresWaypoints}
