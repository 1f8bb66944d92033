"""``swarm router``, ``swarm uav``, ``swarm fusion``, ``swarm record``: each service alone, for
multi-machine use and docker-compose. Each service is ``main(config, ...)`` in its module; here
is only the argument block."""

from __future__ import annotations

from pathlib import Path

from swarm.kernel.specs import DEFAULT_LEASE_TTL_S as LEASE_TTL_S, LEASE_TTL_RANGE_S
from swarm.commands.metrics import add_metrics_option
from swarm.commands.options import (HelpFromKinds, add_fusion_loop, add_mission, add_output,
                                    add_realtime, add_run_id, add_zenoh, check_plugins,
                                    float_in, load_scenario, nonneg_float, nonneg_int,
                                    positive_float, positive_int, step_list)
from swarm.commands.role_specs import (bus_config, bus_of, recorder_spec, router_spec,
                                       spec_file, uav_spec, with_bus)
from swarm.kernel.errors import UsageError
from swarm.kernel.messages import check_run_id


def cmd_router(args) -> int:
    from swarm.runtime.launcher import as_child
    from swarm.runtime.router import run_from_spec

    as_child()
    return run_from_spec(router_spec(args))


def cmd_uav(args) -> int:
    from agents.uav import main
    from swarm.kernel.bus import StopFlag
    from swarm.runtime.launcher import as_child

    as_child()
    spec = uav_spec(args)
    return main(bus_config(spec.bus), spec, StopFlag())


def cmd_fusion(args) -> int:
    from fusion.process import main
    from swarm.kernel.bus import StopFlag
    from swarm.runtime.launcher import as_child

    as_child()
    spec = fusion_spec(args)
    service = None
    if spec.mutant:  # a planted bug (swarm mutants): a testing aid, never by default
        from fusion.mutants import MUTANTS

        if spec.mutant not in MUTANTS:
            raise UsageError(f"mutant {spec.mutant!r}: not a fusion mutant")
        service = MUTANTS[spec.mutant]
    from logs.live_metrics import FusionCollector
    from swarm.commands.metrics import with_metrics

    return with_metrics(args, FusionCollector, lambda hook: main(
        bus_config(spec.bus), spec, StopFlag(), service, on_service=hook))


def fusion_spec(args):
    """The fusion's spec: its file (--spec, or $SWARM_SPEC), or the one its flags make."""
    import shlex

    from swarm.kernel.specs import FusionSpec, Replica, Time, read_spec

    given = spec_file(args)
    if given:
        spec = read_spec(given, "fusion")
        from swarm.kernel.scenario import from_dict

        check_plugins_named(spec.estimator, spec.planner, from_dict(spec.scenario, given))
        return with_bus(spec, args)
    sc = load_scenario(args)
    check_plugins(args, sc)
    return FusionSpec(
        run_id=check_run_id(args.run_id), scenario=sc.to_dict(), estimator=args.estimator,
        planner=args.planner, bus=bus_of(args),
        time=Time(realtime=args.realtime, speed=args.speed, pace_s=args.pace),
        expect=args.expect, deadline_s=args.deadline, converge_m=args.converge_m,
        wait_recorder_s=args.wait_recorder, resume=args.resume,
        barrier_steps=list(args.barrier_steps),
        message_faults=message_fault_entries(args.message_faults),
        replica=Replica(etcd=args.etcd, replica=args.replica, lease_ttl_s=args.lease_ttl,
                        etcd_tls=etcd_tls(args)) if args.standby else None,
        exec=shlex.split(args.exec) if args.exec else None)


def check_plugins_named(estimator: str, planner: str, scenario) -> None:
    import argparse

    check_plugins(argparse.Namespace(estimator=estimator, planner=planner), scenario)


def etcd_tls(args):
    """--etcd-ca/--etcd-cert/--etcd-key: all three or none (an https etcd that asks for a
    client certificate)."""
    given = [args.etcd_ca, args.etcd_cert, args.etcd_key]
    if not any(given):
        return None
    if not all(given):
        raise UsageError("--etcd-ca, --etcd-cert and --etcd-key go together (TLS to etcd)")
    return tuple(given)


def message_fault_entries(path) -> list[dict]:
    """The faults of a schedule file that the fusion applies, as it takes them."""
    if not path:
        return []
    from swarm.kernel import toml_files
    from swarm.runtime.faults.kinds.message import fusion_entries

    p = Path(path)
    data = toml_files.parse(toml_files.read_text(p, "fault schedule", UsageError), str(p),
                            UsageError)
    return fusion_entries(list(data.get("fault", [])))


def cmd_record(args) -> int:
    from logs.recorder import main, run_metadata
    from swarm.kernel.bus import StopFlag
    from swarm.runtime.launcher import as_child

    from swarm.kernel.scenario import from_dict

    as_child()
    stop = StopFlag()
    spec = recorder_spec(args)
    sc = from_dict(spec.scenario, "spec")
    run_id = spec.run_id
    # a piece that continues earlier ones says which it is, so a checker knows one is missing
    meta = run_metadata(sc, run_id or "", {"estimator": spec.estimator, "planner": spec.planner,
                                           "piece": len(spec.continues) + 1,
                                           "security": spec.security,
                                           "options": spec.run_options})
    if spec.faults_toml is not None:
        meta["swarm.faults"] = {"toml": spec.faults_toml}
    from logs.live_metrics import RecorderCollector
    from swarm.commands.metrics import with_metrics

    return with_metrics(args, lambda loop: RecorderCollector(loop, run_id), lambda hook: main(
        bus_config(spec.bus), Path(spec.output), run_id, meta, stop, foxglove=spec.foxglove,
        truth_scenario=sc if spec.publish_truth else None, backfill=spec.backfill,
        overwrite=spec.overwrite, continues=spec.continues, on_loop=hook))


def cmd_inject(args) -> int:
    from swarm.kernel.bus import StopFlag, config_from_args
    from swarm.runtime.faults.inject import main
    from swarm.runtime.launcher import as_child

    as_child()
    stop = StopFlag()
    code = main(config_from_args(args), check_run_id(args.run_id), args.uav, args.input,
                args.count, stop, timeout_s=args.timeout)
    return code or stop.exit_code


def cmd_keep(args) -> int:
    from swarm.runtime.keeper import keep

    service = args.service[1:] if args.service[:1] == ["--"] else args.service
    if not service:
        raise UsageError("keep: give the service to run after --, e.g. swarm keep -- router")
    return keep(service, args.pidfile, args.cwd, program=args.program)


def cmd_etcd(args) -> int:
    from swarm.runtime.etcd import become_etcd, check_installed

    member = args.member[1:] if args.member[:1] == ["--"] else args.member
    return become_etcd([check_installed(), *member])


def add_parsers(sub) -> None:
    for add in (add_keep_parser, add_etcd_parser, add_router_parser, add_uav_parser,
                add_fusion_parser, add_inject_parser, add_record_parser, add_spec_parser):
        add(sub)


def cmd_spec(args) -> int:
    import json

    from swarm.kernel.specs import json_schema

    print(json.dumps(json_schema(args.role), indent=1))
    return 0


def add_spec_parser(sub) -> None:
    from swarm.kernel.specs import SPECS

    p = sub.add_parser("spec", help="the JSON Schema of a role's spec (what a node of another "
                                    "language is handed in $SWARM_SPEC)")
    p.add_argument("--schema", dest="role", choices=sorted(SPECS), required=True)
    p.set_defaults(func=cmd_spec)


def add_keep_parser(sub) -> None:
    import argparse

    p = sub.add_parser("keep", help="run one service of a multi-host run under the "
                                    "controller's ssh session (swarm run --hosts starts it)")
    p.add_argument("--pidfile", metavar="FILE", help="write '<keeper pid> <service group>'")
    p.add_argument("--cwd", metavar="DIR", help="run the service in this directory")
    p.add_argument("--program", action="store_true",
                   help="what follows -- is a whole command line (a node of another "
                        "language), not swarm's arguments")
    p.add_argument("service", nargs=argparse.REMAINDER, help="-- then the service's arguments")
    p.set_defaults(func=cmd_keep)


def add_etcd_parser(sub) -> None:
    import argparse

    p = sub.add_parser("etcd", help="an etcd member of a multi-host run with fusion replicas "
                                    "(swarm run --hosts starts it on the hosts with the etcd "
                                    "role); dies with its parent")
    p.add_argument("member", nargs=argparse.REMAINDER, help="-- then etcd's own arguments")
    p.set_defaults(func=cmd_etcd)


def add_router_parser(sub) -> None:
    p = sub.add_parser("router", help="a Zenoh router (Python session in router mode)")
    add_role_spec(p, "router")
    add_zenoh(p)
    p.add_argument("--lease-s", type=positive_float, metavar="S",
                   help="a link silent for S s is closed (Zenoh's default: 10; a cluster's "
                        "routers use 3, so that a partition shows within seconds)")
    p.add_argument("--log-denials", action="store_true",
                   help="log each message the access control refuses and each TLS link it "
                        "refuses, one line each (swarm run --secure counts them)")
    p.set_defaults(func=cmd_router)


def add_role_spec(p, role: str) -> None:
    p.add_argument("--spec", metavar="FILE.json",
                   help=f"the {role}'s spec (swarm.kernel.specs; what swarm run writes): "
                        "everything it needs, instead of the flags below (also $SWARM_SPEC)")


def add_spec(p, role: str) -> None:
    add_role_spec(p, role)
    p.add_argument("--exec", metavar="CMD",
                   help=f"a {role} program in any language, speaking the stdio protocol v1 "
                        "on its stdin/stdout (docs/design/protocol.md); this process is its "
                        "adapter on the bus")


def add_uav_parser(sub) -> None:
    p = sub.add_parser("uav", help="one UAV agent process")
    add_spec(p, "UAV")
    p.add_argument("--id", type=positive_int, metavar="J", help="UAV id (>= 1)")
    p.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"),
                   help="start position in metres (default: the scenario's rule)")
    add_mission(p)
    add_zenoh(p)
    add_run_id(p, default="demo")
    add_realtime(p)
    p.set_defaults(func=cmd_uav)


def add_fusion_parser(sub) -> None:
    p = sub.add_parser("fusion", help="the fusion service (estimator + planner)")
    add_spec(p, "fusion")
    add_mission(p)
    add_zenoh(p)
    add_run_id(p, default="demo")
    add_realtime(p)
    p.add_argument("--expect", type=nonneg_int, default=0, metavar="N",
                   help="wait for N UAV tokens before step 1 (default: start with whoever is up)")
    add_fusion_loop(p)
    p.add_argument("--wait-recorder", type=nonneg_float, default=0.0, metavar="S",
                   help="wait up to S s for a recorder's token before step 1")
    p.add_argument("--resume", action="store_true",
                   help="rebuild a dead fusion's state from the UAVs' histories, carry on")
    p.add_argument("--barrier-steps", type=step_list, default=(), metavar="K,K,...",
                   help="lockstep: before the tick of these steps, wait for the fault "
                        "scheduler's resume on swarm/<run>/control (swarm run --faults)")
    p.add_argument("--standby", action="store_true",
                   help="one of several replicas: a hot standby until etcd (--etcd) elects it")
    p.add_argument("--etcd", default="http://127.0.0.1:2379", metavar="URL",
                   help="the etcd a --standby replica campaigns in (default %(default)s)")
    for flag, what in (("--etcd-ca", "the CA that signed etcd's certificates"),
                       ("--etcd-cert", "this replica's client certificate for etcd"),
                       ("--etcd-key", "its private key")):
        p.add_argument(flag, metavar="FILE", help=f"TLS to etcd: {what}")
    p.add_argument("--replica", type=positive_int, default=1, metavar="R",
                   help="this replica's number (its name in etcd: fusion-R)")
    p.add_argument("--lease-ttl", type=float_in(*LEASE_TTL_RANGE_S), default=LEASE_TTL_S,
                   metavar="S", help="the leader's lease in etcd, %g to %g s (default "
                                     "%%(default)s): a failover takes about this long"
                                     % LEASE_TTL_RANGE_S)
    p.add_argument("--message-faults", metavar="FILE.toml", action=HelpFromKinds,
                   help_of=lambda kinds: "a fault schedule whose message kinds ("
                   f"{', '.join(kinds.kinds_with('in_fusion'))}) this fusion applies to "
                   "incoming samples")
    add_metrics_option(p, "the fusion's own")
    p.set_defaults(func=cmd_fusion)


def add_inject_parser(sub) -> None:
    from swarm.runtime.faults.kinds.inject import INPUTS as INJECT_INPUTS

    p = sub.add_parser("inject", help="forge hostile input on a run's keys (fault injection)")
    p.add_argument("--uav", type=positive_int, required=True, metavar="J",
                   help="model the forgeries on this UAV's next sample")
    p.add_argument("--input", required=True, choices=INJECT_INPUTS,
                   help="what is wrong with them (one rejection kind of the fusion's gate)")
    p.add_argument("--count", type=positive_int, default=1, metavar="N")
    p.add_argument("--timeout", type=positive_float, default=30.0, metavar="S",
                   help="give up when no sample of that UAV comes within S s")
    add_zenoh(p)
    add_run_id(p, default="demo")
    p.set_defaults(func=cmd_inject)


SECURITY_MODES = ("open", "tls-acl")


def add_record_parser(sub) -> None:
    p = sub.add_parser("record", help="record the bus to MCAP")
    add_role_spec(p, "recorder")
    add_mission(p)
    add_output(p)
    add_zenoh(p)
    add_run_id(p)
    p.add_argument("--output", metavar="FILE.mcap",
                   help="the file (default: OUT/<run>-<time>.mcap)")
    p.add_argument("--run-options", metavar="JSON",
                   help="what the run was asked beyond its scenario and schedule (swarm run "
                        "gives it: kept in the recording, so that the run can be made again)")
    p.add_argument("--security", choices=SECURITY_MODES, default="open",
                   help="what the run's bus is, written into the recording (swarm check says "
                        "it): open, or tls-acl (--secure: TLS, a certificate per process, "
                        "access control)")
    p.add_argument("--no-foxglove", action="store_true", help="no derived Foxglove channels")
    p.add_argument("--backfill", action="store_true",
                   help="also record every UAV's sample history (a recorder replacing a dead one)")
    p.add_argument("--publish-truth", action="store_true",
                   help="publish the scenario's ground truth once ready (multi-machine runs)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --output if it exists (default: refuse)")
    p.add_argument("--faults", metavar="FILE.toml",
                   help="the run's fault schedule, kept in the recording's metadata")
    p.add_argument("--continues", action="append", default=[], metavar="PIECE.mcap",
                   help="an earlier piece of this run (repeatable): read first, so that a "
                        "backfill records only what no piece has")
    add_metrics_option(p, "the recorder's own")
    p.set_defaults(func=cmd_record)
