"""``swarm sim``: the mission in one process, no Zenoh; ``--runs R`` for Monte Carlo."""

from __future__ import annotations

import json
import time

from swarm.commands.options import (add_mission, add_output, check_plugins, check_resources,
                                    human, load_scenario, positive_int)
from swarm.kernel.errors import UsageError


def cmd_sim(args) -> int:
    from swarm.commands.progress import progress_bar, summary_table
    from swarm.sim.montecarlo import monte_carlo, summary

    sc = load_scenario(args)
    check_plugins(args, sc)
    check_resources(sc, runs=args.runs, workers=args.workers)
    if args.trace and args.runs != 1:
        raise UsageError("--trace needs a single run (--runs 1)")
    t0 = time.perf_counter()
    label = f"sim N={sc.uavs.count} {args.estimator}/{args.planner}"
    with progress_bar(label, total=args.runs, enabled=not args.quiet) as advance:
        results = monte_carlo(sc, args.estimator, args.planner, args.runs,
                              workers=args.workers, progress=advance,
                              keep_positions=args.trace or args.runs == 1)
    out = summary(sc, args.estimator, args.planner, results, time.perf_counter() - t0)
    if args.runs == 1:
        out["truth"] = [float(v) for v in results[0].truth]
        if args.trace:
            out["trace"] = results[0].trace()
    if args.save:
        from pathlib import Path

        from swarm.kernel.files import write_atomic

        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
        res = dict(out)
        if args.runs == 1:
            res["trace"] = results[0].trace()
        write_atomic(args.save, json.dumps(res))
    if args.json:
        print(json.dumps(out))
    summary_table(out, human(args))
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("sim", help="the mission in one process, no Zenoh (--runs R: Monte Carlo)")
    add_mission(p)
    add_output(p)
    p.add_argument("--runs", type=positive_int, default=1, metavar="R",
                   help="Monte Carlo runs (seeds seed..seed+R-1)")
    p.add_argument("--workers", type=positive_int, metavar="W",
                   help="Monte Carlo workers: threads for the batched grid + fim case, "
                        "processes otherwise (default: one per core)")
    p.add_argument("--trace", action="store_true", help="add the per-step trace (single run)")
    p.add_argument("--save", metavar="FILE.json", help="also write the result (with trace) here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sim)
