"""Several hosts on one machine: network namespaces joined to a router namespace by veth links.

Star topology: namespace ``<p>-router`` holds one end of every link (198.18.<10+i>.1/24), the
service namespace ``<p>-<name>`` the other (198.18.<10+i>.2/24). Each service namespace
resolves ``router`` through /etc/netns/<ns>/hosts. Only addresses in 198.18.0.0/15 (the
benchmarking range) are used. ``close()`` removes every namespace, link, rule and hosts file,
and is safe to call after a failure half-way.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path


def sh(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(list(args), capture_output=True, text=True, check=check, timeout=30)


class Hosts:
    def __init__(self, prefix: str, names: list[str]):
        self.prefix = prefix
        self.names = names
        self.router_ns = f"{prefix}-router"
        self.links: dict[str, tuple[str, str, str, str]] = {}  # name -> (r_if, s_if, r_ip, s_ip)
        self._made: list[str] = []

    def ns(self, name: str) -> str:
        return self.router_ns if name == "router" else f"{self.prefix}-{name}"

    def create(self) -> "Hosts":
        sh("ip", "netns", "add", self.router_ns)
        self._made.append(self.router_ns)
        sh("ip", "netns", "exec", self.router_ns, "ip", "link", "set", "lo", "up")
        for i, name in enumerate(self.names):
            ns = self.ns(name)
            sh("ip", "netns", "add", ns)
            self._made.append(ns)
            sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
            r_if, s_if = f"{self.prefix[-5:]}r{i}", f"{self.prefix[-5:]}s{i}"
            r_ip, s_ip = f"198.18.{10 + i}.1", f"198.18.{10 + i}.2"
            sh("ip", "link", "add", r_if, "netns", self.router_ns, "type", "veth", "peer",
               "name", s_if, "netns", ns)
            sh("ip", "netns", "exec", self.router_ns, "ip", "addr", "add", f"{r_ip}/24", "dev", r_if)
            sh("ip", "netns", "exec", ns, "ip", "addr", "add", f"{s_ip}/24", "dev", s_if)
            sh("ip", "netns", "exec", self.router_ns, "ip", "link", "set", r_if, "up")
            sh("ip", "netns", "exec", ns, "ip", "link", "set", s_if, "up")
            etc = Path("/etc/netns") / ns
            etc.mkdir(parents=True, exist_ok=True)
            (etc / "hosts").write_text(f"127.0.0.1 localhost\n{r_ip} router\n{s_ip} {name}\n")
            self.links[name] = (r_if, s_if, r_ip, s_ip)
        return self

    def exec_argv(self, name: str, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns(name), *argv]

    # -- faults ---------------------------------------------------------------------------------
    def link_down(self, name: str) -> None:
        """Hard cut: both ends of the link down."""
        r_if, s_if, _, _ = self.links[name]
        sh("ip", "netns", "exec", self.router_ns, "ip", "link", "set", r_if, "down")
        sh("ip", "netns", "exec", self.ns(name), "ip", "link", "set", s_if, "down")

    def link_up(self, name: str) -> None:
        r_if, s_if, _, _ = self.links[name]
        sh("ip", "netns", "exec", self.router_ns, "ip", "link", "set", r_if, "up")
        sh("ip", "netns", "exec", self.ns(name), "ip", "link", "set", s_if, "up")

    def _drop_rules(self, name: str, op: str) -> None:
        _, _, r_ip, _ = self.links[name]
        ns = self.ns(name)
        sh("ip", "netns", "exec", ns, "iptables", op, "INPUT", "-s", r_ip, "-j", "DROP")
        sh("ip", "netns", "exec", ns, "iptables", op, "OUTPUT", "-d", r_ip, "-j", "DROP")

    def silent_cut(self, name: str) -> None:
        """Silent cut: packets dropped both ways, links stay up, nobody is told."""
        self._drop_rules(name, "-A")

    def heal_silent(self, name: str) -> None:
        self._drop_rules(name, "-D")

    def close(self) -> None:
        for ns in reversed(self._made):
            if ns != self.router_ns:
                # iptables rules live in the namespace and go with it
                sh("ip", "netns", "del", ns, check=False)
        sh("ip", "netns", "del", self.router_ns, check=False)
        for ns in self._made:
            shutil.rmtree(Path("/etc/netns") / ns, ignore_errors=True)
        self._made.clear()


def leftovers(prefix: str) -> list[str]:
    out = sh("ip", "netns", "list", check=False).stdout
    found = [line.split()[0] for line in out.splitlines() if line.startswith(prefix)]
    if Path("/etc/netns").exists():
        found += [p.name for p in Path("/etc/netns").iterdir() if p.name.startswith(prefix)]
    return found


def is_root() -> bool:
    return os.geteuid() == 0
