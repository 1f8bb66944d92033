"""The ``FaultHost`` of a run over a cluster (``swarm.runtime.faults.host``): the local
run's, plus faults on machines. A crash kills every swarm process of a host with one command
run there; a partition adds iptables rules on the hosts involved; each heal is verified on
the hosts themselves.
"""

from __future__ import annotations

import time

from swarm.runtime import host_commands
from swarm.runtime.fault_setup import RunFaultHost
from swarm.runtime.remote import HostError

CORE = ("recorder", "fusion")


class ClusterFaultHost(RunFaultHost):
    def __init__(self, mission):
        super().__init__(mission)
        self.cuts: dict[str, list[tuple[str, list[str]]]] = {}  # host -> (on host, rule)
        self.crashed: set[str] = set()

    @property
    def cluster(self):
        return self.mission.cluster

    def uav_ids(self, target: str) -> list[int]:
        if target.startswith("host/"):
            return self.cluster.host(target[5:]).uavs
        return super().uav_ids(target)

    def children_on(self, host: str) -> list[str]:
        return [c.name for c in self.mission.launcher.children
                if c.host == host and c.alive and not c.name.startswith("injector-")]

    # -- crash ------------------------------------------------------------------------------
    def crash_host(self, host: str, rebooted: bool) -> list[tuple[str, bool]]:
        h = self.cluster.host(host)
        for c in self.mission.launcher.children:
            if c.host == host:
                c.expected_exit = True
        for role in CORE:
            if role in h.roles:
                self.supervisor.hold(role)
        self.mission.remotes[host].shell(host_commands.kill_all(self.mission.dirs[host]))
        end = time.monotonic() + 15.0
        on_host = [c for c in self.mission.launcher.children if c.host == host]
        while any(c.alive for c in on_host) and time.monotonic() < end:
            time.sleep(0.02)  # every session on it ends with its keeper
        alive = [c.name for c in on_host if c.alive]
        if alive:
            raise HostError(f"host {host}: {', '.join(alive)} still running 15 s after the "
                            "crash")
        self.crashed.add(host)
        return [(f"uav/{j}", False) for j in h.uavs]

    def reboot_host(self, host: str) -> list[tuple[str, bool]]:
        """Its router first, then its recorder (a new piece), fusion (resuming) and UAVs."""
        m, h = self.mission, self.cluster.host(host)
        self.crashed.discard(host)
        if h.router:
            m.start_router_on(h)
        if "recorder" in h.roles:
            self.supervisor.release("recorder")
            m.restart_recorder(m.launcher.find_last("recorder"))
        if "fusion" in h.roles:
            self.supervisor.release("fusion")
            m.restart_fusion()
        for j in h.uavs:
            self.respawn_uav(j)
        return [(f"uav/{j}", True) for j in h.uavs]

    # -- partitions -------------------------------------------------------------------------
    def cut_host(self, host: str, peers: list[str], mode: str) -> list[tuple[str, bool]]:
        others = peers or [h.name for h in self.cluster.hosts if h.name != host]
        address = {h.name: h.address for h in self.cluster.hosts}
        before = self.unreachable()
        added: list[tuple[str, list[str]]] = []
        self.cuts[host] = added
        for a, b in [(host, p) for p in others] + [(p, host) for p in others]:
            specs = host_commands.rule_specs(address[b], mode)
            self.mission.remotes[a].shell(host_commands.add_rules(self.mission.run_id, specs))
            added += [(a, s) for s in specs]
        return [(f"uav/{j}", False) for j in sorted(self.unreachable() - before)]

    def heal_host(self, host: str) -> list[tuple[str, bool]]:
        before = self.unreachable()
        added = self.cuts.pop(host, [])
        by_host: dict[str, list[list[str]]] = {}
        for a, spec in added:
            by_host.setdefault(a, []).append(spec)
        for a, specs in by_host.items():
            left = self.mission.remotes[a].shell(
                host_commands.delete_rules(self.mission.run_id, specs)).stdout.decode()
            still = [s for s in specs if " ".join(s[:2]) in left]
            if still:
                raise HostError(f"host {a}: the partition's rules are still there after the "
                                f"heal: {' '.join(still[0])}")
        return [(f"uav/{j}", True) for j in sorted(before - self.unreachable())]

    def unreachable(self) -> set[int]:
        """The UAVs no path of uncut links joins to the fusion's host now (the routers
        relay: a host cut from the fusion's but not from a third host is still reached)."""
        address = {h.address: h.name for h in self.cluster.hosts}
        cut = {frozenset((a, address[s[1]])) for added in self.cuts.values() for a, s in added}
        names = [h.name for h in self.cluster.hosts]
        seen, todo = set(), [self.cluster.host_of("fusion").name]
        while todo:
            a = todo.pop()
            if a in seen:
                continue
            seen.add(a)
            todo += [b for b in names if b not in seen and frozenset((a, b)) not in cut]
        return {j for name in names if name not in seen for j in self.cluster.host(name).uavs}
