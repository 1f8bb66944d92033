"""The ``FaultHost`` of a run over a cluster (``swarm.runtime.faults.host``): the local
run's, plus faults on machines. A crash kills every swarm process of a host with one command
run there; a partition adds iptables rules on the hosts involved; each heal is verified on
the hosts themselves.
"""

from __future__ import annotations

import time

from swarm.kernel.errors import SwarmError
from swarm.runtime import host_commands
from swarm.runtime.fault_setup import RunFaultHost
from swarm.runtime.remote import HostError

CORE = ("recorder", "fusion")


class ClusterFaultHost(RunFaultHost):
    def __init__(self, mission):
        super().__init__(mission)
        self.cuts: dict[str, list[tuple[str, list[str]]]] = {}  # host -> (on host, rule)
        self.lossy: dict[str, list[list[str]]] = {}  # host -> its loss rules
        self.shaped: dict[str, tuple[list[str], str]] = {}  # host -> (devices, qdisc)

    @property
    def cluster(self):
        return self.mission.cluster

    def uav_ids(self, target: str) -> list[int]:
        if target.startswith("host/"):
            return self.cluster.host(target[5:]).uavs
        return super().uav_ids(target)

    @staticmethod
    def follows_replica(kind: str) -> bool:
        """A kind that acts on hosts here (``on_hosts``): on the replica's host (and the heal
        on that same one)."""
        from swarm.runtime.faults import kinds as registry

        return registry.get(kind).on_hosts

    def replica_target(self, child: str) -> str:
        return f"host/{self.mission.placement(child).name}"

    def etcd_ports(self) -> list[int]:
        """Over hosts a partition's peers are hosts (the schedule's check refuses
        ``peers = ["etcd"]``): no process's link is cut from the etcd's ports here."""
        raise SwarmError("over --hosts the peers are hosts: cut the leader's host from the "
                         "etcd hosts with peers = [\"host/NAME\", ...]")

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
            if role in h.roles and not (role == "fusion" and self.mission.replicas > 1):
                self.supervisor.hold(role)  # (replicas: the others lead; it comes back)
        self.mission.remotes[host].shell(host_commands.kill_all(self.mission.dirs[host]))
        end = time.monotonic() + 15.0
        on_host = [c for c in self.mission.launcher.children if c.host == host]
        while any(c.alive for c in on_host) and time.monotonic() < end:
            time.sleep(0.02)  # every session on it ends with its keeper
        alive = [c.name for c in on_host if c.alive]
        if alive:
            raise HostError(f"host {host}: {', '.join(alive)} still running 15 s after the "
                            "crash")
        return [(f"uav/{j}", False) for j in h.uavs]

    def reboot_host(self, host: str) -> list[tuple[str, bool]]:
        """Its router first, then its recorder (a new piece), fusion (resuming) and UAVs."""
        m, h = self.mission, self.cluster.host(host)
        if h.router:
            m.start_router_on(h)
        if "recorder" in h.roles:
            self.supervisor.release("recorder")
            m.restart_recorder(m.launcher.find_last("recorder"))
        for j, e in enumerate(self.cluster.etcd_hosts, 1):
            if e is h:  # with its data directory: it rejoins as the member it was
                m.replica_set.restart_etcd_member(j)
        waits = [(f"uav/{j}", True) for j in h.uavs]
        if "fusion" in h.roles and m.replicas > 1:
            for r, f in enumerate(self.cluster.fusion_hosts, 1):
                if f is h:  # a standby again: it rebuilds its state and follows the leader
                    m.replica_set.spawn_replica(r, resume=True)
        elif "fusion" in h.roles:
            self.supervisor.release("fusion")
            m.restart_fusion()
            # up (its queryables with it) before the heal's backfill asks it for what its
            # earlier life published (its journal on this host's disk)
            waits.append(("fusion/", True))
        for j in h.uavs:
            self.respawn_uav(j)
        return waits

    # -- partitions -------------------------------------------------------------------------
    def cut_host(self, host: str, peers: list[str], mode: str) -> list[tuple[str, bool]]:
        others = peers or [h.name for h in self.cluster.hosts if h.name != host]
        address = {h.name: h.address for h in self.cluster.hosts}
        before = self.unreachable()
        added: list[tuple[str, list[str]]] = []
        self.cuts[host] = added
        for a, b in [(host, p) for p in others] + [(p, host) for p in others]:
            specs = tagged(host_commands.rule_specs(address[b], mode), f"partition-{host}")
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
            self.delete(a, specs, f"partition-{host}")
        return [(f"uav/{j}", True) for j in sorted(before - self.unreachable())]

    def lossy_host(self, host: str, percent: float, peers=()) -> None:
        """A random share of ``host``'s packets to and from ``peers`` (default: every other
        host) dropped, by iptables on the host itself."""
        specs = tagged([s for h in self.cluster.hosts if h.name != host
                        and (not peers or h.name in peers)
                        for s in host_commands.loss_specs(h.address, percent)], f"loss-{host}")
        self.mission.remotes[host].shell(host_commands.add_rules(self.mission.run_id, specs))
        self.lossy[host] = specs

    def heal_loss(self, host: str) -> None:
        self.delete(host, self.lossy.pop(host, []), f"loss-{host}")

    # -- shaping: the host's egress to the other hosts ---------------------------------------
    def shape_host(self, host: str, qdisc: list[str]) -> None:
        """``qdisc`` (tbf for bandwidth, netem for delay) on every interface the host
        reaches the other hosts through."""
        r = self.mission.remotes[host]
        peers = [h.address for h in self.cluster.hosts if h.name != host]
        devices = r.shell(host_commands.egress_devices(peers)).stdout.decode().split()
        if not devices:
            raise HostError(f"host {host}: no interface reaches the other hosts")
        r.shell(host_commands.shape(devices, qdisc))
        self.shaped[host] = (devices, qdisc[0])

    def unshape_host(self, host: str) -> None:
        devices, qdisc = self.shaped.pop(host, ([], ""))
        if not devices:
            return
        left = self.mission.remotes[host].shell(host_commands.unshape(devices)).stdout.decode()
        if f"qdisc {qdisc}" in left:
            raise HostError(f"host {host}: the {qdisc} qdisc is still there after the heal")

    def write_clock(self, uav_id: int, offset_s: float) -> None:
        h = self.cluster.host_of(f"uav/{uav_id}")
        self.mission.remotes[h.name].put(f"{offset_s!r}\n".encode(),
                                         f"{self.mission.dirs[h.name]}/clock/uav-{uav_id}.offset")

    def delete(self, host: str, specs: list[list[str]], tag: str) -> None:
        """Remove ``specs`` from ``host``'s chain and verify that none of ``tag``'s is left."""
        left = self.mission.remotes[host].shell(
            host_commands.delete_rules(self.mission.run_id, specs)).stdout.decode()
        if tag in left:
            raise HostError(f"host {host}: rules of {tag} are still there after the heal")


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


def tagged(specs: list[list[str]], tag: str) -> list[list[str]]:
    """Each rule marked with the fault it belongs to (what a heal verifies is gone)."""
    return [[*s[:2], "-m", "comment", "--comment", tag, *s[2:]] for s in specs]
