"""The spec of each built-in service, from its file (``--spec FILE``, or ``$SWARM_SPEC``) or
from the flags of ``swarm uav``, ``swarm record`` and ``swarm router`` (the same spec either
way: ``swarm.kernel.specs``), and the bus a spec names."""

from __future__ import annotations

import time
from pathlib import Path

from swarm.commands.options import load_scenario
from swarm.kernel.errors import UsageError
from swarm.kernel.messages import check_run_id


def spec_file(args) -> str | None:
    import os

    from swarm.kernel.specs import SPEC_ENV

    return args.spec or os.environ.get(SPEC_ENV) or None


def with_bus(spec, args):
    """The spec, with the bus its command line gives (the launcher's endpoints, a network
    namespace's link, --secure's configuration), which wins over the file's."""
    if args.connect or args.listen or args.zenoh_config:
        spec.bus = bus_of(args)
    return spec


def bus_of(args):
    from swarm.kernel.specs import Bus

    return Bus(connect=list(args.connect or []), listen=list(args.listen or []),
               zenoh_config=args.zenoh_config)


def bus_config(bus, mode: str = "client"):
    from swarm.kernel.bus import make_config

    return make_config(mode, connect=bus.connect, listen=bus.listen,
                       config_file=bus.zenoh_config)


def uav_spec(args):
    """The UAV's spec: its file (--spec, or $SWARM_SPEC), or the one its flags make."""
    import shlex

    from swarm.kernel.specs import Time, UavSpec

    given = spec_file(args)
    if given:
        from swarm.kernel.specs import read_spec

        spec = read_spec(given, "uav")
        if args.id is not None and args.id != spec.uav_id:
            raise UsageError(f"--id {args.id}: the spec {given} is UAV {spec.uav_id}'s")
        return with_bus(spec, args)
    if args.id is None:
        raise UsageError("swarm uav: give --id J (or --spec FILE)")
    sc = load_scenario(args)
    return UavSpec(run_id=check_run_id(args.run_id), uav_id=args.id, scenario=sc.to_dict(),
                   bus=bus_of(args), time=Time(realtime=args.realtime, speed=args.speed),
                   start=tuple(args.start) if args.start else None,
                   exec=shlex.split(args.exec) if args.exec else None)


def router_spec(args):
    """The router's spec: its file (--spec, or $SWARM_SPEC), or the one its flags make."""
    given = spec_file(args)
    if given:
        from swarm.kernel.specs import read_spec

        return with_bus(read_spec(given, "router"), args)
    from swarm.kernel.specs import RouterSpec

    return RouterSpec(bus=bus_of(args), lease_s=args.lease_s, log_denials=args.log_denials)


def recorder_spec(args):
    """The recorder's spec: its file (--spec, or $SWARM_SPEC), or the one its flags make."""
    given = spec_file(args)
    if given:
        from swarm.kernel.specs import read_spec

        return with_bus(read_spec(given, "recorder"), args)
    from swarm.kernel.specs import RecorderSpec

    sc = load_scenario(args)
    run_id = check_run_id(args.run_id) if args.run_id else None
    out = Path(args.output) if args.output else Path(args.out) / (
        f"{run_id or 'swarm'}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    return RecorderSpec(
        run_id=run_id, scenario=sc.to_dict(), output=str(out), bus=bus_of(args),
        estimator=args.estimator, planner=args.planner, security=args.security,
        faults_toml=Path(args.faults).read_text(encoding="utf-8") if args.faults else None,
        backfill=args.backfill, continues=list(args.continues or ()),
        publish_truth=args.publish_truth, foxglove=not args.no_foxglove,
        overwrite=args.overwrite, run_options=args.run_options or "{}")
