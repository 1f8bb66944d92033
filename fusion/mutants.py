"""Planted bugs in the built-in fusion: a testing aid for the checker (``swarm mutants``),
reachable only through a spec's ``mutant`` (``swarm run --mutant NAME``), never by default.

Each mutant is the built-in ``FusionService`` with one small thing wrong, the way a real bug
would be: one method overridden. ``swarm mutants`` runs each under the faults it needs and
reports whether ``swarm check`` caught it, and by which invariant.
"""

from __future__ import annotations

import math

import msgspec

from fusion.engine import Command
from fusion.intake import Intake
from fusion.service import FusionService
from swarm.kernel.messages import encode


class TurnLimit(FusionService):
    """Commands headings past the turn limit (twice the limit, off the planner's)."""

    def planned(self, k: int, samples: list) -> dict:
        lim = self.engine.limits
        out = {}
        for s in samples:
            h = s.heading + 2.0 * lim.max_turn_rad
            out[s.uav_id] = Command((s.position[0] + lim.step_m * math.cos(h),
                                     s.position[1] + lim.step_m * math.sin(h)), h)
        return out


class Speed(FusionService):
    """Commands a waypoint two steps ahead (past the speed)."""

    def planned(self, k: int, samples: list) -> dict:
        out = super().planned(k, samples)
        pos = {s.uav_id: s.position for s in samples}
        return {j: Command((pos[j][0] + 2.0 * (c.waypoint[0] - pos[j][0]),
                            pos[j][1] + 2.0 * (c.waypoint[1] - pos[j][1])), c.heading)
                for j, c in out.items()}


class Separation(FusionService):
    """Plans without the distance limits (r_min, r_max) and says nothing of it."""

    def planned(self, k: int, samples: list) -> dict:
        from dataclasses import replace

        engine = self.engine
        kept = engine.limits
        engine.limits = replace(kept, r_min_m=0.0, r_max_m=math.inf)
        try:
            return super().planned(k, samples)
        finally:
            engine.limits = kept

    def report_infeasible(self, k: int, commands: dict) -> None:
        pass


class HoldLast(FusionService):
    """A member silent at the deadline is fused with its last sample again (a stale
    measurement held, as if fresh)."""

    def gather(self, stop) -> dict:
        pending = super().gather(stop)
        last = getattr(self, "_held", {})
        for j in self.intake.members - set(pending):
            if j in last:
                pending[j] = last[j]
        self._held = {**last, **pending}
        return pending


class DataMembership(Intake):
    """An intake that makes a member of whoever sends samples, token or not."""

    def take_sample(self, key: str, payload: bytes, pending: dict) -> None:
        parts = key.split("/")
        if len(parts) == 5 and parts[3].isdigit():
            self.members.add(int(parts[3]))
        super().take_sample(key, payload, pending)


class NonMember(FusionService):
    """Takes a UAV that sends samples for a member, token or not (membership by data)."""

    intake_class = DataMembership


class TwoEstimates(FusionService):
    """Publishes step 3's estimate twice, the second a metre off."""

    def publish_estimate(self, fused, final: bool = False) -> None:
        super().publish_estimate(fused, final)
        if self.step == 3:
            other = msgspec.structs.replace(
                self.last_estimate, seq=self.me.next(),
                estimate=(self.last_estimate.estimate[0] + 1.0,
                          self.last_estimate.estimate[1]))
            self.publish(self.pub_estimate, self.keys.estimate, encode(other))


class Unfenced(FusionService):
    """A leader that never checks its lease before it publishes: deposed while it was
    paused, it goes on giving orders beside its successor."""

    def publish_all(self, messages: list) -> None:
        fence, self.fence = self.fence, None
        try:
            super().publish_all(messages)
        finally:
            self.fence = fence


MUTANTS = {"turn-limit": TurnLimit, "speed": Speed, "separation": Separation,
           "hold-last": HoldLast, "non-member": NonMember, "two-estimates": TwoEstimates,
           "unfenced-leader": Unfenced}
