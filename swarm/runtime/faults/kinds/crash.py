"""``crash``: a machine of the cluster goes down: every swarm process on it SIGKILLed at once
(its router with them), by a command run on the host itself. With a window the host
"reboots" when it ends: its router, then its services start again and rejoin (its UAVs where
the fusion last saw them, a recorder on a new piece, a fusion resuming)."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import FaultKind, host_name


@register
class Crash(FaultKind):
    name = "crash"
    rank = 20
    doc = "SIGKILL every swarm process of a host at once; a window reboots it when it ends"
    targets = ("host", "fusion")
    target_rule = ("a crash is for a host of the cluster (host/NAME, or the host of "
                   "fusion/leader or fusion/standby)")
    window = "optional"
    scope = "machine"
    cluster = True
    cluster_only = True
    downs_host = True
    hosts_rank = 1  # chaos --hosts crashes a host (the default draw)
    hits_leader = True  # with replicas: the leader's host (a failover)
    restarts = True
    lane = "dead"
    color = "#212121"

    def apply(self, host, fault, target, state):
        return host.crash_host(host_name(target), rebooted=fault.windowed)

    def heal(self, host, fault, target):
        return host.reboot_host(host_name(target))

    def needs_backfill(self, fault) -> bool:
        return True  # what flew by while the host's router and services were down
