"""``pause``: SIGSTOP for the window, SIGCONT at its end (the process never knows)."""

import signal

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import FaultKind, child_name


@register
class Pause(FaultKind):
    name = "pause"
    rank = 3
    doc = "SIGSTOP the targets for the window, SIGCONT when it ends"
    window = "required"
    silences = True  # the lockstep fusion does not wait for a paused UAV's samples
    hits_core = True
    lane = "paused"
    color = "#ffb300"

    def apply(self, host, fault, target, state):
        host.signal_child(child_name(target), signal.SIGSTOP)
        return []

    def heal(self, host, fault, target):
        host.signal_child(child_name(target), signal.SIGCONT)
        return []
