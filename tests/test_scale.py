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


def test_the_memory_estimate_holds_a_large_simulation_and_lets_it_run(tmp_path):
    """The up-front estimate is measured, not feared: a 2000-UAV simulation whose swarm spans
    nearly r_max (every pair screened) runs within it, and it is not 3x what was used (the
    estimate this replaced asked 23 GB for 3000 UAVs that used 0.8 GB)."""
    import sys

    from swarm.bench.planning import scale_scenario
    from swarm.kernel.resources import memory_needed
    from swarm.kernel.scenario import to_toml, with_overrides

    sc = with_overrides(scale_scenario(2000), steps=2)
    path = tmp_path / "s.toml"
    path.write_text(to_toml(sc))
    peak = ("import resource, subprocess, sys; p = subprocess.run(sys.argv[1:]); "
            "print(p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    p = subprocess.run([sys.executable, "-c", peak, *SWARM, "sim", "--scenario", str(path),
                        "--quiet"], capture_output=True, text=True, timeout=600)
    rc, kb = map(int, p.stdout.split()[-2:])
    assert rc == 0, p.stderr[-2000:]
    need = memory_needed(sc)
    assert kb * 1024 <= need <= 3 * kb * 1024, (kb, need)


def test_the_bench_measures_the_documented_thousand_uav_scenario():
    """swarm bench --only scale builds its layout in code; the file users are pointed to is
    the same scenario."""
    from pathlib import Path

    from swarm.bench.planning import scale_scenario
    from swarm.kernel.scenario import load

    doc = Path(__file__).resolve().parent.parent / "swarm" / "scenarios" / "swarm-1000.toml"
    assert load(doc) == scale_scenario(1000)


def test_the_machine_busy_reading_counts_what_a_process_burns():
    """The scale rows' 'cores busy' comes from /proc/stat: this process's own CPU between
    two readings is in it (the processes' sum it replaced read a saturated start as 44 %)."""
    import os
    import time

    from swarm.bench.scale import busy_share, machine_cpu

    before, cpu0 = machine_cpu(), time.process_time()
    while time.process_time() - cpu0 < 0.5:
        pass
    after, burnt = machine_cpu(), time.process_time() - cpu0
    tick = os.sysconf("SC_CLK_TCK")
    assert after[0] - before[0] >= 0.9 * burnt * tick - 2  # (a tick of rounding each end)
    assert 0 < busy_share(before, after) <= 1
    assert busy_share(after, before) is None


def test_the_floor_is_n_bare_processes_measured_for_real_and_leaves_nothing(tmp_path):
    """The scale rows read the run's step and start against N bare Zenoh processes answering
    one tick a step (swarm.bench.bare_swarm): measured, every one answering every step, none
    left behind; without the floor the rows say unknown, never met."""
    from helpers import processes_with

    from swarm.bench.bare_swarm import NICE, bare_swarm
    from swarm.bench.scale import swarm_floor_rows
    from swarm.commands.zygote import UAV_NICE

    assert NICE == UAV_NICE  # (the floor's processes yield as the UAVs do)

    got = bare_swarm(30, 3, str(tmp_path))
    assert got is not None and got["n"] == 30 and got["steps"] == 3
    assert 0 < got["step_s"] < got["up_s"]
    assert processes_with("swarm.bench.bare_swarm") == []
    floor, step, start = swarm_floor_rows("N30", 30, got, 2 * got["step_s"], got["up_s"])
    assert floor["value"] == got["step_s"] and "floor" in floor["target"]
    assert step["value"] == 2.0 and step["met"] is False
    assert start["value"] == 1.0 and start["met"] is True
    unknown = swarm_floor_rows("N30", 30, None, 1.0, 1.0)
    assert all(r["value"] is None and r["met"] is not True and "unknown" in r["target"]
               for r in unknown)


def test_no_scale_figure_of_a_run_that_lost_data_is_met():
    """A fast run that lost messages meets nothing: its rows say how many, and whose."""
    from swarm.bench.core import Target, result
    from swarm.bench.scale import lost_by, mark_unwhole

    summary = {"lost": 3, "complete": True, "exit": 1,
               "loss": {"fusion": {"lost": 0}, "uav/7": {"lost": 3}}}
    rows = [result("first", 1.0, "s", target=""),
            result("step", 0.1, "s", target=Target("<=", 0.3, "", on="value"))]
    assert rows[1]["met"] is True
    mark_unwhole(rows, summary)
    assert [r["met"] for r in rows] == [False, False]
    assert all("lost 3 messages" in r["target"] for r in rows)
    assert lost_by(summary) == {"uav/7": 3}
    whole = [result("step", 0.1, "s", target=Target("<=", 0.3, "", on="value"))]
    mark_unwhole(whole, {"lost": 0, "complete": True, "exit": 0})
    assert whole[0]["met"] is True
