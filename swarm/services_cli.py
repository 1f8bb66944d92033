"""Sub-commands of the distributed services and of the recordings.

Each service is ``main(config, ...)`` in its module; here is only the argument block.
"""

from __future__ import annotations

import os
from pathlib import Path


def _as_child() -> None:
    """Started by ``swarm run``: die with the launcher (SIGTERM via PR_SET_PDEATHSIG)."""
    parent = os.environ.get("SWARM_PARENT_PID")
    if parent:
        from swarm.bus import die_with_parent

        die_with_parent()
        if str(os.getppid()) != parent:
            os._exit(1)


def _realtime(p) -> None:
    from swarm.cli import _positive_float

    p.add_argument("--realtime", action="store_true", help="run on wall clocks (default: lockstep)")
    p.add_argument("--speed", type=_positive_float, default=1.0, metavar="X",
                   help="real-time speed-up: a period lasts T / X seconds")


def _fusion_options(p) -> None:
    """Options of the fusion's loop, on ``swarm fusion`` and passed on by ``swarm run``."""
    from swarm.cli import _nonneg_float, _positive_float

    p.add_argument("--deadline", type=_positive_float, default=10.0, metavar="S",
                   help="lockstep: close a step after S s without every member's sample")
    p.add_argument("--converge-m", type=_positive_float, metavar="M",
                   help="stop early once the filter's sqrt(trace P) is under M metres")
    p.add_argument("--pace", type=_nonneg_float, default=0.0, metavar="S",
                   help="lockstep: at most one step per S seconds (demos, fault tests)")


def cmd_run(args) -> int:
    from swarm.run import run_main

    return run_main(args)


def cmd_router(args) -> int:
    _as_child()
    from swarm.router import run_from_args

    return run_from_args(args)


def _scenario(args):
    from swarm.cli import load_scenario

    return load_scenario(args)


def _run_id(args) -> str:
    from swarm.run import check_run_id

    return check_run_id(args.run_id)


def cmd_uav(args) -> int:
    _as_child()
    from agents.uav import main
    from swarm.bus import StopFlag, config_from_args

    sc = _scenario(args)
    start = tuple(args.start) if args.start else None
    return main(config_from_args(args), sc, _run_id(args), args.id, StopFlag(),
                realtime=args.realtime, speed=args.speed, start=start)


def cmd_fusion(args) -> int:
    _as_child()
    from fusion.service import main
    from swarm.bus import StopFlag, config_from_args

    sc = _scenario(args)
    return main(config_from_args(args), sc, _run_id(args), args.estimator, args.planner,
                StopFlag(), expect=args.expect, deadline_s=args.deadline,
                realtime=args.realtime, speed=args.speed, converge_m=args.converge_m,
                pace_s=args.pace, wait_recorder=args.wait_recorder, resume=args.resume)


def cmd_record(args) -> int:
    _as_child()
    import time

    from logs.recorder import main, run_metadata
    from swarm.bus import StopFlag, config_from_args

    stop = StopFlag()
    sc = _scenario(args)
    run_id = _run_id(args) if args.run_id else None
    out = Path(args.output) if args.output else Path(args.out) / (
        f"{run_id or 'swarm'}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    meta = run_metadata(sc, run_id or "", {"estimator": args.estimator, "planner": args.planner})
    return main(config_from_args(args), out, run_id, meta, stop,
                foxglove=not args.no_foxglove, truth_scenario=sc if args.publish_truth else None,
                backfill=args.backfill)


def add_commands(sub, add_mission, add_output, add_zenoh, add_run_id) -> None:
    from swarm.cli import _nonneg_float, _nonneg_int, _positive_int

    add_log_commands(sub, add_zenoh)
    p = sub.add_parser("run", help="the main job: router, recorder, fusion and N UAV processes")
    add_mission(p)
    add_output(p)
    add_zenoh(p)
    add_run_id(p)
    _realtime(p)
    _fusion_options(p)
    p.add_argument("--secure", action="store_true",
                   help="TLS on every link, a certificate per process, access control")
    p.add_argument("--restarts", type=_nonneg_int, default=3, metavar="R",
                   help="restart a dead fusion up to R times; it resumes where it died")
    p.add_argument("--trace", action="store_true", help="add the per-step trace to --json")
    p.add_argument("--no-report", action="store_true", help="skip the report PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("router", help="a Zenoh router (Python session in router mode)")
    add_zenoh(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("uav", help="one UAV agent process")
    p.add_argument("--id", type=_positive_int, required=True, metavar="J", help="UAV id (>= 1)")
    p.add_argument("--start", type=float, nargs=2, metavar=("X", "Y"),
                   help="start position in metres (default: the scenario's rule)")
    add_mission(p)
    add_zenoh(p)
    add_run_id(p, default="demo")
    _realtime(p)
    p.set_defaults(func=cmd_uav)

    p = sub.add_parser("fusion", help="the fusion service (estimator + planner)")
    add_mission(p)
    add_zenoh(p)
    add_run_id(p, default="demo")
    _realtime(p)
    p.add_argument("--expect", type=_nonneg_int, default=0, metavar="N",
                   help="wait for N UAV tokens before step 1 (default: start with whoever is up)")
    _fusion_options(p)
    p.add_argument("--wait-recorder", type=_nonneg_float, default=0.0, metavar="S",
                   help="wait up to S s for a recorder's token before step 1")
    p.add_argument("--resume", action="store_true",
                   help="rebuild a dead fusion's state from the UAVs' histories, carry on")
    p.set_defaults(func=cmd_fusion)

    p = sub.add_parser("record", help="record the bus to MCAP")
    add_mission(p)
    add_output(p)
    add_zenoh(p)
    add_run_id(p)
    p.add_argument("--output", metavar="FILE.mcap",
                   help="the file (default: OUT/<run>-<time>.mcap)")
    p.add_argument("--no-foxglove", action="store_true", help="no derived Foxglove channels")
    p.add_argument("--backfill", action="store_true",
                   help="also record every UAV's sample history (a recorder replacing a dead one)")
    p.add_argument("--publish-truth", action="store_true",
                   help="publish the scenario's ground truth once ready (multi-machine runs)")
    p.set_defaults(func=cmd_record)


def cmd_info(args) -> int:
    from logs.info import info_main

    return info_main(args)


def cmd_replay(args) -> int:
    from logs.replay import replay_main

    return replay_main(args)


def cmd_rerun(args) -> int:
    from logs.rerun import rerun_main

    return rerun_main(args)


def add_log_commands(sub, add_zenoh) -> None:
    from swarm.cli import ESTIMATOR_CHOICES, PLANNER_CHOICES, _positive_float

    p = sub.add_parser("info", help="what is in a recording (also a truncated one)")
    p.add_argument("files", nargs="+", metavar="FILE", help="MCAP file(s)")
    p.add_argument("--repair", metavar="OUT.mcap",
                   help="write a finished copy of what was salvaged")
    p.add_argument("--merge", metavar="OUT.mcap", help="merge the files into one")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("replay", help="republish a recording over Zenoh")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--rate", type=_positive_float, default=1.0, metavar="X",
                   help="time scale (2 = twice as fast)")
    p.add_argument("--max", action="store_true", help="as fast as possible")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--topics", action="append", default=[], metavar="GLOB",
                   help="replay only keys matching (repeatable), e.g. 'swarm/*/uav/*/rss'")
    p.add_argument("--exclude", action="append", default=[], metavar="GLOB",
                   help="skip keys matching (repeatable)")
    p.add_argument("--start", type=float, metavar="S", help="offset (s) from the first message")
    p.add_argument("--end", type=float, metavar="S", help="offset (s) to stop at")
    p.add_argument("--run-id", metavar="ID", help="remap swarm/<recorded run>/ to swarm/<ID>/")
    p.add_argument("--warmup", type=float, default=0.5, metavar="S",
                   help="wait S s after connecting before the first message")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_zenoh(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("rerun", help="re-fuse the recorded RSS offline and compare")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--estimator", choices=ESTIMATOR_CHOICES, help="counterfactual estimator")
    p.add_argument("--planner", choices=PLANNER_CHOICES, help="counterfactual planner")
    p.add_argument("--per-step", action="store_true", help="include every step in --json")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_rerun)
