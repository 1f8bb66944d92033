"""``bandwidth``: both directions of a link limited by a token bucket (the tbf qdisc)."""

from swarm.runtime.faults import netns
from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param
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

    def apply(self, host, fault, target, state):
        for name in self.links(host, target):
            host.lab.shape(name, fault.params["kbit"])
        return []

    def draw(self, rng, period_s):
        return {"kbit": rng.choice([16, 64, 256])}
