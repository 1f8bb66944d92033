"""Campaigns from the command line: a sweep on the local Dask cluster against the same
``swarm sim`` runs one after another, and chaos runs per minute (with ``--replay-check``)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from swarm.bench.core import Target, benchmark, result, swarm_cli


@benchmark("sweep")
def bench_sweep(quick: bool):
    """A 4-cell x 100-run sweep on the local cluster vs the same four `swarm sim` commands one
    after another (each on every core), end to end from the command line."""
    import tempfile

    runs, steps = (20, 20) if quick else (100, 60)
    cells = [(n, p) for n in (1, 2) for p in ("fim", "straight")]
    with tempfile.TemporaryDirectory() as out:
        f = Path(out) / "sweep.toml"
        f.write_text(f"[sweep]\nruns = {runs}\nsteps = {steps}\nseed = 0\n[grid]\n"
                     f"uavs = [1, 2]\nplanner = [\"fim\", \"straight\"]\n")
        t = time.perf_counter()
        for n, planner in cells:
            p = swarm_cli("sim", "--runs", str(runs), "--steps", str(steps), "--uavs", str(n),
                       "--planner", planner, "--quiet", "--json")
            assert p.returncode == 0, p.stderr[-500:]
        t_sims = time.perf_counter() - t
        t = time.perf_counter()
        p = swarm_cli("sweep", str(f), "--out", str(Path(out) / "s"), "--quiet", "--json")
        t_sweep = time.perf_counter() - t
        ok = p.returncode == 0
    return [result("sweep_vs_sims_4x100", t_sweep, "s", baseline=t_sims,
                   ratio=t_sweep / t_sims, target=Target("<=", 1.1, "x (4 sims one after another)"),
                   also=ok, runs=runs, steps=steps, cells=4)]


@benchmark("chaos")
def bench_chaos(quick: bool):
    """Chaos runs per minute: `swarm chaos` (N = 3, 40 steps), each run real and checked;
    and with ``--replay-check`` over the reproducible kinds (every seed run twice and the
    two histories compared step by step), in the same bench run."""
    import tempfile

    runs, steps = (1, 20) if quick else (3, 40)
    reproducible = "kill,stop,pause,partition,inject,drop,duplicate,reorder,late"
    rows = []
    for label, extra in (("chaos_runs_per_minute", []),
                         ("chaos_replay_check_runs_per_minute",
                          ["--replay-check", "--kinds", reproducible])):
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            p = swarm_cli("chaos", "--seed", "0", "--runs", str(runs), "--steps", str(steps),
                       "--out", out, "--json", "--quiet", *extra, timeout=3600)
            wall = time.perf_counter() - t
            summary = json.loads(p.stdout) if p.stdout.strip() else {"ok": False, "runs": []}
        identical = sum(r.get("replay") == "identical" for r in summary["runs"])
        rows.append(result(label, 60.0 * runs / wall, "runs/min", target="(N=3, 40 steps)",
                           met=None if not extra else identical == runs,
                           passed=sum(r["ok"] for r in summary["runs"]), runs=runs,
                           steps=steps, kinds=summary.get("kinds"),
                           all_passed=bool(summary["ok"]),
                           **({"identical_pairs": identical} if extra else {})))
    return rows
