"""``swarm info``, ``swarm replay``, ``swarm rerun``: what is in a recording, put it back on
the bus, re-fuse it offline. The work is in ``logs``; here are the arguments and the output."""

from __future__ import annotations

import json
import time
from pathlib import Path

from swarm.commands.options import add_zenoh, human, positive_float
from swarm.kernel.errors import UsageError


def cmd_info(args) -> int:
    from logs.info import describe, print_description, write_recording
    from logs.reader import read_recording

    recs = [read_recording(f) for f in args.files]
    descs = [describe(r) for r in recs]
    stream = human(args)
    out = {"files": descs}
    if args.repair:
        if len(recs) != 1:
            raise UsageError("--repair takes exactly one FILE (use --merge for several)")
        n = write_recording(recs, Path(args.repair))
        out["repaired"] = {"path": args.repair, "messages": n}
        print(f"wrote {args.repair}: {n} messages, finished file", file=stream)
    if args.merge:
        n = write_recording(recs, Path(args.merge))
        out["merged"] = {"path": args.merge, "messages": n}
        print(f"wrote {args.merge}: {n} messages from {len(recs)} files", file=stream)
    for d in descs:
        print_description(d, stream)
    if args.json:
        print(json.dumps(out, default=list))
    return 0


def cmd_replay(args) -> int:
    from logs.reader import read_recording
    from logs.replay import replay, select
    from swarm.kernel.bus import StopFlag, config_from_args, open_session

    if args.start is not None and args.end is not None and args.end < args.start:
        raise UsageError("--end must not be before --start")
    t_read = time.perf_counter()
    rec = read_recording(args.file)
    stream = human(args)
    if not rec.complete:
        print(f"{args.file}: cut off ({rec.problem}); replaying the {len(rec.messages)} "
              "salvaged messages", file=stream)
    msgs = select(rec.messages, args.topics, args.exclude, args.start, args.end)
    stop = StopFlag()
    session = open_session(config_from_args(args))
    try:
        time.sleep(args.warmup)  # let subscriptions reach us before the first message
        res = replay(session, msgs, args.rate, args.max, args.loop, args.run_id, stop)
    finally:
        session.close()
    res["selected"] = len(msgs)
    res["read_s"] = time.perf_counter() - t_read - res["wall_s"] - args.warmup
    print(f"replayed {res['published']} of {len(rec.messages)} messages in {res['wall_s']:.2f} s"
          f" ({res['messages_per_s'] or 0:.0f} msg/s)", file=stream)
    if args.json:
        print(json.dumps(res))
    return 130 if stop else 0


def cmd_rerun(args) -> int:
    from logs.reader import read_recording
    from logs.rerun import rerun

    rec = read_recording(args.file)
    res = rerun(rec, args.estimator, args.planner)
    stream = human(args)
    if not rec.complete:
        print(f"note: {args.file} is cut off ({rec.problem}); re-ran what was salvaged",
              file=stream)
    if res["counterfactual"]:
        print(f"counterfactual: recorded {res['recorded']['estimator']}/"
              f"{res['recorded']['planner']} vs. {res['rerun']['estimator']}/"
              f"{res['rerun']['planner']} on the same {res['steps']} steps of samples",
              file=stream)
        print(f"{'step':>5} {'recorded err m':>15} {'rerun err m':>12}", file=stream)
        rows = res["per_step"]
        for r in rows[:: max(1, len(rows) // 12)] + rows[-1:]:
            print(f"{r['step']:>5} {r.get('recorded_error_m', float('nan')):>15.1f} "
                  f"{r.get('rerun_error_m', float('nan')):>12.1f}", file=stream)
        code = 0
    elif res["identical"]:
        print(f"identical: {res['compared']['estimates']} estimates and "
              f"{res['compared']['waypoints']} waypoints re-computed bit for bit", file=stream)
        code = 0
    else:
        d = res["first_difference"]
        print(f"DIFFERENT at step {d['step']} ({d['what']}): recorded {d['recorded']}, "
              f"rerun {d['rerun']}", file=stream)
        code = 1
    if args.json:
        if not args.per_step:
            res.pop("per_step")
        print(json.dumps(res))
    return code


def add_parsers(sub) -> None:
    p = sub.add_parser("info", help="what is in a recording (also a truncated one)")
    p.add_argument("files", nargs="+", metavar="FILE", help="MCAP file(s)")
    p.add_argument("--repair", metavar="OUT.mcap",
                   help="write a finished copy of what was salvaged")
    p.add_argument("--merge", metavar="OUT.mcap", help="merge the files into one")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("replay", help="republish a recording over Zenoh")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--rate", type=positive_float, default=1.0, metavar="X",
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
    p.add_argument("--estimator", metavar="NAME", help="counterfactual estimator")
    p.add_argument("--planner", metavar="NAME", help="counterfactual planner")
    p.add_argument("--per-step", action="store_true", help="include every step in --json")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_rerun)

