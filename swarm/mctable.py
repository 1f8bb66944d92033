"""The README's Monte Carlo table: ``python -m swarm.mctable --runs 200``.

Runs ``swarm sim --runs R --json`` on the paper scenario for N = 1, 2, 3 and every
planner/estimator pair, and prints a Markdown table (and the raw JSON per row to --raw).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys


def row(out: dict) -> str:
    per = out["per_step"]

    def frac(k):
        return f"{100 * per[k - 1]['frac_within_100m']:.1f}%" if k <= len(per) else "-"

    f = out["final"]
    steps = f["median_steps_to_100m"]
    return (f"| {out['uavs']} | {out['estimator']} | {out['planner']} | {frac(20)} | {frac(40)} | "
            f"{frac(60)} | {f['median_error_m']:.1f} | {f['p95_error_m']:.1f} | "
            f"{per[-1]['sqrt_trace_p_m']:.1f} | {per[-1]['nees']:.2f} | "
            f"{steps if steps is not None else 'never'} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--uavs", default="1,2,3")
    ap.add_argument("--planners", default="fim,straight,circle,random")
    ap.add_argument("--estimators", default="grid,ekf")
    ap.add_argument("--raw", help="append each JSON result to this file")
    a = ap.parse_args(argv)
    print("| N | estimator | planner | within 100 m @20 | @40 | @60 | median err @60 m | "
          "p95 err @60 m | mean sqrt(tr P) @60 m | NEES @60 | median steps to 100 m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for est in a.estimators.split(","):
        for n in a.uavs.split(","):
            for planner in a.planners.split(","):
                p = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "--runs",
                                    str(a.runs), "--uavs", n, "--planner", planner,
                                    "--estimator", est, "--json", "--quiet"],
                                   capture_output=True, text=True, check=True)
                out = json.loads(p.stdout)
                if a.raw:
                    with open(a.raw, "a") as fh:
                        fh.write(json.dumps(out) + "\n")
                print(row(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
