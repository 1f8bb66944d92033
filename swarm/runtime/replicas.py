"""A mission's fusion replicas (``--fusion-replicas K``): the run's etcd, every replica
started as a standby (etcd elects one), who leads now, and a replica that died started again
as a standby. A component of ``swarm.runtime.mission.Mission``; where the etcd members run
and how they are reached is its ``EtcdLayout`` (this machine's: ``LocalEtcd``; a cluster's:
``swarm.runtime.hosts_mission.HostsEtcd``).
"""

from __future__ import annotations

from typing import Callable, Protocol


class EtcdLayout(Protocol):
    """Where a run's etcd members are and how its processes reach them."""

    wait_s: float  # how long a member may take to answer its health check

    def cluster(self): ...  # the members (swarm.runtime.etcd.Cluster), not yet started
    def spawn_member(self, j: int, member) -> None: ...  # member j started, a child etcd-J
    def url(self, etcd, r: int) -> str: ...  # where replica r reaches etcd
    def client_tls(self, r: int): ...  # replica r's (CA, certificate, key), or None
    def tls_here(self): ...  # the controller's, or None


class LocalEtcd:
    """Members of our own, in the run's private data directory (``data_dir``), children of
    the ``launcher``; replicas in network namespaces (``lab``) reach them on their links."""

    wait_s = 20.0

    def __init__(self, data_dir, members: int, replicas: int, launcher, log_path, lab=None):
        self.data_dir, self.members, self.replicas = data_dir, members, replicas
        self.launcher, self.log_path, self.lab = launcher, log_path, lab

    def cluster(self):
        from swarm.runtime.etcd import Cluster

        etcd = Cluster(self.data_dir, self.members)
        for m in etcd.members:
            m.also_on = [self.lab.router_address(f"fusion-{r}")
                         for r in range(1, self.replicas + 1)] if self.lab else []
        return etcd

    def spawn_member(self, j: int, member) -> None:
        from swarm.runtime.launcher import Child

        member.spawn(self.log_path)
        self.launcher.children.append(Child(f"etcd-{j}", [], member.proc))

    def url(self, etcd, r: int) -> str:
        if self.lab is None:
            return etcd.url
        return etcd.url_at(self.lab.router_address(f"fusion-{r}"))

    def client_tls(self, r: int):
        return None

    def tls_here(self):
        return None


class ReplicaSet:
    """``count`` fusion replicas over the etcd of ``layout``.

    ``spawn(name, *args)`` starts a child of the run; ``fusion_args(name, resume, replica)``
    is the command line of a replica (``RunSpecs.fusion``); ``event(kind, text, **detail)``
    says something on the bus; ``is_final()`` is whether the mission is over."""

    def __init__(self, count: int, layout: EtcdLayout, *, lease_ttl: float, launcher,
                 spawn: Callable, fusion_args: Callable, event: Callable,
                 is_final: Callable[[], bool], run_id: str, log_path):
        self.count, self.layout, self.lease_ttl = count, layout, lease_ttl
        self.launcher, self.spawn, self.fusion_args = launcher, spawn, fusion_args
        self.event, self.is_final, self.run_id, self.log_path = event, is_final, run_id, log_path
        self.etcd = None  # the run's etcd (swarm.runtime.etcd.Cluster), once started

    def start(self) -> None:
        """The run's etcd, then every replica as a standby: etcd elects one."""
        self.etcd = self.start_etcd()
        for r in range(1, self.count + 1):
            self.spawn_replica(r)

    def start_etcd(self):
        """Every member started at once (the first to ask waits for a quorum), then each
        waited for."""
        etcd = self.layout.cluster()
        for j, m in enumerate(etcd.members, 1):
            self.layout.spawn_member(j, m)
        for m in etcd.members:
            m.wait(self.log_path, self.layout.wait_s)
        return etcd

    def restart_etcd_member(self, j: int) -> None:
        """Member ``j`` again, with its data directory: it rejoins as the member it was."""
        old = self.launcher.find_last(f"etcd-{j}")
        if old is not None:
            old.expected_exit = True
        self.layout.spawn_member(j, self.etcd.members[j - 1])

    def spawn_replica(self, r: int, resume: bool = False):
        from swarm.kernel.specs import Replica

        replica = Replica(etcd=self.layout.url(self.etcd, r), replica=r,
                          lease_ttl_s=self.lease_ttl, etcd_tls=self.layout.client_tls(r))
        return self.spawn(f"fusion-{r}", *self.fusion_args(f"fusion-{r}", resume, replica))

    def replica_child(self, role: str) -> str:
        """The child name of the replica that leads now (``role`` "leader"), or of a live
        one that does not ("standby"), as etcd says."""
        from fusion.leadership import Leadership

        who = Leadership(self.etcd.url, self.run_id, "launcher",
                         tls=self.layout.tls_here()).leader()
        leader = who[0] if who else ""
        if role == "leader":
            return leader
        alive = [c.name for c in self.launcher.children
                 if c.name.startswith("fusion-") and c.alive and c.name != leader]
        return alive[0] if alive else ""

    def tend(self) -> None:
        """A replica that died (killed, or fenced off by its lease) comes back as a
        standby; it rebuilds its state from the UAVs' histories and follows the leader."""
        for r in range(1, self.count + 1):
            c = self.launcher.find_last(f"fusion-{r}")
            if c is None or c.alive or c.expected_exit or self.is_final():
                continue
            c.expected_exit = True
            self.event("restart", f"fusion-{r} exited with {c.proc.returncode}; back as a "
                                  "standby", child=c.name, code=c.proc.returncode)
            self.spawn_replica(r, resume=True)

    def stop(self) -> None:
        if self.etcd is not None:
            self.etcd.stop()
