"""``swarm run --hosts --secure``: the run's credentials over a cluster.

The controller makes the run's CA and a certificate per process (``swarm.runtime.security``)
in ``<out>/certs/<run>/``, writes each process's Zenoh configuration with the paths its host
will read them at, and sends every host exactly what its own processes need, in one tar
stream over the ssh connection it already uses (mode 0600 in ``<run dir>/certs``, never
through the bus). The routers listen and connect with TLS and mutual authentication, apply
the run's access control, and log each refusal (``swarm router --log-denials``). etcd members
(replicas) serve TLS on client and peer links and ask for client certificates.

What a host keeps of it lives in its run directory and is removed with it; the controller's
copy is removed when the run ends. What it protects against and what it does not: see the
demo guide (a host's root can read the keys of its own processes).
"""

from __future__ import annotations

import io
import json
import shutil
import tarfile
from dataclasses import dataclass, field
from pathlib import Path

from swarm.runtime.security import BusRoles, SecurePlan, acl, pki_at, zenoh_config

CERTS = "certs"  # below a host's run directory
MAX_SESSIONS = 10100  # as an open router's (swarm.runtime.router)


@dataclass(frozen=True)
class EtcdTls:
    """Where an etcd member or client reads its TLS files (paths on its own machine)."""

    ca: str
    cert: str
    key: str


@dataclass
class ClusterCredentials:
    cluster: object  # swarm.runtime.cluster.Cluster
    run_id: str
    dirs: dict  # host name -> the run's directory there
    local_dir: Path  # <out>/certs/<run>: made here, removed at the end
    replicas: int = 1
    injector: bool = False
    plan: SecurePlan | None = None
    configs: dict = field(default_factory=dict)  # child name -> its config's path (where read)

    # -- who is who -----------------------------------------------------------------------
    @property
    def fusions(self) -> tuple[str, ...]:
        return ("fusion",) if self.replicas < 2 else tuple(
            f"fusion-{r}" for r in range(1, self.replicas + 1))

    def names_on(self, host) -> list[str]:
        """The identities of the processes ``host`` runs."""
        c = self.cluster
        out = [f"router@{host.name}"] if host.router else []
        if "recorder" in host.roles:
            out.append("recorder")
        out += [f"uav-{j}" for j in host.uavs]
        if "fusion" in host.roles:
            out.append(self.fusions[c.fusion_hosts.index(host)] if self.replicas > 1
                       else "fusion")
        if "etcd" in host.roles and self.replicas > 1:
            out.append(f"etcd-{c.etcd_hosts.index(host) + 1}")
        return out

    def roles(self) -> BusRoles:
        c = self.cluster
        etcd = tuple(f"etcd-{j}" for j in range(1, len(c.etcd_hosts) + 1)) \
            if self.replicas > 1 else ()
        return BusRoles(self.run_id, tuple(c.uav_ids), self.fusions,
                        tuple(f"router@{h.name}" for h in c.routers), self.injector, etcd)

    def certs_on(self, host) -> str:
        return f"{self.dirs[host.name].rstrip('/')}/{CERTS}"

    # -- making and sending ---------------------------------------------------------------
    def make(self) -> "ClusterCredentials":
        """The certificates here, and every process's configuration (local ones here)."""
        c = self.cluster
        addresses = {f"router@{h.name}": [h.address] for h in c.routers}
        for j, h in enumerate(c.etcd_hosts, 1):
            addresses[f"etcd-{j}"] = [h.address]
        self.plan = SecurePlan(self.roles(), self.local_dir, addresses).make()
        access = acl(self.plan.roles)
        here = self.plan.pki
        fusion_host = c.host_of("fusion")
        for name in ("launcher", "viewer", "injector"):  # the controller's own processes
            if name == "injector" and not self.injector:
                continue
            conf = zenoh_config(here, name, router=False, connect=c.connect_for(fusion_host))
            self.configs[name] = str(self.plan.write_config(name, conf))
        self.host_files = {}
        for h in c.hosts:
            names = self.names_on(h)
            there = pki_at(self.certs_on(h), names)
            files = {p.name: p.read_bytes() for p in self.plan.files_of(
                [n for n in names])}
            for name in names:
                if name.startswith("etcd-"):
                    continue  # (TLS flags, no Zenoh)
                router = name.startswith("router@")
                conf = zenoh_config(there, name, router=router,
                                    connect=() if router else c.connect_for(h),
                                    access=access if router else None)
                if router:
                    conf["transport"]["unicast"] = {"max_sessions": MAX_SESSIONS}
                files[f"{name}.json5"] = json.dumps(conf, indent=2).encode()
                self.configs[name] = f"{self.certs_on(h)}/{name}.json5"
            self.host_files[h.name] = files
        return self

    def ship(self, remote) -> None:
        """Every file ``remote``'s processes need, into its run directory's ``certs``
        (0700, files 0600), in one ssh call."""
        import shlex

        d = shlex.quote(f"{self.dirs[remote.name].rstrip('/')}/{CERTS}")
        remote.shell(f"umask 077 && mkdir -p {d} && chmod 700 {d} && tar -x -C {d} -f - "
                     "--no-same-owner", input=_tar(self.host_files[remote.name]), timeout=60)

    # -- what the other parts need ---------------------------------------------------------
    def etcd_member_tls(self, j: int) -> EtcdTls:
        h = self.cluster.etcd_hosts[j - 1]
        d = self.certs_on(h)
        return EtcdTls(f"{d}/ca.pem", f"{d}/etcd-{j}.pem", f"{d}/etcd-{j}.key")

    def etcd_client_tls(self, name: str, host=None) -> EtcdTls:
        """``name``'s client files for etcd: on ``host`` (a replica), or here."""
        if host is None:
            p = self.plan.pki
            return EtcdTls(p["ca"]["cert"], p[name]["cert"], p[name]["key"])
        d = self.certs_on(host)
        return EtcdTls(f"{d}/ca.pem", f"{d}/{name}.pem", f"{d}/{name}.key")

    def remove_local(self) -> None:
        """The controller's copy (its private keys among them), once the run is over."""
        shutil.rmtree(self.local_dir, ignore_errors=True)


def _tar(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for name, data in sorted(files.items()):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            info.mode = 0o600
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()
