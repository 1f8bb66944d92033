"""``swarm info``, ``swarm replay``, ``swarm rerun``: what is in a recording, put it back on
the bus, re-fuse it offline. The work is in ``logs``; here are the arguments and the output."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from swarm.commands.options import add_zenoh, float_in, human, nonneg_float
from swarm.kernel.errors import UsageError


def _writable_target(target: str, sources, overwrite: bool) -> Path:
    """--repair/--merge OUT: never one of the inputs, never an existing file unless asked."""
    out = Path(target)
    if any(out.resolve() == Path(f).resolve() for f in sources):
        raise UsageError(f"{target}: is one of the input files (write the copy elsewhere)")
    if out.exists() and not overwrite:
        raise UsageError(f"{target} exists: refusing to overwrite it (--overwrite replaces it)")
    return out


def cmd_info(args) -> int:
    from logs.history import run_ids
    from logs.info import describe, print_description, state_line, write_recording
    from logs.reader import read_recording

    recs = [read_recording(f) for f in args.files]
    descs = [describe(r) for r in recs]
    stream = human(args)
    out = {"files": descs}
    if args.repair:
        if len(recs) != 1:
            raise UsageError("--repair takes exactly one FILE (use --merge for several)")
        target = _writable_target(args.repair, args.files, args.overwrite)
        n = write_recording(recs, target, overwrite=args.overwrite)
        out["repaired"] = {"path": args.repair, "messages": n}
        print(f"wrote {args.repair}: {n} messages, finished file", file=stream)
    if args.merge:
        runs = [run_ids(r) for r in recs]
        if len({frozenset(r) for r in runs}) > 1:
            listed = ", ".join(f"{f} is run {'/'.join(sorted(r)) or '?'}"
                               for f, r in zip(args.files, runs))
            raise UsageError(f"not pieces of one run: {listed}")
        target = _writable_target(args.merge, args.files, args.overwrite)
        n = write_recording(recs, target, overwrite=args.overwrite)
        out["merged"] = {"path": args.merge, "messages": n}
        print(f"wrote {args.merge}: {n} messages from {len(recs)} files", file=stream)
    for d in descs:
        print_description(d, stream)
    if args.json:
        print(json.dumps(out, default=list))
    bad = [(f, d) for f, d in zip(args.files, descs) if not d["complete"]]
    if bad and not (args.repair or args.merge):
        # a cut or damaged file is not a good one, whatever could be salvaged from it
        print(f"{bad[0][0]}: {state_line(bad[0][1])}", file=sys.stderr)
        return 1
    return 0


def cmd_replay(args) -> int:
    from logs.reader import read_recording
    from logs.replay import replay, select
    from swarm.kernel.bus import StopFlag, config_from_args, flush, open_session
    from swarm.kernel.keys import Keys
    from swarm.kernel.messages import check_run_id

    if args.run_id is not None:
        check_run_id(args.run_id)  # a wildcard here would publish into every run
    if args.start is not None and args.end is not None and args.end < args.start:
        raise UsageError("--end must not be before --start")
    t_read = time.perf_counter()
    rec = read_recording(args.file)
    stream = human(args)
    if not rec.complete:
        from logs.info import describe, state_line

        print(f"{args.file}: {state_line(describe(rec))}; replaying what was read",
              file=stream)
    sel = select(rec.messages, args.topics, args.exclude, args.start, args.end)
    if sel.skipped:
        print(f"not replayed: {sel.summary()}", file=stream)
    config = config_from_args(args)
    stop = StopFlag()
    session = open_session(config)
    viewer = None
    try:
        if args.view:
            viewer = replay_viewer(args, rec, stream)
        time.sleep(args.warmup)  # let subscriptions reach us before the first message
        res = replay(session, sel.messages, args.rate, args.max, args.loop, args.run_id, stop)
        # a recorder listening gets every message before we close (any run's, or none's)
        res["recorders_flushed"] = flush(session, Keys.every_recorder_flush())
    finally:
        session.close()
        if viewer is not None:
            viewer.shutdown()
    res["selected"] = len(sel.messages)
    res["skipped"] = dict(sel.skipped)
    res["read_s"] = time.perf_counter() - t_read - res["wall_s"] - args.warmup
    print(f"replayed {res['published']} of {len(rec.messages)} messages in {res['wall_s']:.2f} s"
          f" ({res['messages_per_s'] or 0:.0f} msg/s)", file=stream)
    if args.json:
        print(json.dumps(res))
    return stop.exit_code


def replay_viewer(args, rec, stream):
    """A viewer following the run being replayed (its remapped id with --run-id)."""
    from logs.history import run_ids
    from swarm.commands.view import check_view_ports, start_viewer
    from swarm.runtime.launcher import Launcher

    check_view_ports(args)
    ids = sorted(run_ids(rec))
    run_id = args.run_id or (ids[0] if ids else None)
    if run_id is None:
        raise UsageError(f"{args.file}: no run to view in it")
    import tempfile

    log = Path(tempfile.mkstemp(prefix="swarm-view-", suffix=".log")[1])
    launcher = Launcher(run_id, None, log, list(args.connect), args.zenoh_config)
    start_viewer(launcher, run_id, args, lambda text: print(text, file=stream, flush=True))
    return launcher


def cmd_rerun(args) -> int:
    from logs.reader import read_recording
    from logs.rerun import rerun

    rec = read_recording(args.file)
    res = rerun(rec, args.estimator, args.planner)
    stream = human(args)
    if not rec.complete:
        from logs.info import describe, state_line

        print(f"note: {args.file}: {state_line(describe(rec))}; re-ran what was read",
              file=stream)
    if res["skipped"]["count"]:
        print(f"note: {res['skipped']['count']} recorded messages are not the run's "
              f"(first: {res['skipped']['first'][0]})", file=stream)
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
        c = res["compared"]
        gaps = (f"; {c['waypoints_not_recorded']} planned waypoints are not in the recording"
                if c["waypoints_not_recorded"] else "")
        print(f"identical: {c['estimates']} estimates and {c['waypoints']} waypoints "
              f"re-computed bit for bit{gaps}", file=stream)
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
    if code == 0 and rec.damaged:  # what was compared matched, but not everything was there
        print(f"{args.file} is damaged ({rec.problem}): what could be read matches, the rest "
              "could not be checked", file=sys.stderr)
        return 1
    return code


def add_parsers(sub) -> None:
    p = sub.add_parser("info", help="what is in a recording (also a truncated one)")
    p.add_argument("files", nargs="+", metavar="FILE", help="MCAP file(s)")
    p.add_argument("--repair", metavar="OUT.mcap",
                   help="write a finished copy of what was salvaged")
    p.add_argument("--merge", metavar="OUT.mcap", help="merge the pieces of one run into one")
    p.add_argument("--overwrite", action="store_true", help="replace OUT.mcap if it exists")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("replay", help="republish a recording over Zenoh")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--rate", type=float_in(1e-3, 1e6), default=1.0, metavar="X",
                   help="time scale (2 = twice as fast; 0.001 to 1e6)")
    p.add_argument("--max", action="store_true", help="as fast as possible")
    p.add_argument("--loop", action="store_true", help="start again at the end (until Ctrl-C)")
    p.add_argument("--topics", action="append", default=[], metavar="GLOB",
                   help="replay only keys matching (repeatable), e.g. 'swarm/*/uav/*/rss'")
    p.add_argument("--exclude", action="append", default=[], metavar="GLOB",
                   help="skip keys matching (repeatable)")
    p.add_argument("--start", type=nonneg_float, metavar="S",
                   help="offset (s) from the first message")
    p.add_argument("--end", type=nonneg_float, metavar="S", help="offset (s) to stop at")
    p.add_argument("--run-id", metavar="ID", help="remap swarm/<recorded run>/ to swarm/<ID>/")
    p.add_argument("--warmup", type=float_in(0.0, 60.0), default=0.5, metavar="S",
                   help="wait S s after connecting before the first message (0 to 60)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_zenoh(p)
    from swarm.commands.view import add_view_options

    add_view_options(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("rerun", help="re-fuse the recorded RSS offline and compare")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--estimator", metavar="NAME", help="counterfactual estimator")
    p.add_argument("--planner", metavar="NAME", help="counterfactual planner")
    p.add_argument("--per-step", action="store_true", help="include every step in --json")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_rerun)

