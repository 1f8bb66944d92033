"""``partition``: a process's link cut, hard (both ends down: the peer knows at once) or
silent (every packet dropped with iptables: nobody is told until a lease runs out)."""

from swarm.runtime.faults import netns
from swarm.runtime.faults.kinds import register
from swarm.runtime.faults.kinds.base import Param, child_name, host_name
from swarm.runtime.faults.kinds.network import LinkKind


@register
class Partition(LinkKind):
    name = "partition"
    rank = 4
    doc = "cut the targets' links for the window (hard: link down; silent: packets dropped)"
    params = (Param("mode", "hard: both ends of the link down (a host: packets refused); "
                            "silent: every packet dropped",
                    type="choice", choices=("hard", "silent"), default="hard"),
              Param("peers", "a host target: cut only from these hosts (default: from every "
                             "other host); fusion/leader or fusion/standby: [\"etcd\"], cut "
                             "from the etcd members only (it still reaches the UAVs)",
                    type="targets"))
    targets = ("uav", "fusion", "recorder", "router", "host")
    lane = "cut"
    color = "#e53935"
    reproducible = True  # nothing gets through: no packet timing decides anything
    cluster = True
    hosts_rank = 2  # chaos --hosts: Jepsen's shapes (draw_over_hosts)
    hits_leader = True  # with replicas: the leader's host isolated (a failover)

    def probe(self):
        return netns.probe("iptables", ["iptables", "-A", "INPUT", "-s", "127.0.0.2", "-j",
                                        "DROP"], "iptables")

    def rules(self, targets, windowed, realtime):
        hosts = [t for t in targets if t.startswith("host/")]
        if hosts and len(hosts) != len(targets):
            return ("target", "mixes hosts and processes: a partition cuts hosts or "
                              "processes' links, not both")
        return None

    def param_rules(self, targets, params):
        hosts = [t for t in targets if t.startswith("host/")]
        peers = params.get("peers") or []
        if "etcd" in peers and (peers != ["etcd"] or
                                not all(t in ("fusion/leader", "fusion/standby")
                                        for t in targets)):
            return ("peers", "[\"etcd\"] cuts fusion/leader or fusion/standby from etcd "
                             "alone: give no other peer and no other target")
        if peers and not hosts and "etcd" not in peers:
            return ("peers", "a process's partition takes peers [\"etcd\"] only (between "
                             "hosts: host/NAME)")
        return None

    def apply(self, host, fault, target, state):
        if target.startswith("host/"):
            peers = [host_name(p) for p in fault.params.get("peers") or []]
            return host.cut_host(host_name(target), peers, fault.params["mode"])
        if fault.params.get("peers") == ["etcd"]:  # the leadership's store only
            host.lab.block_ports(child_name(target), host.etcd_ports(), fault.params["mode"])
            return []
        for name in self.links(host, target):
            (host.lab.cut if fault.params["mode"] == "hard" else host.lab.drop)(name)
        return [(w, False) for w in self.watched(target)]

    def heal(self, host, fault, target):
        if target.startswith("host/"):
            return host.heal_host(host_name(target))
        super().heal(host, fault, target)
        return [(w, True) for w in self.watched(target)]

    def needs_backfill(self, fault) -> bool:
        return any(t.startswith("host/") for t in fault.targets) or super().needs_backfill(fault)

    @staticmethod
    def watched(target: str) -> list[str]:
        """Whose token shows the cut took (and the heal): a UAV's, or the recorder's (back
        means reconnected: what is said next reaches the recording)."""
        if target.startswith("uav/"):
            return [target]
        return ["recorder/"] if target == "recorder" else []

    def draw(self, rng, period_s):
        return {"mode": rng.choice(["hard", "silent"])}

    def draw_over_hosts(self, rng, hosts, uavs):
        """One of Jepsen's shapes: a host isolated, random halves, or a bridge (two halves
        that one host still joins); hard or silent."""
        return {**self.shape(rng, hosts), "mode": rng.choice(["hard", "silent"])}

    @staticmethod
    def shape(rng, hosts: list[str]) -> dict:
        shapes = ["isolated", "halves"] + (["bridge"] if len(hosts) >= 3 else [])
        shape = rng.choice(shapes)
        order = rng.sample(hosts, len(hosts))
        if shape == "isolated":
            return {"target": f"host/{order[0]}"}
        if shape == "bridge":
            order = order[1:]  # order[0] joins both halves
        cut = rng.randint(1, len(order) - 1)
        a, b = order[:cut], order[cut:]
        return {"target": [f"host/{h}" for h in sorted(a)],
                "peers": [f"host/{h}" for h in sorted(b)]}
