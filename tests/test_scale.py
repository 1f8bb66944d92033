"""Many UAV processes: forked from the zygote, a 200-UAV lockstep run is a real run (bit for
bit the simulation, nothing lost, nothing left behind); the machine's limits said up front."""

import subprocess
import uuid
from pathlib import Path

from helpers import SWARM, swarm_json, wait_gone


WIDE = str(Path(__file__).parent / "data" / "wide-swarm.toml")  # (200 UAVs need r_max > 20 km)


def test_200_forked_uav_processes_equal_sim_lose_nothing_and_leave_nothing(tmp_path):
    run_id = f"t-scale-{uuid.uuid4().hex[:8]}"
    try:
        run = swarm_json("run", "--uavs", "200", "--steps", "3", "--seed", "3", "--uav-start",
                         "fork", "--out", str(tmp_path), "--run-id", run_id, "--trace",
                         "--quiet", "--no-report", "--scenario", WIDE, timeout=600)
    finally:
        assert wait_gone(run_id, 20) == []  # the zygote and every UAV it forked
    assert run["lost"] == 0 and run["complete"]
    assert run["members"] == list(range(1, 201))
    sim = swarm_json("sim", "--uavs", "200", "--steps", "3", "--seed", "3", "--trace",
                     "--quiet", "--scenario", WIDE)
    assert run["trace"] == sim["trace"]
    check = subprocess.run([*SWARM, "check", run["mcap"]], capture_output=True, text=True,
                           timeout=300)
    assert check.returncode == 0, check.stdout[-2000:] + check.stderr[-2000:]


def test_a_swarm_too_large_for_this_machine_is_refused_naming_the_memory():
    for how, what in (("exec", "10000 UAVs as processes need about"),
                      ("fork", "10000 UAVs as forked processes need about")):
        p = subprocess.run([*SWARM, "run", "--uavs", "10000", "--uav-start", how, "--steps",
                            "2", "--scenario", WIDE], capture_output=True, text=True,
                           timeout=60)
        assert p.returncode == 2
        line = p.stderr.strip().splitlines()[-1]
        assert what in line and "GB of memory; this machine has" in line


def test_the_bench_measures_the_documented_thousand_uav_scenario():
    """swarm bench --only scale builds its layout in code; the file users are pointed to is
    the same scenario."""
    from pathlib import Path

    from swarm.bench.planning import scale_scenario
    from swarm.kernel.scenario import load

    doc = Path(__file__).resolve().parent.parent / "swarm" / "scenarios" / "swarm-1000.toml"
    assert load(doc) == scale_scenario(1000)
