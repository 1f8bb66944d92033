"""A mission's fusion replicas (a ``Mission`` part, ``--fusion-replicas K``): the run's etcd,
every replica started as a standby (etcd elects one), who leads now, and a replica that
died started again as a standby.
"""

from __future__ import annotations


class ReplicaSet:
    """The replicas half of ``swarm.runtime.mission.Mission`` (its launcher, lab, args)."""

    def start_replicas(self) -> None:
        """The run's etcd, then every replica as a standby: etcd elects one."""
        self.etcd = self.start_etcd()
        for r in range(1, self.replicas + 1):
            self.spawn_replica(r)

    etcd_wait_s = 20.0  # how long a member may take to answer its health check

    def start_etcd(self):
        """Every member of ``etcd_cluster`` started at once (the first to ask waits for a
        quorum), then each waited for."""
        etcd = self.etcd_cluster()
        for j, m in enumerate(etcd.members, 1):
            self.spawn_etcd_member(j, m)
        for m in etcd.members:
            m.wait(self.log_path, self.etcd_wait_s)
        return etcd

    def etcd_cluster(self):
        """Members of our own, in a private data directory."""
        from swarm.runtime.etcd import Cluster

        etcd = Cluster(self.out / f".{self.run_id}.etcd",
                       getattr(self.args, "etcd_members", 1) or 1)
        for m in etcd.members:  # replicas in network namespaces reach it on their links
            m.also_on = [self.lab.router_address(f"fusion-{r}")
                         for r in range(1, self.replicas + 1)] if self.lab else []
        return etcd

    def restart_etcd_member(self, j: int) -> None:
        """Member ``j`` again, with its data directory: it rejoins as the member it was."""
        old = self.launcher.find_last(f"etcd-{j}")
        if old is not None:
            old.expected_exit = True
        self.spawn_etcd_member(j, self.etcd.members[j - 1])

    def spawn_etcd_member(self, j: int, m) -> None:
        """Member ``j`` started, a child ``etcd-J`` of the run (faults may target etcd/J)."""
        from swarm.runtime.launcher import Child

        m.spawn(self.log_path)
        self.launcher.children.append(Child(f"etcd-{j}", [], m.proc))

    def spawn_replica(self, r: int, resume: bool = False):
        from swarm.kernel.specs import Replica

        replica = Replica(etcd=self.etcd_url(r), replica=r, lease_ttl_s=self.args.lease_ttl,
                          etcd_tls=self.etcd_client_tls(r))
        return self.spawn(f"fusion-{r}", *self.specs.fusion(
            f"fusion-{r}", expect=self.sc.uavs.count, resume=resume, replica=replica))

    def etcd_client_tls(self, r: int):
        """Replica ``r``'s TLS files for etcd (None: plain HTTP)."""
        return None

    def etcd_tls_here(self):
        """(CA, certificate, key) this controller shows etcd (None: plain HTTP)."""
        return None

    def etcd_url(self, r: int) -> str:
        """Where replica ``r`` reaches etcd (in its namespace: over its own link)."""
        if self.lab is None:
            return self.etcd.url
        return self.etcd.url_at(self.lab.router_address(f"fusion-{r}"))

    def replica_child(self, role: str) -> str:
        """The child name of the replica that leads now (``role`` "leader"), or of a live
        one that does not ("standby"), as etcd says."""
        from fusion.leadership import Leadership

        who = Leadership(self.etcd.url, self.run_id, "launcher",
                         tls=self.etcd_tls_here()).leader()
        leader = who[0] if who else ""
        if role == "leader":
            return leader
        alive = [c.name for c in self.launcher.children
                 if c.name.startswith("fusion-") and c.alive and c.name != leader]
        return alive[0] if alive else ""

    def tend_replicas(self) -> None:
        """A replica that died (killed, or fenced off by its lease) comes back as a
        standby; it rebuilds its state from the UAVs' histories and follows the leader."""
        for r in range(1, self.replicas + 1):
            c = self.launcher.find_last(f"fusion-{r}")
            if c is None or c.alive or c.expected_exit or self.watch.final:
                continue
            c.expected_exit = True
            self.event("restart", f"fusion-{r} exited with {c.proc.returncode}; back as a "
                                  "standby", child=c.name, code=c.proc.returncode)
            self.spawn_replica(r, resume=True)
