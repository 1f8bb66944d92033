"""``swarm``: the command line. Thin: parse, validate, call the module that does the work.

Imports are lazy so that ``swarm uav`` (many run at once) loads zenoh + numpy only.
Exit codes: 0 ok, 1 a check failed (e.g. ``rerun`` found a difference), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from swarm.errors import UsageError

ESTIMATOR_CHOICES = ("grid", "ekf")
PLANNER_CHOICES = ("fim", "straight", "circle", "random", "exhaustive")


def _int_at_least(minimum: int):
    """An argparse type: an integer >= ``minimum``, with a one-line error otherwise."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


_positive_int = _int_at_least(1)
_nonneg_int = _int_at_least(0)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (0 <= value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _add_mission(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("mission")
    g.add_argument("--scenario", metavar="FILE.toml", help="scenario file (default: the paper's)")
    g.add_argument("--uavs", type=_positive_int, metavar="N", help="number of UAVs")
    g.add_argument("--seed", type=_nonneg_int, metavar="S", help="random seed")
    g.add_argument("--steps", type=_positive_int, metavar="K", help="number of steps")
    g.add_argument("--estimator", choices=ESTIMATOR_CHOICES, default="grid",
                   help="source estimator (default: grid, a robust point-mass Bayes filter)")
    g.add_argument("--planner", choices=PLANNER_CHOICES, default="fim",
                   help="waypoint planner (default: fim, the paper's det-FIM maximisation)")


def _add_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="logs", metavar="DIR",
                   help="where recordings and reports go (default: logs/)")
    p.add_argument("--json", action="store_true",
                   help="one JSON object on stdout, human output on stderr")


def _add_zenoh(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=[],
                   help="endpoint to connect to, e.g. tcp/198.18.0.1:7447 (repeatable)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", default=[],
                   help="endpoint to listen on (repeatable)")
    g.add_argument("--zenoh-config", metavar="FILE", help="a full Zenoh JSON5 config file")


def _add_run_id(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--run-id", default=default, metavar="ID",
                   help="run id: the bus prefix swarm/<run>/ and the recording's name")


def load_scenario(args):
    """The scenario of a command: the file (or defaults) with the options applied."""
    from swarm.scenario import load, with_overrides

    sc = load(args.scenario)
    return with_overrides(sc, uavs=args.uavs, seed=args.seed, steps=args.steps)


def _human(args):
    """Where human-readable output goes: stderr under --json, else stdout."""
    return sys.stderr if getattr(args, "json", False) else sys.stdout


# -- commands --------------------------------------------------------------------------------
def cmd_sim(args) -> int:
    from swarm.mission import monte_carlo, summary
    from swarm.progress import progress_bar

    sc = load_scenario(args)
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
        out["trace"] = results[0].trace()
        if not args.trace:
            out.pop("trace")
    if args.save:
        from pathlib import Path

        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
        res = dict(out)
        if args.runs == 1:
            res["trace"] = results[0].trace()
        Path(args.save).write_text(json.dumps(res))
    if args.json:
        print(json.dumps(out))
    _print_sim_summary(out, _human(args))
    return 0


def _print_sim_summary(out: dict, stream) -> None:
    from swarm.progress import summary_table

    summary_table(out, stream)


def cmd_report(args) -> int:
    from logs.report import report_main

    return report_main(args)


def cmd_bench(args) -> int:
    from swarm.bench import bench_main

    return bench_main(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Distributed UAV swarm simulator for passive RSS localisation of a radio "
                    "source, on Eclipse Zenoh, recorded to MCAP.")
    from swarm import __version__

    parser.add_argument("--version", action="version", version=f"swarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("sim", help="the mission in one process, no Zenoh (--runs R: Monte Carlo)")
    _add_mission(p)
    _add_output(p)
    p.add_argument("--runs", type=_positive_int, default=1, metavar="R",
                   help="Monte Carlo runs (seeds seed..seed+R-1)")
    p.add_argument("--workers", type=_positive_int, metavar="W",
                   help="worker processes (default: one per core)")
    p.add_argument("--trace", action="store_true", help="add the per-step trace (single run)")
    p.add_argument("--save", metavar="FILE.json", help="also write the result (with trace) here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sim)

    p = sub.add_parser("report", help="plots (trajectories, error and RMSE curves) and a summary")
    p.add_argument("files", nargs="*", metavar="FILE",
                   help="swarm sim results (.json, from --save) or recordings (.mcap)")
    p.add_argument("--paper", action="store_true",
                   help="run and draw the paper's Fig. 3 and the error-vs-claim figure")
    p.add_argument("--runs", type=_positive_int, default=50, metavar="R",
                   help="Monte Carlo runs per planner for --paper (default 50)")
    _add_mission(p)
    _add_output(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("bench", help="the benchmark suite")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for tests)")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="run only the benchmarks whose name starts with NAME")
    p.add_argument("--png", default="logs/bench.png", metavar="FILE",
                   help="the comparisons as a figure (default logs/bench.png; '' for none)")
    p.set_defaults(func=cmd_bench)

    from swarm import services_cli

    services_cli.add_commands(sub, _add_mission, _add_output, _add_zenoh, _add_run_id)
    return parser


def main(argv: list[str] | None = None) -> int:
    from swarm.errors import SwarmError
    from swarm.scenario import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, UsageError) as exc:
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SwarmError as exc:
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a path we cannot create, read or write: the user's to fix
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
