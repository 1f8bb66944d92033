"""``swarm run``: the main job. Its arguments checked, a ``Mission`` run
(``swarm.runtime.mission``: the life cycle of a run), its summary printed and its promises
("complete", "lost 0") checked: the exit status is the verdict.
"""

from __future__ import annotations

import json

from swarm.kernel.specs import DEFAULT_LEASE_TTL_S as LEASE_TTL_S, LEASE_TTL_RANGE_S
from swarm.commands.options import (HelpFromKinds, add_fusion_loop, add_mission, add_output,
                                    add_realtime, add_run_id, add_zenoh, check_plugins,
                                    check_resources, float_in, int_at_least, load_scenario,
                                    nonneg_int)
from swarm.kernel.errors import SwarmError

FORK_PAST = 50  # --uav-start auto forks UAVs from a zygote for swarms larger than this


def cmd_run(args) -> int:
    from swarm.commands.progress import progress_bar
    from swarm.runtime.mission import Mission

    mission_type = Mission
    if args.hosts:
        from swarm.runtime.hosts_mission import HostsMission

        mission_type = HostsMission
        args.cluster = cluster_of(args)
    check_lease(args)
    check_listen(args)
    sc = load_scenario(args)
    check_plugins(args, sc)
    args.fork_uavs = args.uav_start == "fork" or (args.uav_start == "auto"
                                                  and sc.uavs.count > FORK_PAST)
    if not args.hosts:  # (over a cluster the UAV processes run on its hosts)
        check_resources(sc, uav_processes="fork" if args.fork_uavs else "exec")
    check_metrics(args)
    mission = mission_type(args, sc, progress=progress_bar, viewer=viewer_for(args))
    try:
        return finish(mission, mission.run(), args)
    finally:
        mission.live.close()  # (--metrics: served until the summary is out)


def finish(mission, code: int, args) -> int:
    """The summary printed, its promises checked: the exit code."""
    from swarm.runtime.run_summary import check_promises

    summary = mission.summary
    if summary is None:  # stopped before the recorder made its file
        print(f"interrupted before the recording started: nothing recorded in {mission.out}",
              file=mission.human)
        return code
    if args.json:
        print(json.dumps(summary))
    print_run_summary(summary, mission.human)
    if summary.get("report_error"):
        raise SwarmError(f"report not written: {summary['report_error']}")
    if not mission.interrupted:
        check_promises(summary, mission.nemesis.failures if mission.nemesis else ())
    return code


def check_lease(args) -> None:
    """--lease-ttl is the lease of fusion replicas' leader: refused without replicas (it
    would change nothing), the default otherwise."""
    from swarm.kernel.errors import UsageError

    if args.lease_ttl is not None and args.fusion_replicas < 2:
        raise UsageError("--lease-ttl: the leader's lease of fusion replicas; this run has "
                         "one fusion (give --fusion-replicas 2 or more" +
                         (", or the fusion role on two or more hosts)" if args.hosts else ")"))
    if args.lease_ttl is None:
        args.lease_ttl = LEASE_TTL_S


def check_listen(args) -> None:
    """--listen: where the run's own router listens besides its loopback port (a viewer or a
    process on another machine connects there); refused where the run has no router of its
    own to give it to, not ignored."""
    from swarm.kernel.bus import check_endpoint
    from swarm.kernel.errors import UsageError

    if not args.listen:
        return
    for why, given in (("--connect: the router is someone else's (give it --listen)",
                        args.connect),
                       ("--hosts: each host's router listens where the cluster file says",
                        args.hosts),
                       ("--secure: its router listens on its own TLS endpoint only",
                        args.secure)):
        if given:
            raise UsageError(f"--listen with {why}")
    for ep in args.listen:
        check_endpoint(ep, "--listen")


def cluster_of(args):
    """--hosts: the cluster file, checked; its UAVs are the mission's (--uavs must agree)."""
    from swarm.kernel.errors import UsageError
    from swarm.runtime.cluster import load

    cluster = load(args.hosts)
    n = len(cluster.uav_ids)
    if args.uavs is not None and args.uavs != n:
        raise UsageError(f"--uavs {args.uavs}: the cluster file {args.hosts} places {n} UAVs")
    args.uavs = n
    fusions, members = len(cluster.fusion_hosts), len(cluster.etcd_hosts)
    if args.fusion_replicas not in (1, fusions):
        raise UsageError(f"--fusion-replicas {args.fusion_replicas}: the cluster file "
                         f"{args.hosts} places {fusions} fusion(s) (a replica per fusion host)")
    if args.etcd_members not in (1, members or 1):
        raise UsageError(f"--etcd-members {args.etcd_members}: the cluster file {args.hosts} "
                         f"places {members} (one per host with the etcd role)")
    args.fusion_replicas, args.etcd_members = fusions, members or 1
    if args.secure or cluster.secure:  # the flag, or the cluster file's [bus] secure
        from dataclasses import replace

        cluster, args.secure = replace(cluster, secure=True, names={}), True
    return cluster


def check_metrics(args) -> None:
    """--metrics: its port free now, and not one the viewer takes (exit 2, one line)."""
    from swarm.commands.metrics import check_metrics_address

    check_metrics_address(args, [("--view-http", args.view_http),
                                 ("--view-foxglove", args.view_foxglove)] if args.view else [])


def viewer_for(args):
    """With --view: its ports checked now, and how the mission starts it beside the run."""
    if not args.view:
        return None
    from swarm.commands.view import check_view_ports, start_viewer

    check_view_ports(args)
    return lambda launcher, run_id, say: start_viewer(launcher, run_id, args, say)


def add_programs(p) -> None:
    """--uav-exec / --fusion-exec: other people's UAV or fusion, in any language."""
    p.add_argument("--uav-exec", action="append", metavar="[J:]CMD",
                   help="run CMD (split like a shell command line) for every UAV, or for UAV "
                        "J only (repeatable): a program speaking the stdio protocol v1 "
                        "(docs/design/protocol.md); 'native:CMD' joins the bus itself")
    p.add_argument("--fusion-exec", metavar="CMD",
                   help="run CMD as the fusion (stdio protocol v1, or 'native:CMD')")
    p.add_argument("--mutant", metavar="NAME",
                   help="TESTING AID: a planted bug in the built-in UAVs or fusion (swarm "
                        "mutants lists them), to see the checker catch it")


def print_run_summary(s: dict, stream) -> None:
    from rich.markup import escape

    from swarm.kernel.terminal import console

    c = console(stream)
    if s["per_step"]:
        from swarm.commands.progress import summary_table

        summary_table(s, stream)
    kinds = {}
    for e in s["events"]:
        kinds[e["kind"]] = kinds.get(e["kind"], 0) + 1
    first = s["first_step_s"]
    members = s["members"]
    if len(members) > 20:  # (a thousand ids say less than their count and range)
        members = f"{len(members)} UAVs, {members[0]}..{members[-1]}"
    c.print(escape(f"recording {s['mcap']}: {s['messages']} messages, lost {s['lost']}, "
                   f"{'complete' if s['complete'] else 'NOT complete'}; members {members}; "
                   f"events {kinds}; " + (f"first step after {first:.2f} s" if first is not None
                                          else "no step fused")))
    sec = s.get("security") or {}
    if sec.get("mode") == "tls-acl":
        who = ", ".join(f"{k} {v}" for k, v in sorted(sec.get("denied_by", {}).items()))
        c.print(escape(f"security: TLS, a certificate per process, access control; the "
                       f"routers denied {sec.get('denied')} message(s)" +
                       (f" ({who})" if who else "") +
                       f" and refused {sec.get('refused_links')} link(s)"))
    verdict = s.get("check")
    if verdict is not None:
        word = {"ok": "ok: every invariant holds", "failed": "FAILED",
                "unknown": "UNKNOWN: nothing refuted, but not everything could be verified"}
        c.print(escape(f"check: {word[verdict['status']]}"))
        for v in verdict["violations"][:5]:
            c.print(escape(f"  VIOLATION {v['check']} step {v['step']}: {v['text']}"))
        for u in verdict["unknown"][:5]:
            c.print(escape(f"  not verified: {u}"))
    for p in s.get("report", []):
        c.print(escape(f"wrote {p}"))
    if s.get("interrupted"):
        c.print("interrupted: the recording above was finished cleanly")


def add_parsers(sub) -> None:
    from swarm.commands.metrics import add_metrics_option
    from swarm.commands.view import add_view_options

    p = sub.add_parser("run", help="the main job: router, recorder, fusion and N UAV processes")
    add_view_options(p)
    add_mission(p)
    add_output(p)
    add_zenoh(p)
    add_run_id(p)
    add_realtime(p)
    add_fusion_loop(p)
    p.add_argument("--secure", action="store_true",
                   help="TLS on every link, a certificate per process, access control")
    p.add_argument("--uav-start", choices=("auto", "fork", "exec"), default="auto",
                   help="how UAV processes start: exec (a fresh interpreter each, ~22 MB "
                        "PSS), fork (from one zygote that imported everything once, sharing "
                        f"its pages), auto (fork past {FORK_PAST} UAVs; default)")
    p.add_argument("--restarts", type=nonneg_int, default=3, metavar="R",
                   help="restart a dead fusion up to R times; it resumes where it died")
    p.add_argument("--trace", action="store_true", help="add the per-step trace to --json")
    p.add_argument("--no-report", action="store_true", help="skip the report PNG")
    p.add_argument("--no-check", action="store_true",
                   help="skip the checker's verdict on the recording (swarm check): the "
                        "summary then makes no claim beyond complete and lost")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the files of an earlier run with the same id in --out")
    p.add_argument("--faults", metavar="FILE.toml", action=HelpFromKinds,
                   help_of=lambda kinds: f"a fault schedule: {', '.join(kinds.names())} (see "
                                         "README); every fault healed by the end")
    p.add_argument("--fusion-replicas", type=int_at_least(1, 5), default=1, metavar="K",
                   help="K fusion replicas: one leads (elected in an etcd the run starts), "
                        "the others follow in shadow and take over when it is lost")
    p.add_argument("--etcd-members", type=int, choices=(1, 3), default=1, metavar="M",
                   help="with replicas: the etcd's members, 1 or 3 (a quorum survives one "
                        "down; faults may target etcd/J)")
    p.add_argument("--lease-ttl", type=float_in(*LEASE_TTL_RANGE_S), metavar="S",
                   help="with replicas: the leader's lease in etcd, %g to %g s (default "
                        "%g; a failover takes ~S s)" % (*LEASE_TTL_RANGE_S, LEASE_TTL_S))
    add_programs(p)
    p.add_argument("--hosts", metavar="CLUSTER.toml",
                   help="run over several machines: each service on the host the cluster file "
                        "gives it, started over ssh (see README, \"Across machines\")")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_metrics_option(p, "the run's live")
    p.set_defaults(func=cmd_run)
