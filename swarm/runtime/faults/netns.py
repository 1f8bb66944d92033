"""Every process of a run in its own network namespace, joined to this one by a veth link.

Star topology with this (the launcher's) namespace as the hub: process i's namespace
``<prefix>-<name>`` holds 198.18.X.(4i+2)/30 and this namespace 198.18.X.(4i+1)/30 on the
other end; the router runs here and listens on every link's local address, so a process
reaches it at its link's far end and nowhere else. Only addresses in 198.18.0.0/15 (the
benchmarking range) are used, a /24 that no interface here uses yet. Each namespace also
resolves ``router`` through /etc/netns/<ns>/hosts (for the docker-compose commands).

Faults act on one process's link: a hard cut takes both ends down, a silent one drops every
packet with iptables (the link stays up, nobody is told), ``loss`` drops a random share with
iptables' statistic match, ``bandwidth`` shapes both directions with the tbf qdisc, ``delay`` holds every chunk in a
relay on the link (``swarm.runtime.faults.relay``: this kernel has no netem); ``probe`` says
whether this machine can run a kind's mechanism. ``close`` removes
every namespace (their links, rules and qdiscs go with them) and hosts file, and is safe to
call twice or after a failure half-way.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import subprocess
from pathlib import Path

from swarm.kernel.errors import SwarmError

NET = ipaddress.ip_network("198.18.0.0/15")
MAX_LINKS = 63  # /30s in one /24


class NetError(SwarmError):
    """An ip/iptables/tc command failed (the message is the command and its stderr)."""


def sh(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run(list(args), capture_output=True, text=True, timeout=30)
    if check and p.returncode != 0:
        raise NetError(f"{' '.join(args)}: {p.stderr.strip() or p.returncode}")
    return p


def used_addresses() -> set[ipaddress.IPv4Address]:
    out = sh("ip", "-4", "-o", "addr", "show", check=False).stdout
    found = set()
    for line in out.splitlines():
        parts = line.split()
        if "inet" in parts:
            found.add(ipaddress.ip_interface(parts[parts.index("inet") + 1]).ip)
    return found


def free_block(seed: int) -> ipaddress.IPv4Network:
    """A /24 of 198.18.0.0/15 with no address in use on this machine, chosen from ``seed``
    (different runs pick different blocks)."""
    blocks = list(NET.subnets(new_prefix=24))
    used = used_addresses()
    for k in range(len(blocks)):
        b = blocks[(seed + k) % len(blocks)]
        if not any(a in b for a in used):
            return b
    raise NetError("no free /24 left in 198.18.0.0/15")


class Lab:
    def __init__(self, prefix: str, names: list[str], seed: int = 0, relayed: bool = False):
        if len(names) > MAX_LINKS:
            raise NetError(f"{len(names)} processes: network faults take at most {MAX_LINKS}")
        self.prefix = prefix
        self.names = list(names)
        self.seed = seed
        self.links: dict[str, tuple[str, str, str, str]] = {}  # name -> (here_if, ns_if, here_ip, ns_ip)
        self.rules: dict[str, list[list[str]]] = {}  # name -> iptables rule specs in force
        self.shaped: set[str] = set()
        self._made: list[str] = []
        self.relays = None  # with delay faults: every link through a delaying relay
        self.relay_ports: dict[str, int] = {}
        if relayed:
            from swarm.runtime.faults.relay import Relays

            self.relays = Relays(seed)

    def ns(self, name: str) -> str:
        return f"{self.prefix}-{name.replace('/', '')}"

    def create(self) -> "Lab":
        block = free_block(self.seed)
        hosts = list(block.hosts())
        try:
            for i, name in enumerate(self.names):
                ns = self.ns(name)
                sh("ip", "netns", "add", ns)
                self._made.append(ns)
                sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
                tag = self.prefix[-6:]
                here_if, ns_if = f"{tag}h{i}", f"{tag}n{i}"
                here_ip, ns_ip = str(hosts[4 * i]), str(hosts[4 * i + 1])
                sh("ip", "link", "add", here_if, "type", "veth", "peer", "name", ns_if,
                   "netns", ns)
                sh("ip", "addr", "add", f"{here_ip}/30", "dev", here_if)
                sh("ip", "netns", "exec", ns, "ip", "addr", "add", f"{ns_ip}/30", "dev", ns_if)
                sh("ip", "link", "set", here_if, "up")
                sh("ip", "netns", "exec", ns, "ip", "link", "set", ns_if, "up")
                etc = Path("/etc/netns") / ns
                etc.mkdir(parents=True, exist_ok=True)
                (etc / "hosts").write_text(f"127.0.0.1 localhost\n{here_ip} router\n"
                                           f"{ns_ip} {name.replace('/', '')}\n")
                self.links[name] = (here_if, ns_if, here_ip, ns_ip)
        except BaseException:
            self.close()
            raise
        return self

    def router_address(self, name: str) -> str:
        """Where process ``name`` reaches the router (its link's local end)."""
        return self.links[name][2]

    def endpoint(self, name: str, port: int) -> str:
        """The Zenoh endpoint process ``name`` connects to: the router at its link's local
        end, or (with delay faults) the relay of its link in front of it."""
        here = self.router_address(name)
        if self.relays is None:
            return f"tcp/{here}:{port}"
        if name not in self.relay_ports:
            self.relay_ports[name] = self.relays.add(name, here, (here, port))
        return f"tcp/{here}:{self.relay_ports[name]}"

    def listen_addresses(self) -> list[str]:
        return [link[2] for link in self.links.values()]

    def exec_argv(self, name: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns(name), *argv]

    # -- faults -----------------------------------------------------------------------------
    def cut(self, name: str) -> None:
        """Hard cut: both ends of the link down."""
        here_if, ns_if, _, _ = self.links[name]
        sh("ip", "link", "set", here_if, "down")
        sh("ip", "netns", "exec", self.ns(name), "ip", "link", "set", ns_if, "down")

    def uncut(self, name: str) -> None:
        here_if, ns_if, _, _ = self.links[name]
        sh("ip", "link", "set", here_if, "up")
        sh("ip", "netns", "exec", self.ns(name), "ip", "link", "set", ns_if, "up")

    def _rules(self, name: str, match: list[str]) -> list[list[str]]:
        _, _, here_ip, _ = self.links[name]
        return [["INPUT", "-s", here_ip, *match, "-j", "DROP"],
                ["OUTPUT", "-d", here_ip, *match, "-j", "DROP"]]

    def drop(self, name: str, percent: float | None = None) -> None:
        """Drop every packet (a silent cut), or a random ``percent`` of them (loss)."""
        match = [] if percent is None else ["-m", "statistic", "--mode", "random",
                                            "--probability", f"{percent / 100:.6f}"]
        self._add(name, self._rules(name, match))

    def block_ports(self, name: str, ports: list[int], mode: str) -> None:
        """Cut ``name`` from the services at these TCP ports across its link (hard: refused
        with a reset; silent: dropped), and from nothing else."""
        _, _, here_ip, _ = self.links[name]
        verdict = ["REJECT", "--reject-with", "tcp-reset"] if mode == "hard" else ["DROP"]
        self._add(name, [["OUTPUT", "-d", here_ip, "-p", "tcp", "--dport", str(p), "-j",
                          *verdict] for p in ports])

    def _add(self, name: str, rules: list[list[str]]) -> None:
        """``rules`` appended in ``name``'s namespace, kept for its heal."""
        for r in rules:
            sh("ip", "netns", "exec", self.ns(name), "iptables", "-A", *r)
        self.rules.setdefault(name, []).extend(rules)

    def undrop(self, name: str) -> None:
        for r in self.rules.pop(name, []):
            sh("ip", "netns", "exec", self.ns(name), "iptables", "-D", *r, check=False)

    def shape(self, name: str, kbit: float) -> None:
        """Both directions of the link limited to ``kbit`` kbit/s (token bucket)."""
        here_if, ns_if, _, _ = self.links[name]
        spec = ["tbf", "rate", f"{kbit:g}kbit", "burst", "16kbit", "latency", "400ms"]
        sh("tc", "qdisc", "replace", "dev", here_if, "root", *spec)
        sh("ip", "netns", "exec", self.ns(name), "tc", "qdisc", "replace", "dev", ns_if,
           "root", *spec)
        self.shaped.add(name)

    def unshape(self, name: str) -> None:
        here_if, ns_if, _, _ = self.links[name]
        sh("tc", "qdisc", "del", "dev", here_if, "root", check=False)
        sh("ip", "netns", "exec", self.ns(name), "tc", "qdisc", "del", "dev", ns_if, "root",
           check=False)
        self.shaped.discard(name)

    def delay(self, name: str, ms: float, jitter_ms: float = 0.0) -> None:
        """Every chunk on ``name``'s link held ``ms`` (+- ``jitter_ms``) each way."""
        if self.relays is None:
            raise NetError(f"{name}: no relay on this link (the lab was made without delay)")
        self.relays.set_delay(name, ms, jitter_ms)

    def heal(self, name: str) -> None:
        """Everything this lab did to ``name``'s link, undone."""
        if self.relays is not None:
            self.relays.clear(name)
        self.undrop(name)
        if name in self.shaped:
            self.unshape(name)
        if name in self.links:
            self.uncut(name)

    def close(self) -> None:
        if self.relays is not None:
            self.relays.close()
            self.relay_ports.clear()
        for here_if, _, _, _ in self.links.values():
            # both ends at once, now (a namespace's deletion frees its links only later)
            sh("ip", "link", "del", here_if, check=False)
        for ns in reversed(self._made):
            sh("ip", "netns", "del", ns, check=False)  # its rules and qdiscs go with it
        for ns in self._made:
            shutil.rmtree(Path("/etc/netns") / ns, ignore_errors=True)
        self._made.clear()
        self.links.clear()
        self.rules.clear()
        self.shaped.clear()


def leftovers(prefix: str) -> list[str]:
    """Namespaces, hosts files and links of ``prefix`` still on this machine."""
    out = sh("ip", "netns", "list", check=False).stdout
    found = [line.split()[0] for line in out.splitlines() if line.startswith(prefix)]
    if Path("/etc/netns").exists():
        found += [p.name for p in Path("/etc/netns").iterdir() if p.name.startswith(prefix)]
    links = sh("ip", "-o", "link", "show", check=False).stdout
    tag = prefix[-6:]
    found += [line.split(":")[1].strip().split("@")[0] for line in links.splitlines()
              if line.split(":")[1].strip().startswith(tag + "h")]
    return found


def remove_all(prefix: str) -> None:
    """Remove every link, namespace and hosts file of ``prefix`` (the guardian's heal)."""
    tag = prefix[-6:]
    for line in sh("ip", "-o", "link", "show", check=False).stdout.splitlines():
        name = line.split(":")[1].strip().split("@")[0]
        if name.startswith(tag + "h"):
            sh("ip", "link", "del", name, check=False)
    out = sh("ip", "netns", "list", check=False).stdout
    for line in out.splitlines():
        ns = line.split()[0]
        if ns.startswith(prefix):
            sh("ip", "netns", "del", ns, check=False)
    if Path("/etc/netns").exists():
        for p in Path("/etc/netns").iterdir():
            if p.name.startswith(prefix):
                shutil.rmtree(p, ignore_errors=True)


def probe(tool: str, command: list[str], needs: str) -> str | None:
    """Why this machine cannot run ``command`` (a fault's mechanism) in a scratch network
    namespace (None: it can). Nothing outside that namespace is touched."""
    if os.geteuid() != 0:
        return "needs root (network namespaces)"
    for t in ("ip", tool):
        if shutil.which(t) is None:
            return f"needs the {t} command"
    ns = f"swprobe-{os.getpid()}"
    try:
        sh("ip", "netns", "add", ns)
        sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
        p = sh("ip", "netns", "exec", ns, *command, check=False)
        return None if p.returncode == 0 else f"needs {needs}, which this kernel does not have"
    except NetError as exc:
        return f"cannot make a network namespace ({exc})"
    finally:
        sh("ip", "netns", "del", ns, check=False)


def namespaces_probe() -> str | None:
    """Why this machine cannot give each process a namespace of its own (None: it can)."""
    return probe("ip", ["ip", "link", "show", "lo"], "network namespaces")
