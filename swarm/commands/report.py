"""``swarm report``: figures and a summary of sim results and recordings, or the paper's
Fig. 3 (``--paper``, which runs the missions itself)."""

from __future__ import annotations

import json
from pathlib import Path

from swarm.commands.options import (add_mission, add_output, check_plugins, human,
                                    load_scenario, positive_int)
from swarm.kernel.errors import UsageError

PAPER_PLANNERS = ("fim", "straight", "circle", "random")


def paper(args) -> int:
    from logs.report import claim_figure, paper_figure
    from swarm.commands.progress import progress_bar
    from swarm.kernel.scenario import with_overrides
    from swarm.sim.mission import run_mission
    from swarm.sim.montecarlo import monte_carlo, summary

    sc = load_scenario(args)
    check_plugins(args, sc)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    singles = []
    for n in (1, 2, 3):
        r = run_mission(with_overrides(sc, uavs=n), args.estimator, args.planner)
        singles.append({"uavs": n, "truth": r.truth.tolist(), "trace": r.trace()})
    fig3 = paper_figure(singles, out / "fig3_paper.png")
    summaries = []
    total = len(PAPER_PLANNERS) * args.runs
    with progress_bar("Monte Carlo per planner", total=total) as advance:
        for i, planner in enumerate(PAPER_PLANNERS):
            res = monte_carlo(sc, args.estimator, planner, args.runs,
                              progress=lambda d, i=i: advance(i * args.runs + d, planner))
            summaries.append(summary(sc, args.estimator, planner, res, 0.0))
    fig_claim = claim_figure(summaries, out / "error_vs_claim.png")
    stream = human(args)
    for s in summaries:
        f = s["final"]
        print(f"{s['planner']:>8}: final median error {f['median_error_m']:.1f} m, "
              f"{100 * f['frac_within_100m']:.1f}% within 100 m, median steps to 100 m "
              f"{f['median_steps_to_100m']}", file=stream)
    print(f"wrote {fig3} and {fig_claim}", file=stream)
    if args.json:
        print(json.dumps({"figures": [str(fig3), str(fig_claim)], "summaries": summaries}))
    return 0


def cmd_report(args) -> int:
    """Exit 0 when every figure was drawn from a complete file; 1 when a recording is cut
    or damaged (the figures show what could be read, and the line says what is missing)."""
    import sys

    from logs.info import describe, state_line
    from logs.reader import read_recording
    from logs.report import report_sim_result
    from logs.run_report import report_recording

    if args.paper:
        return paper(args)
    if not args.files:
        raise UsageError("give FILE(s) to report on, or --paper")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    made, incomplete = [], []
    for name in args.files:
        path = Path(name)
        if not path.exists():
            raise UsageError(f"{path}: no such file")
        if path.suffix == ".mcap":
            rec = read_recording(path)
            made += report_recording(rec, out, json_mode=args.json)
            if not rec.complete:
                incomplete.append(f"{path}: {state_line(describe(rec))}")
        else:
            made += report_sim_result(path, out)
    stream = human(args)
    for p in made:
        print(f"wrote {p}", file=stream)
    if args.json:
        print(json.dumps({"figures": [str(p) for p in made], "incomplete": incomplete}))
    if incomplete:
        print(f"{incomplete[0]} (the figures show what could be read)", file=sys.stderr)
        return 1
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("report", help="plots (trajectories, error and RMSE curves) and a summary")
    p.add_argument("files", nargs="*", metavar="FILE",
                   help="swarm sim results (.json, from --save) or recordings (.mcap)")
    p.add_argument("--paper", action="store_true",
                   help="run and draw the paper's Fig. 3 and the error-vs-claim figure")
    p.add_argument("--runs", type=positive_int, default=50, metavar="R",
                   help="Monte Carlo runs per planner for --paper (default 50)")
    add_mission(p)
    add_output(p)
    p.set_defaults(func=cmd_report)
