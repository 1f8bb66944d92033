"""The README's Monte Carlo tables: ``python -m swarm.mctable --runs 200``.

Runs ``swarm sim --runs R --json`` for every row and prints a Markdown table (the raw JSON of
each row goes to --raw). Suites:
- ``paper`` (default): the paper scenario, N = 1, 2, 3, every planner/estimator pair;
- ``emitters``: real emitters (swarm/scenarios/): Pt unknown, Pt and lambda unknown, a
  mismatched lambda (assumed and estimated), and the ``clairvoyant`` bound (which uses the
  true source: a reference, not a planner).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from swarm.kernel.interpreter import swarm_command

SCENARIOS = Path(__file__).resolve().parent / "scenarios"  # packaged (package-data)
PAPER = "the paper (Pt, lambda known)"
EMITTER_ROWS = [  # (label, scenario file or None, N, estimator, planner)
    *[(PAPER, None, n, "grid", p) for p in ("fim", "clairvoyant") for n in (1, 2, 3)],
    *[("Pt unknown (prior centre 6 dB off)", "pt-unknown.toml", n, "grid", p)
      for p in ("fim", "clairvoyant") for n in (1, 2, 3)],
    ("Pt unknown (prior centre 6 dB off)", "pt-unknown.toml", 3, "ekf", "fim"),
    ("Pt and lambda unknown", "pt-lambda-unknown.toml", 3, "grid", "fim"),
    ("Pt and lambda unknown", "pt-lambda-unknown.toml", 3, "ekf", "fim"),
    ("mismatch: lambda 3.4, assumed 3", "mismatch-lambda.toml", 3, "grid", "fim"),
    ("mismatch: lambda 3.4, estimated", "mismatch-lambda-unknown.toml", 3, "grid", "fim"),
]


def frac(per, k):
    return f"{100 * per[k - 1]['frac_within_100m']:.1f}%" if k <= len(per) else "-"


def row(out: dict) -> str:
    per = out["per_step"]
    f = out["final"]
    steps = f["median_steps_to_100m"]
    return (f"| {out['uavs']} | {out['estimator']} | {out['planner']} | {frac(per, 20)} | "
            f"{frac(per, 40)} | {frac(per, 60)} | {f['median_error_m']:.1f} | "
            f"{f['p95_error_m']:.1f} | {per[-1]['sqrt_trace_p_m']:.1f} | "
            f"{per[-1]['nees']:.2f} | {steps if steps is not None else 'never'} |")


def nuisance_cell(out: dict) -> str:
    parts = []
    for name, v in out.get("nuisance", {}).items():
        short = "Pt" if name == "pt_dbm" else "λ"
        parts.append(f"{short} {v['true']:g}: err {v['median_abs_error']:.3g}, sd "
                     f"{v['mean_sd']:.3g}")
    return "; ".join(parts) or "-"


def sim(runs: int, n, planner: str, estimator: str, scenario=None) -> dict:
    cmd = [*swarm_command(), "sim", "--runs", str(runs), "--uavs", str(n),
           "--planner", planner, "--estimator", estimator, "--json", "--quiet"]
    if scenario:
        cmd += ["--scenario", str(SCENARIOS / scenario)]
    p = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(p.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--suite", choices=("paper", "emitters"), default="paper")
    ap.add_argument("--uavs", default="1,2,3")
    ap.add_argument("--planners", default="fim,straight,circle,random")
    ap.add_argument("--estimators", default="grid,ekf")
    ap.add_argument("--raw", help="append each JSON result to this file")
    a = ap.parse_args(argv)

    def keep(out, label=None):
        if a.raw:
            with open(a.raw, "a") as fh:
                fh.write(json.dumps(dict(out, label=label)) + "\n")

    header = ("| N | estimator | planner | within 100 m @20 | @40 | @60 | median err @60 m | "
              "p95 err @60 m | mean sqrt(tr P) @60 m | NEES @60 | median steps to 100 m |")
    if a.suite == "emitters":
        from fusion.registry import load_planner

        print("| case | " + header[2:] + " channel parameters @60 (median error, mean sd) |")
        print("|---" * 13 + "|")
        for label, scenario, n, est, planner in EMITTER_ROWS:
            out = sim(a.runs, n, planner, est, scenario)
            keep(out, label)
            tag = " (uses the truth)" if load_planner(planner).uses_truth else ""
            print(f"| {label} " + row(out).replace(f"| {planner} |", f"| {planner}{tag} |")
                  + f" {nuisance_cell(out)} |", flush=True)
        return 0
    print(header)
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for est in a.estimators.split(","):
        for n in a.uavs.split(","):
            for planner in a.planners.split(","):
                out = sim(a.runs, n, planner, est)
                keep(out)
                print(row(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
