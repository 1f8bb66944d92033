"""An etcd member of a run (Debian's ``etcd-server``), for fusion replicas' leadership: in a
private data directory, on free local ports, removed at the end; or (a cluster run) on a
host of the cluster, at its address, started there by ``swarm etcd`` under the keeper.

The member is started through ``become_etcd`` (``python -m swarm.runtime.etcd ...`` here,
``swarm etcd ...`` on a host), which asks the kernel to SIGTERM it when its parent dies and
then becomes etcd (the request survives ``execve``), so no etcd outlives its run.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from swarm.kernel.errors import SwarmError, UsageError
from swarm.kernel.interpreter import python_module

ETCD = "etcd"


def check_installed() -> str:
    exe = shutil.which(ETCD)
    if exe is None:
        raise UsageError("--fusion-replicas needs etcd, which is missing (Debian package "
                         "etcd-server)")
    return exe


class Member:
    """``tls``: (CA, certificate, key) as the member reads them: TLS on its client and peer
    links, and a client certificate of the run's CA asked of everyone (``--secure``);
    ``client_tls``: the same of the process here that checks its health."""

    def __init__(self, data_dir, name: str = "e1", host: str = "127.0.0.1",
                 ports: tuple[int, int] | None = None, tls=None, client_tls=None):
        from swarm.kernel.bus import free_port

        self.data_dir = Path(data_dir)  # (on a cluster host: a path there)
        self.name = name
        self.tls, self.client_tls = tls, client_tls
        self.scheme = "https" if tls else "http"
        self.client_port, self.peer_port = ports or (free_port(), free_port())
        self.url = f"{self.scheme}://{host}:{self.client_port}"
        self.peer_url = f"{self.scheme}://{host}:{self.peer_port}"
        self.proc = None
        self.initial_cluster = f"{name}={self.peer_url}"
        self.token = self.data_dir.parent.name[:60]  # the same for every member of a cluster
        self.also_on: list[str] = []  # more addresses it serves clients at (network faults)

    def argv(self, exe: str) -> list[str]:
        return [exe, *self.args()]

    def args(self) -> list[str]:
        listen = ",".join([self.url, *(f"{self.scheme}://{a}:{self.client_port}"
                                       for a in self.also_on)])
        tls = []
        if self.tls:
            ca, cert, key = self.tls
            tls = ["--cert-file", cert, "--key-file", key, "--trusted-ca-file", ca,
                   "--client-cert-auth", "--peer-cert-file", cert, "--peer-key-file", key,
                   "--peer-trusted-ca-file", ca, "--peer-client-cert-auth"]
        return ["--name", self.name, "--data-dir", str(self.data_dir),
                "--listen-client-urls", listen, "--advertise-client-urls", self.url,
                "--listen-peer-urls", self.peer_url, "--initial-advertise-peer-urls",
                self.peer_url, "--initial-cluster", self.initial_cluster,
                "--initial-cluster-token", self.token, *tls,
                "--log-level", "warn"]

    def spawn(self, log_path: Path) -> subprocess.Popen:
        """Start it (again: with its data directory, it rejoins as the member it was)."""
        exe = check_installed()
        self.data_dir.mkdir(parents=True, exist_ok=True)
        log = open(log_path, "ab")
        self.proc = subprocess.Popen([*python_module("swarm.runtime.etcd"),
                                      *self.argv(exe)], stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=log, start_new_session=True)
        log.close()
        return self.proc

    def start(self, log_path: Path, timeout: float = 20.0) -> "Member":
        self.spawn(log_path)
        return self.wait(log_path, timeout)

    def wait(self, log_path: Path, timeout: float = 20.0) -> "Member":
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise SwarmError(f"etcd exited with {self.proc.returncode} before it served; "
                                 f"see {log_path}")
            try:
                with urllib.request.urlopen(f"{self.url}/health", timeout=1,
                                            context=self.ssl_context()) as r:
                    if b'"true"' in r.read():
                        return self
            except OSError:
                pass
            time.sleep(0.1)
        raise SwarmError(f"etcd does not answer at {self.url} after {timeout:g} s")

    def ssl_context(self):
        """What this process shows a TLS member (None: plain HTTP)."""
        if not self.client_tls:
            return None
        import ssl

        ca, cert, key = self.client_tls
        ctx = ssl.create_default_context(cafile=ca)
        ctx.load_cert_chain(cert, key)
        return ctx

    def stop(self, remove: bool = True) -> None:
        if self.proc is not None and self.proc.poll() is None:
            for sig in (15, 9):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(5)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if remove:
            shutil.rmtree(self.data_dir, ignore_errors=True)


class Cluster:
    """``n`` members on this machine (1 or 3: a quorum survives one member down), each in
    ``<root>/e<J>`` (or the ``members`` given: a cluster's, on its hosts); ``url``: every
    member's client URL, comma-separated."""

    def __init__(self, root: Path | None, n: int = 1, members: list[Member] | None = None,
                 token: str | None = None):
        self.root = None if root is None else Path(root)
        self.members = members or [Member(self.root / f"e{j}", f"e{j}")
                                   for j in range(1, n + 1)]
        initial = ",".join(f"{m.name}={m.peer_url}" for m in self.members)
        for m in self.members:
            m.initial_cluster = initial
            m.token = token or self.members[0].token

    @property
    def url(self) -> str:
        return ",".join(m.url for m in self.members)

    def url_at(self, address: str) -> str:
        """Every member's client URL at ``address`` (one of its ``also_on``)."""
        return ",".join(f"{m.scheme}://{address}:{m.client_port}" for m in self.members)

    @property
    def client_ports(self) -> list[int]:
        return [m.client_port for m in self.members]

    def stop(self) -> None:
        if self.root is None:
            return  # a cluster's: its keepers stop them, the hosts' cleanup removes the data
        for m in self.members:
            m.stop()
        shutil.rmtree(self.root, ignore_errors=True)


def become_etcd(argv: list[str]) -> int:
    """This process becomes ``argv`` (etcd), dying with its parent."""
    from swarm.runtime.launcher import die_with_parent

    die_with_parent()
    os.execv(argv[0], argv)
    return 1  # not reached


if __name__ == "__main__":
    sys.exit(become_etcd(sys.argv[1:]))
