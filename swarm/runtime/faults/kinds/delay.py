"""``delay``: every packet of a link held ``ms`` (± ``jitter_ms``) both ways.

This kernel has no netem qdisc, so a run with delay faults routes each process's link
through a relay of its own (``swarm.runtime.faults.relay``) that forwards at once until a
delay fault holds each chunk for its time, in order."""

from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param, host_name
from swarm.runtime.faults.kinds.network import LinkKind


@register
class Delay(LinkKind):
    name = "delay"
    rank = 7
    doc = "hold every packet of the targets' links ms (+- jitter_ms) both ways for the window"
    params = (Param("ms", "the delay, each way", required=True, lo=0, hi=60000, unit="ms"),
              Param("jitter_ms", "uniform jitter around it", lo=0, hi=60000, unit="ms"))
    relayed = True  # the lab puts a relay on every link

    targets = ("uav", "fusion", "recorder", "router", "host")  # a host: its egress to the others
    cluster = True
    needs_netem = True  # a host's delay is netem's

    def apply(self, host, fault, target, state):
        if target.startswith("host/"):
            host.shape_host(host_name(target), self.netem(fault))
            return []
        for name in self.links(host, target):
            host.lab.delay(name, fault.params["ms"], fault.params.get("jitter_ms", 0.0))
        return []

    def heal(self, host, fault, target):
        if target.startswith("host/"):
            host.unshape_host(host_name(target))
            return []
        return super().heal(host, fault, target)

    @staticmethod
    def netem(fault) -> list[str]:
        """A host's delay: the netem qdisc (hosts have their own kernels; this lab's has no
        netem, so a cluster run probes each host for it first)."""
        jitter = fault.params.get("jitter_ms") or 0
        return ["netem", "delay", f"{fault.params['ms']}ms", *([f"{jitter}ms"] if jitter else [])]

    def draw(self, rng, period_s):
        return {"ms": rng.choice([20, 100, 300])}
