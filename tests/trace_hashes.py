"""Per-step trace hashes of every estimator x planner (N = 1, 3, 5; exhaustive N <= 3) and of
fim at N = 10, 30, 100, 30 steps each: what "behaviour unchanged" is measured by across a
restructuring. Run it on both trees and diff the output:

    python3 tests/trace_hashes.py > after.json     (in the changed tree)
    (cd OLD && python3 /path/to/tests/trace_hashes.py) > before.json && diff before.json after.json

It runs ``python3 -m swarm sim`` in the current directory, so each tree runs its own code.
"""

import hashlib
import json
import subprocess
import sys

ESTIMATORS = ("grid", "ekf")
PLANNERS = ("fim", "straight", "circle", "random", "exhaustive", "clairvoyant")


def cases():
    for e in ESTIMATORS:
        for p in PLANNERS:
            for n in (1, 3, 5):
                if not (p == "exhaustive" and n > 3):
                    yield e, p, n
    for n in (10, 30, 100):
        yield "grid", "fim", n


def trace_hash(estimator: str, planner: str, uavs: int) -> str:
    r = subprocess.run([sys.executable, "-m", "swarm", "sim", "--uavs", str(uavs),
                        "--estimator", estimator, "--planner", planner, "--trace", "--json",
                        "--quiet", "--steps", "30"], capture_output=True, text=True)
    if r.returncode:
        return "error: " + r.stderr.strip()[-200:]
    trace = json.loads(r.stdout)["trace"]
    return hashlib.sha256(json.dumps(trace, sort_keys=True).encode()).hexdigest()[:16]


if __name__ == "__main__":
    print(json.dumps({f"{e}/{p}/{n}": trace_hash(e, p, n) for e, p, n in cases()}, indent=0))
