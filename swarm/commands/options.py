"""Argument types and option groups shared by the commands (one place, one wording)."""

from __future__ import annotations

import argparse
import math
import sys


def int_at_least(minimum: int, maximum: int | None = None):
    """An argparse type: an integer in [minimum, maximum], with a one-line error otherwise."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum}, got {value}")
        return value

    return parse


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)


def float_in(lo: float, hi: float = math.inf, lo_open: bool = False):
    """An argparse type: a finite float in [lo, hi] ((lo, hi] with ``lo_open``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or value > hi or value < lo or (lo_open and value == lo):
            bound = f"> {lo:g}" if lo_open else f">= {lo:g}"
            top = f" and <= {hi:g}" if math.isfinite(hi) else ""
            raise argparse.ArgumentTypeError(f"must be a finite number {bound}{top}, got {text}")
        return value

    return parse


positive_float = float_in(0.0, lo_open=True)
nonneg_float = float_in(0.0)


def step_list(text: str) -> tuple[int, ...]:
    """``8,14,20``: steps (>= 1)."""
    try:
        steps = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected steps like 8,14,20, got {text!r}") from None
    if any(k < 1 for k in steps):
        raise argparse.ArgumentTypeError(f"steps count from 1, got {text!r}")
    return steps


class HelpFromKinds(argparse.Action):
    """An option that stores its value, with a help made when the help is shown:
    ``help_of(kinds)``, ``kinds`` the fault kinds' registry (``swarm.runtime.faults.kinds``),
    so the text follows the kinds and building the parser imports none of them."""

    def __init__(self, option_strings, dest, help_of=None, **kwargs):
        self.help_of = help_of
        super().__init__(option_strings, dest, **kwargs)

    @property
    def help(self) -> str:
        from swarm.runtime.faults import kinds

        return self.help_of(kinds)

    @help.setter
    def help(self, value) -> None:
        pass  # (argparse sets it: ours is made when shown)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)


def add_mission(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("mission")
    g.add_argument("--scenario", metavar="FILE.toml", help="scenario file (default: the paper's)")
    g.add_argument("--uavs", type=positive_int, metavar="N", help="number of UAVs")
    g.add_argument("--seed", type=nonneg_int, metavar="S", help="random seed")
    g.add_argument("--steps", type=positive_int, metavar="K", help="number of steps")
    g.add_argument("--estimator", default="grid", metavar="NAME",
                   help="source estimator: grid (default, a robust point-mass Bayes filter), "
                        "ekf, or a plug-in (entry point name or module:Name)")
    g.add_argument("--planner", default="fim", metavar="NAME",
                   help="waypoint planner: fim (default, the paper's det-FIM maximisation), "
                        "straight, circle, random, exhaustive, or a plug-in")


def add_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs", metavar="DIR",
                   help="where recordings and reports go (default: runs/, not a source package)")
    p.add_argument("--json", action="store_true",
                   help="one JSON object on stdout, human output on stderr")


def add_zenoh(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=[],
                   help="endpoint to connect to, e.g. tcp/198.18.0.1:7447 (repeatable)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", default=[],
                   help="endpoint to listen on (repeatable)")
    g.add_argument("--zenoh-config", metavar="FILE", help="a full Zenoh JSON5 config file")


def add_run_id(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--run-id", default=default, metavar="ID",
                   help="run id: the bus prefix swarm/<run>/ and the recording's name")


def add_realtime(p: argparse.ArgumentParser) -> None:
    p.add_argument("--realtime", action="store_true", help="run on wall clocks (default: lockstep)")
    p.add_argument("--speed", type=positive_float, default=1.0, metavar="X",
                   help="real-time speed-up: a period lasts T / X seconds")


def add_fusion_loop(p: argparse.ArgumentParser) -> None:
    """Options of the fusion's loop, on ``swarm fusion`` and passed on by ``swarm run``."""
    p.add_argument("--deadline", type=positive_float, default=10.0, metavar="S",
                   help="lockstep: close a step after S s without every member's sample")
    p.add_argument("--converge-m", type=positive_float, metavar="M",
                   help="stop early once the filter's sqrt(trace P) is under M metres")
    p.add_argument("--pace", type=nonneg_float, default=0.0, metavar="S",
                   help="lockstep: at most one step per S seconds (demos, fault tests)")


def load_scenario(args):
    """The scenario of a command: the file (or defaults) with the options applied."""
    from swarm.kernel.scenario import load, with_overrides

    sc = load(args.scenario)
    return with_overrides(sc, uavs=args.uavs, seed=args.seed, steps=args.steps)


def check_plugins(args, scenario) -> None:
    """Resolve --estimator and --planner now (exit 2 on an unknown name, or a planner that
    cannot plan for this many UAVs), not in a child process later."""
    from fusion.registry import load_estimator, load_planner, make_estimator, make_planner
    from swarm.kernel.errors import UsageError

    if getattr(args, "estimator", None):
        from fusion.estimators.base import unsupported

        estimator = load_estimator(args.estimator)
        missing = unsupported(estimator, scenario)
        if missing:
            raise UsageError(f"--estimator {args.estimator} cannot estimate an unknown "
                             f"{', '.join(missing)} (the scenario's [estimator] says unknown): "
                             "give it known, or use grid or ekf")
        estimator.params_of(scenario)  # [estimator.params]: this plug-in's, in range
        make_estimator(args.estimator, scenario, scenario.run.seed)  # every method there
    if getattr(args, "planner", None):
        planner = load_planner(args.planner)
        if planner.max_uavs is not None and scenario.uavs.count > planner.max_uavs:
            raise UsageError(f"--planner {args.planner} plans for at most {planner.max_uavs} "
                             f"UAVs, not {scenario.uavs.count}")
        planner.params_of(scenario)  # [planner.params]
        make_planner(args.planner, scenario, scenario.run.seed)


def human(args):
    """Where human-readable output goes: stderr under --json, else stdout."""
    return sys.stderr if getattr(args, "json", False) else sys.stdout


def check_resources(scenario, runs: int = 1, uav_processes: str = "",
                    workers: int | None = None) -> None:
    """Refuse up front (exit 2) a job this machine cannot hold, instead of swapping for an
    hour or being killed half-way: memory for the planner and the results, a process per
    UAV for a distributed run, no more workers than cores."""
    import os

    from swarm.kernel.errors import UsageError
    from swarm.kernel.resources import MEMORY_SHARE, available_memory, memory_needed

    cores = os.cpu_count() or 1
    if workers is not None and workers > cores:
        raise UsageError(f"--workers {workers}: this machine has {cores} cores (more workers "
                         "than cores only slow each other down)")
    n = scenario.uavs.count
    need = memory_needed(scenario, runs, uav_processes)
    what = f"{n} UAVs" + (f", {runs} runs of {scenario.run.steps} steps" if runs > 1 else "")
    if uav_processes:
        what += " as forked processes" if uav_processes == "fork" else " as processes"
    have = available_memory()
    if need > MEMORY_SHARE * have:
        raise UsageError(f"{what} need about {need / 1e9:.1f} GB of memory; this machine has "
                         f"{have / 1e9:.1f} GB available")
