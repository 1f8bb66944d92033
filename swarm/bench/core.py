"""The frame of ``swarm bench``: the registry of benchmarks, their result rows and targets,
the helpers they share (a ``swarm`` subprocess, a run's JSON summary, its step time from the
recording), and the command's main (a table, JSON, a figure).

Each benchmark returns result rows ``{"name", "value", "unit", "baseline", "ratio", "target",
"met"}``; ``--json`` prints ``{"machine": {...}, "results": [...]}``. Every figure is a ratio
or a time measured in the same bench run (machines here are noisy).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from swarm.kernel.interpreter import swarm_command

BENCHMARKS = {}


@dataclass(frozen=True)
class Target:
    """What a row must reach, as one object: the text the table shows and the test ``met``
    are made from the same numbers (``on``: which of the row's figures it is about)."""

    op: str  # "<=", ">=" or "<"
    limit: float
    unit: str = ""  # shown after the limit: "x one fusion", " ms (N=100)"
    on: str = "ratio"  # "ratio" or "value"
    holds_on: str = ""  # an absolute time: the machine it was set for (a ratio needs none)

    def __str__(self) -> str:
        return f"{self.op} {self.limit:g}{self.unit}" + (f", on {self.holds_on}"
                                                          if self.holds_on else "")

    def met(self, row: dict) -> bool | None:
        x = row.get(self.on)
        if x is None or (isinstance(x, float) and x != x):
            return False  # not measured: not met
        return {"<=": x <= self.limit, ">=": x >= self.limit, "<": x < self.limit}[self.op]


# where the absolute times of the targets hold (a slower machine misses them by its speed:
# compare a row's ratio instead, or the reference run's figures in docs/measurements.md)
REFERENCE_MACHINE = "2 x86-64 cores, 24 GB (docs/measurements.md)"


def benchmark(name):
    def register(fn):
        BENCHMARKS[name] = fn
        return fn

    return register


def plain(v):
    """numpy scalars to Python ones, so that every row is JSON."""
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def result(name, value, unit, baseline=None, ratio=None, target: Target | str = "", met=None,
           also: bool = True, **extra):
    """One row. A ``Target`` gives the row its text and its ``met`` (and ``also``: what else
    must hold, e.g. nothing lost); a plain string is a note, with ``met`` as given."""
    row = {"name": name, "value": value, "unit": unit, "baseline": baseline, "ratio": ratio,
           "target": str(target), "met": met}
    if isinstance(target, Target):
        row["met"] = bool(target.met(row) and also)
    row.update(extra)
    return {k: plain(v) for k, v in row.items()}


def stop_process(proc) -> None:
    """A helper process of a benchmark (a router, a viewer, a browser): SIGTERM, then SIGKILL
    after 10 s, reaped either way."""
    import subprocess

    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)


def stop_group(proc, wait_s: float = 10.0) -> None:
    """A helper started in its own session (``start_new_session=True``) with children of its
    own (a browser's renderers): the whole group stopped, SIGTERM then SIGKILL, and waited
    for until none is left (they write into its files until they go)."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            proc.poll()  # (reaps the leader; the rest are reparented and reaped by init)
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                proc.wait()
                return
            time.sleep(0.05)
    proc.wait()


def timeit(fn, repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls (seconds)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def machine_info() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count(), "numpy": np.__version__}


def bench_main(args) -> int:
    from swarm.kernel.errors import UsageError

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
    table(rows, sys.stderr if args.json else sys.stdout)
    if args.png:
        from swarm.bench.plot import plot_bench

        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        if plot_bench(rows, out["machine"], args.png):
            print(f"plot: {args.png}", file=sys.stderr)
    return 0


def table(rows, stream) -> None:
    from rich.table import Table

    from swarm.kernel.terminal import console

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
    console(stream, width=140).print(t)


def swarm_cli(*args, timeout=600, **kw):
    """``swarm ARGS`` in a subprocess, its output captured."""
    import subprocess

    return subprocess.run([*swarm_command(), *args], capture_output=True,
                          text=True, timeout=timeout, **kw)


def run_json(*args) -> dict:
    p = swarm_cli("run", *args, "--json", "--quiet", "--no-report")
    if p.returncode != 0:
        raise RuntimeError(f"swarm run {' '.join(args)} failed: {p.stderr[-500:]}")
    return json.loads(p.stdout)


def as_recording(source):
    """``source`` read (a path), or as it is (a recording already read): the scale bench
    takes three figures from each 1000-UAV recording and reads it once."""
    from logs.reader import Recording, read_recording

    return source if isinstance(source, Recording) else read_recording(source)


def fusion_step_from_recording(path) -> float:
    """Median over steps of the time from a step's last sample to its estimate, each by its
    sender's clock (``t_wall``: the UAV's as it sent the sample, the fusion's as it published
    the estimate; one machine, one clock): the fusion's own part of a lockstep step (the last
    sample's way to it, gate, estimator update, plan, the waypoints, and its wait for a CPU).
    Not the recorder's receive times: those carry the recorder's own lag
    (``recorder_lag_from_recording``)."""
    rec = as_recording(path)
    last: dict[int, float] = {}
    for m in rec.by_topic("/rss"):
        d = json.loads(m.data)
        last[d["step"]] = max(last.get(d["step"], 0.0), d["t_wall"])
    est = {}
    for m in rec.by_topic("/fusion/estimate"):
        d = json.loads(m.data)
        est.setdefault(d["step"], d["t_wall"])
    took = [est[k] - last[k] for k in last if k in est and k >= 2]
    return float(np.median(took)) if took else float("nan")


def recorder_lag_from_recording(path) -> tuple[float, float]:
    """(median, p95) of how long after its sender stamped it (``t_wall``) each sample and
    estimate reached the recorder (``log_time``), in seconds."""
    rec = as_recording(path)
    lag = [m.log_time / 1e9 - json.loads(m.data)["t_wall"]
           for m in rec.by_topic("/rss") + rec.by_topic("/fusion/estimate")]
    if not lag:
        return float("nan"), float("nan")
    return float(np.median(lag)), float(np.percentile(lag, 95))


def step_time_from_recording(path) -> float:
    rec = as_recording(path)
    t = {}
    for m in rec.by_topic("/fusion/estimate"):
        d = json.loads(m.data)
        t[d["step"]] = m.log_time
    steps = sorted(k for k in t if k >= 1)
    return (t[steps[-1]] - t[steps[0]]) / 1e9 / (steps[-1] - steps[0])


def uav_inbound_from_recording(path) -> tuple[float, float]:
    """(bytes a UAV received a step: its waypoints and ticks over the UAVs and the steps,
    the median estimate's bytes: what each UAV received a step when it ticked on it)."""
    rec = as_recording(path)
    own = [m for m in rec.messages if m.topic.endswith(("/waypoint", "/tick"))]
    uavs = {m.topic.rsplit("/", 2)[1] for m in own}
    est = [len(m.data) for m in rec.by_topic("/fusion/estimate")]
    steps = {json.loads(m.data)["step"] for m in rec.by_topic("/fusion/estimate")}
    if not own or not est:
        return float("nan"), float("nan")
    return (sum(len(m.data) for m in own) / (len(uavs) * max(len(steps), 1)),
            float(np.median(est)))
