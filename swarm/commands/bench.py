"""``swarm bench``: the benchmark suite (``swarm.bench``: one module per area, each row's
target one object that gives its text and its ``met``)."""

from __future__ import annotations

BENCH_MODULES = ("planning", "runtime", "recording", "viewer", "campaigns", "distributed", "scale")


def cmd_bench(args) -> int:
    import importlib

    from swarm.bench.core import bench_main

    for name in BENCH_MODULES:  # each registers its benchmarks
        importlib.import_module(f"swarm.bench.{name}")
    return bench_main(args)


def add_parsers(sub) -> None:
    p = sub.add_parser("bench", help="the benchmark suite")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for tests)")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="run only the benchmarks whose name starts with NAME")
    p.add_argument("--png", default="runs/bench.png", metavar="FILE",
                   help="the comparisons as a figure (default runs/bench.png; '' for none)")
    p.set_defaults(func=cmd_bench)
