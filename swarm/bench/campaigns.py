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


@benchmark("mutants")
def bench_mutants(quick: bool):
    """The checker's teeth: every planted bug of ``swarm mutants`` caught within 5 seeds
    (the most seeds any needed), and the six-fault example of the testing guide shrunk to
    what its bug needs within 20 re-runs (``swarm shrink``)."""
    import tempfile

    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory() as out:
        only = ["--only", "turn-limit,biased-sensor"] if quick else []
        p = swarm_cli("mutants", "--seeds", "5", "--json", "--out", out, *only, timeout=3600)
        report = json.loads(p.stdout) if p.stdout.strip() else {"mutants": [], "score": 0.0}
        seeds = max([r["seed"] or 99 for r in report["mutants"]] or [99])
        rows = [result("mutants_caught_within_seeds", seeds, "seeds",
                       target=Target("<=", 5, " seeds", on="value"),
                       also=report["score"] == 1.0, score=report["score"],
                       mutants=len(report["mutants"]),
                       by={r["name"]: r["by"] for r in report["mutants"]})]
        sched = root / "examples" / "six-faults.toml"
        run = swarm_cli("run", "--run-id", "bench-shrink", "--out", out, "--steps", "16",
                        "--mutant", "hold-last", "--faults", str(sched), "--pace", "0.05",
                        "--quiet", "--no-report", "--json", timeout=600)
        pieces = json.loads(run.stdout)["pieces"] if run.stdout.strip() else []
        t = time.perf_counter()
        s = swarm_cli("shrink", *pieces, "--json", "--work", str(Path(out) / "w"),
                      timeout=3600)
        wall = time.perf_counter() - t
        shrunk = json.loads(s.stdout) if s.stdout.strip() else {"runs": 99, "faults": None}
    rows.append(result("shrink_six_faults_reruns", shrunk["runs"], "runs",
                       target=Target("<=", 20, " re-runs", on="value"),
                       also=shrunk.get("faults") is not None and len(shrunk["faults"]) == 1,
                       faults_left=shrunk.get("faults"), wall_s=wall))
    return rows
