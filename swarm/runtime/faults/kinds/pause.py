"""``pause``: SIGSTOP for the window, SIGCONT at its end (the process never knows)."""

import signal

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import TARGET_CLASSES, FaultKind, child_name, host_name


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
    targets = (*TARGET_CLASSES, "host", "etcd")  # a host: every swarm process on it
    cluster = True
    hosts_rank = 3  # chaos --hosts pauses a host (the default draw)

    def apply(self, host, fault, target, state):
        for name in self.children(host, target):
            host.signal_child(name, signal.SIGSTOP)
        return []

    def heal(self, host, fault, target):
        for name in self.children(host, target):
            host.signal_child(name, signal.SIGCONT)
        return []

    @staticmethod
    def children(host, target: str) -> list[str]:
        if target.startswith("host/"):
            return host.children_on(host_name(target))
        return [child_name(target)]
