"""``swarm lab up|status|down DIR``: several machines on this one, for trying and showing a
multi-host swarm (``swarm.runtime.hostlab``: network namespaces on one bridge, an sshd each,
a cluster file), the way Jepsen ships a ready environment of nodes."""

from __future__ import annotations

import json
import sys

from swarm.commands.options import int_at_least
from swarm.kernel.errors import SwarmError


def cmd_lab_up(args) -> int:
    from swarm.runtime.hostlab import HostLab

    lab = HostLab(args.dir, args.hosts)
    cluster = lab.up(uavs=args.uavs, replicas=args.fusion_replicas, secure=args.secure)
    hosts = lab.status()
    if args.json:
        print(json.dumps({"cluster": str(cluster), "hosts": hosts}))
    out = sys.stderr if args.json else sys.stdout
    print(f"lab {lab.name}: {len(hosts)} hosts up; cluster file {cluster}", file=out)
    for h in hosts:
        print(f"  {h['name']}  {h['address']}  (namespace {h['namespace']})", file=out)
    print(f"run: swarm run --hosts {cluster}    remove: swarm lab down {lab.dir}", file=out)
    return 0


def cmd_lab_status(args) -> int:
    from swarm.runtime.hostlab import HostLab

    lab = HostLab.open(args.dir)
    hosts = lab.status()
    if args.json:
        print(json.dumps({"lab": lab.name, "hosts": hosts}))
        return 0
    for h in hosts:
        state = "up" if h["exists"] else "GONE"
        print(f"{h['name']}  {h['address']}  {state}")
        for p in h["processes"]:
            print(f"    {p}")
    return 0


def cmd_lab_down(args) -> int:
    from swarm.runtime.hostlab import HostLab

    try:
        lab = HostLab.open(args.dir)
    except SwarmError:
        print(f"no lab in {args.dir}: nothing to remove")  # down twice is fine
        return 0
    left = lab.down()
    if left:
        raise SwarmError(f"lab {lab.name}: could not remove {', '.join(left)}")
    print(f"lab {lab.name}: removed (hosts, bridge, sshds, keys)")
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("lab", help="several hosts on this machine (namespaces + sshd) for "
                                   "swarm run --hosts")
    labs = p.add_subparsers(dest="lab_command", metavar="up|status|down", required=True)
    up = labs.add_parser("up", help="make the hosts and their cluster.toml (root)")
    up.add_argument("--hosts", type=int_at_least(1, 200), default=3, metavar="N")
    up.add_argument("--uavs", type=int_at_least(1, 1000), metavar="N",
                    help="UAVs dealt round the hosts (default: one per host)")
    up.add_argument("--fusion-replicas", type=int_at_least(1, 5), default=1, metavar="K",
                    help="a fusion replica on each of the first K hosts, etcd members on the "
                         "first three (as swarm run --fusion-replicas, over the lab)")
    up.add_argument("--out", dest="dir", default="lab", metavar="DIR",
                    help="the lab's directory: keys, state, cluster.toml (default: ./lab)")
    up.add_argument("--secure", action="store_true",
                    help="a cluster file whose runs are secure ([bus] secure: TLS, a "
                         "certificate per process, access control, etcd over TLS)")
    up.add_argument("--json", action="store_true")
    up.set_defaults(func=cmd_lab_up)
    for name, func, what in (("status", cmd_lab_status, "what exists and what runs where"),
                             ("down", cmd_lab_down, "remove everything the lab made")):
        q = labs.add_parser(name, help=what)
        q.add_argument("dir", metavar="DIR")
        if name == "status":
            q.add_argument("--json", action="store_true")
        q.set_defaults(func=func)
