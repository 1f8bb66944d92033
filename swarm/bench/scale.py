"""``swarm bench --only scale``: the swarm's size against this machine. For N UAV processes
in lockstep: the first fused step, the mean step time, each UAV process's and the whole
run's memory (PSS, from ``/proc/PID/smaps_rollup``, sampled while it runs), nothing lost;
and one plan of the det-FIM planner at that N in process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from swarm.bench.core import Target, benchmark, result, step_time_from_recording, timeit
from swarm.bench.planning import planner_requests
from swarm.bench.runtime import rss_pss_mb, run_processes


def measured_run(n: int, steps: int, out: str) -> dict:
    """A lockstep run of ``n`` UAVs: its summary, with the largest total PSS seen while it
    ran (sampled every 0.3 s: the UAVs are up long before the first step) and each UAV's
    PSS at that moment."""
    run_id = f"bench-scale-{n}-{os.urandom(2).hex()}"
    result_path = os.path.join(out, f"{run_id}.json")  # a file, not a pipe: the summary of
    with open(result_path, "w") as sink:  # hundreds of UAVs fills a pipe nobody reads yet
        p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", "--uavs", str(n),
                              "--steps", str(steps), "--out", out, "--run-id",
                              run_id, "--json", "--quiet", "--no-report"],
                             stdout=sink, stderr=subprocess.DEVNULL)
    best: dict = {"total": 0.0, "uav": []}
    while p.poll() is None:
        procs = run_processes(run_id)
        pss = {pid: rss_pss_mb(pid)[1] for pid in procs}
        total = sum(pss.values())
        if total > best["total"]:
            best = {"total": total, "uav": [v for pid, v in pss.items() if procs[pid] == "uav"],
                    "processes": len(procs)}
        time.sleep(0.3)  # memory, not timing, is measured here
    with open(result_path) as fh:
        summary = json.loads(fh.read() or "{}")
    if not summary:  # (a run that lost data still has one: its row says what was lost)
        raise RuntimeError(f"swarm run --uavs {n} failed (exit {p.returncode})")
    return {**summary, "pss": best, "exit": p.returncode}


@benchmark("scale")
def bench_scale(quick: bool):
    from fusion.planners.fim_planner import plan_fim

    rows = []
    with tempfile.TemporaryDirectory() as out:
        for n in ((10, 100) if quick else (10, 100, 300)):
            s = measured_run(n, 8, out)
            uav = s["pss"]["uav"]
            per_uav = sum(uav) / len(uav) if uav else None
            rows.append(result(f"scale_first_step_N{n}", s["first_step_s"], "s",
                               target=Target("<=", 60, " s (N=1000)", on="value")
                               if n >= 300 else "", lost=s["lost"], complete=s["complete"],
                               exit=s["exit"]))
            rows.append(result(f"scale_step_time_N{n}", step_time_from_recording(s["mcap"]),
                               "s/step",
                               target=Target("<=", 2, " s (N=1000)", on="value")
                               if n >= 300 else ""))
            rows.append(result(f"scale_pss_per_uav_N{n}", per_uav, "MB",
                               target=Target("<=", 12, " MB (N=1000)", on="value"),
                               total_pss_mb=s["pss"]["total"],
                               processes=s["pss"].get("processes")))
            req = planner_requests(n, 1)[0]
            took = timeit(lambda: plan_fim(req), 1 if n > 100 else 3)
            rows.append(result(f"scale_plan_time_N{n}", took * 1e3,
                               "ms/plan", target=Target("<=", 10, " ms (N=100)", on="value")
                               if n == 100 else ""))
    return rows
