"""``swarm bench``: the performance record, every figure a ratio measured in the same run.

Each benchmark returns result rows ``{"name", "value", "unit", "baseline", "ratio", "target",
"met"}``; ``--json`` prints ``{"machine": {...}, "results": [...]}``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time

import numpy as np

BENCHMARKS = {}


def benchmark(name):
    def register(fn):
        BENCHMARKS[name] = fn
        return fn

    return register


def result(name, value, unit, baseline=None, ratio=None, target="", met=None, **extra):
    row = {"name": name, "value": value, "unit": unit, "baseline": baseline, "ratio": ratio,
           "target": target, "met": met}
    row.update(extra)
    return row


def _timeit(fn, repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls (seconds)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _planner_requests(n: int, count: int, seed: int = 0):
    """Planning problems as they occur mid-mission: UAVs around a fairly known source."""
    from fusion.planners import Limits, PlanRequest

    rng = np.random.default_rng([seed, n])
    lim = Limits(416.67, math.radians(40.0), 100.0, 20000.0)
    reqs = []
    for _ in range(count):
        spread = 3000.0 + 100.0 * n
        # Lattice plus jitter: UAVs start legal (>= r_min apart), like a real swarm.
        side = math.ceil(math.sqrt(n))
        grid = np.array([[i % side, i // side] for i in range(n)], float) * (spread / side)
        pos = grid + rng.uniform(-0.2, 0.2, (n, 2)) * (spread / side) - spread / 2
        head = rng.uniform(-np.pi, np.pi, n)
        est = rng.uniform(-2000, 2000, 2)
        sd = rng.uniform(50, 1500, 2)
        reqs.append(PlanRequest(pos, head, est, np.linalg.inv(np.diag(sd ** 2)), 3.0, 10.0, 3.0,
                                lim, ids=tuple(range(1, n + 1))))
    return reqs


@benchmark("planner")
def bench_planner(quick: bool):
    from fusion.planners import _FimObjective, plan_exhaustive, plan_fim

    rows = []
    count = 3 if quick else 10
    for n in (1, 3, 10, 30, 100):
        reqs = _planner_requests(n, count)
        t_fim = np.median([_timeit(lambda r=r: plan_fim(r), 1 if quick else 3) for r in reqs])
        if n <= 3:
            t_ex = np.median([_timeit(lambda r=r: plan_exhaustive(r), 1) for r in reqs])
            ratios = [_FimObjective(r).det(plan_fim(r)) / _FimObjective(r).det(plan_exhaustive(r))
                      for r in reqs]
            worst = float(min(ratios))
            rows.append(result(f"planner_fim_vs_exhaustive_det_N{n}", worst, "ratio (worst)",
                               baseline=1.0, ratio=worst, target=">= 0.999", met=worst >= 0.999))
            rows.append(result(f"planner_fim_speedup_vs_exhaustive_N{n}", float(t_ex / t_fim),
                               "x", baseline=float(t_ex * 1e3), ratio=float(t_ex / t_fim),
                               target=">= 1000x (N=3)" if n == 3 else "",
                               met=(t_ex / t_fim >= 1000) if n == 3 else None,
                               fim_ms=float(t_fim * 1e3), exhaustive_ms=float(t_ex * 1e3)))
        rows.append(result(f"planner_fim_time_N{n}", float(t_fim * 1e3), "ms/step",
                           target="~10 ms (N=100)" if n == 100 else "",
                           met=(t_fim * 1e3 <= 15.0) if n == 100 else None))
    return rows


def machine_info() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count(), "numpy": np.__version__}


def bench_main(args) -> int:
    from swarm.errors import UsageError

    names = [n for n in BENCHMARKS if not args.only or any(n.startswith(o) for o in args.only)]
    if not names:
        raise UsageError(f"no benchmark matches {args.only} (have {', '.join(BENCHMARKS)})")
    rows = []
    for name in names:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        rows += BENCHMARKS[name](args.quick)
    out = {"machine": machine_info(), "results": rows}
    if args.json:
        print(json.dumps(out))
    _table(rows, sys.stderr if args.json else sys.stdout)
    return 0


def _table(rows, stream) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="swarm bench")
    for col in ("name", "value", "unit", "baseline", "ratio", "target", "met"):
        t.add_column(col)

    def fmt(v):
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    for r in rows:
        t.add_row(*(fmt(r[c]) for c in ("name", "value", "unit", "baseline", "ratio", "target",
                                        "met")))
    Console(file=stream, width=140).print(t)
