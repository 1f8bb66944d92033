"""``bandwidth``: both directions of a link limited by a token bucket (the tbf qdisc)."""

from swarm.runtime.faults import netns
from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param, host_name
from swarm.runtime.faults.kinds.network import LinkKind


@register
class Bandwidth(LinkKind):
    name = "bandwidth"
    rank = 6
    doc = "limit the targets' links to kbit kbit/s both ways for the window"
    params = (Param("kbit", "the rate", required=True, lo=1, hi=10_000_000, unit="kbit/s"),)

    def probe(self):
        return netns.probe("tc", ["tc", "qdisc", "add", "dev", "lo", "root", "tbf", "rate",
                                  "1mbit", "burst", "16kbit", "latency", "400ms"],
                           "the tbf qdisc")

    targets = ("uav", "fusion", "recorder", "router", "host")  # a host: its egress to the others
    cluster = True

    def apply(self, host, fault, target, state):
        if target.startswith("host/"):
            host.shape_host(host_name(target), ["tbf", "rate", f"{fault.params['kbit']}kbit",
                                                "burst", "32kbit", "latency", "400ms"])
            return []
        for name in self.links(host, target):
            host.lab.shape(name, fault.params["kbit"])
        return []

    def heal(self, host, fault, target):
        if target.startswith("host/"):
            host.unshape_host(host_name(target))
            return []
        return super().heal(host, fault, target)

    def draw(self, rng, period_s):
        return {"kbit": rng.choice([16, 64, 256])}
