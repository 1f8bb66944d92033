"""Load: 50 UAV processes on this machine complete a lockstep run with nothing lost."""

import uuid

from helpers import swarm_json, wait_gone


def test_fifty_uav_processes_lockstep_nothing_lost(tmp_path, fault_report):
    run_id = f"t-load-{uuid.uuid4().hex[:8]}"
    try:
        s = swarm_json("run", "--uavs", "50", "--steps", "6", "--out", str(tmp_path),
                       "--run-id", run_id, "--quiet", "--no-report", "--trace", timeout=600)
    finally:
        assert wait_gone(run_id, 20) == []
    assert s["members"] == list(range(1, 51))
    assert s["lost"] == 0 and s["complete"]
    assert all(len(t["uavs"]) == 50 for t in s["trace"])
    sim = swarm_json("sim", "--uavs", "50", "--steps", "6", "--trace", "--quiet")
    assert s["trace"] == sim["trace"]
    from fault.conftest import delivery
    from logs.reader import read_recording

    fault_report(fault="load: 50 UAV processes", injected=50, survived=True,
                 **delivery(read_recording(s["mcap"])), detect_s="", recover_s="")
