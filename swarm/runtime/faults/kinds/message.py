"""What the message kinds share: the fusion applies them to a UAV's samples as they enter
it, decided by the run's seed (``swarm.kernel.message_faults``); the nemesis only marks
their windows. The reproducible counterparts of loss, delay and reordering on the wire."""

from __future__ import annotations

from swarm.runtime.faults.kinds.base import FaultKind


class MessageKind(FaultKind):
    window = "required"
    targets = ("uav", "fusion")
    target_rule = "message faults act on UAVs' samples entering the fusion: give uav/J, " \
                  "uav/*, a list of them, or fusion (every UAV's)"
    lockstep_only = "message faults are decided by step: a lockstep run only"
    in_fusion = True  # the fusion reads the schedule and applies it
    lane = "degraded"

    def apply(self, host, fault, target, state):
        return []  # the fusion does it, at the steps the schedule names

    def needs_backfill(self, fault) -> bool:
        return False
