"""``kill``: SIGKILL, no goodbye; with a window, the process is back when it ends."""

import signal

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.process import SignalKind


@register
class Kill(SignalKind):
    name = "kill"
    rank = 1
    doc = "SIGKILL the targets; a window restarts them when it ends"
    sig = signal.SIGKILL
    hosts_rank = 4  # chaos --hosts kills UAVs

    def draw_over_hosts(self, rng, hosts, uavs):
        return {"target": f"uav/{rng.randint(1, uavs)}"}

    def needs_backfill(self, fault) -> bool:
        return "router" in fault.targets  # a killed recorder's successor backfills by itself
