"""``loss``: a random share of a link's packets dropped (iptables' statistic match)."""

from swarm.runtime.faults import netns
from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param, host_name
from swarm.runtime.faults.kinds.network import LinkKind


@register
class Loss(LinkKind):
    name = "loss"
    rank = 5
    doc = "drop a random percent of the targets' packets for the window"
    params = (Param("percent", "share of packets dropped", required=True, lo=0, hi=100,
                    lo_open=True),
              Param("peers", "a host target: only its traffic with these hosts (default: "
                             "with every other host)", type="targets"))
    targets = ("uav", "fusion", "recorder", "router", "host")  # a host: its traffic to the others
    cluster = True

    def probe(self):
        return netns.probe("iptables", ["iptables", "-A", "OUTPUT", "-m", "statistic",
                                        "--mode", "random", "--probability", "0.5", "-j",
                                        "DROP"], "iptables' statistic match")

    def apply(self, host, fault, target, state):
        if target.startswith("host/"):
            host.lossy_host(host_name(target), fault.params["percent"],
                            [host_name(p) for p in fault.params.get("peers") or []])
            return []
        for name in self.links(host, target):
            host.lab.drop(name, fault.params["percent"])
        return []

    def heal(self, host, fault, target):
        if target.startswith("host/"):
            host.heal_loss(host_name(target))
            return []
        return super().heal(host, fault, target)

    def draw(self, rng, period_s):
        return {"percent": rng.choice([10, 25, 50])}
