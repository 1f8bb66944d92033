"""What the link kinds share: they act on a process's own link (the router: every link),
in the run's network namespaces (``swarm.runtime.faults.netns``)."""

from __future__ import annotations

from swarm.runtime.faults import netns
from swarm.runtime.faults.kinds.base import FaultKind, child_name


class LinkKind(FaultKind):
    window = "required"
    scope = "link"  # over --hosts: the hosts' links (a host target), no namespaces there
    targets = ("uav", "fusion", "recorder", "router")
    reproducible = False  # which packets are hit depends on packet timing

    def probe(self):
        return netns.namespaces_probe()

    def links(self, host, target: str) -> list[str]:
        """The namespaces a fault on ``target`` acts on (the router: all of them)."""
        return list(host.lab.links) if target == "router" else [child_name(target)]

    def heal(self, host, fault, target):
        for name in self.links(host, target):
            host.lab.heal(name)
        return []
