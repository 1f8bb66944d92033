"""Process faults: kill, pause and restart services mid-run; check the record afterwards."""

import json
import os
import signal
import subprocess
import time
import uuid

from fault.conftest import delivery
from helpers import SWARM, processes_with, reap, swarm_json
from logs.reader import read_pieces, read_recording


def _first_after(rec, suffix, t_wall, pred=lambda d: True):
    """Receive time (s) of the first message on ``suffix`` logged after ``t_wall``."""
    for m in sorted(rec.by_topic(suffix), key=lambda m: m.log_time):
        if m.log_time / 1e9 > t_wall and pred(json.loads(m.data)):
            return m.log_time / 1e9
    return None


def _role_pids(run_id: str, needle: bytes) -> list[int]:
    out = []
    for pid in processes_with(run_id):
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ")
        except OSError:
            continue
        if needle in cmd:
            out.append(pid)
    return out


def _wait_step(mcap, step, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            rec = read_recording(mcap)
            steps = [json.loads(m.data).get("step", 0) for m in rec.by_topic("/fusion/estimate")]
            if steps and max(steps) >= step:
                return
        except Exception:
            pass
        time.sleep(0.2)
    raise TimeoutError(f"step {step} not reached")


def _run(tmp_path, run_id, steps, *extra):
    return subprocess.Popen([*SWARM, "run", "--steps", str(steps), "--out", str(tmp_path),
                             "--run-id", run_id, "--json", "--trace", "--quiet", "--no-report",
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_fusion_killed_and_restarted_resumes_with_the_same_final_estimate(tmp_path,
                                                                          fault_report):
    run_id = f"t-fres-{uuid.uuid4().hex[:8]}"
    steps = 40
    p = _run(tmp_path, run_id, steps, "--pace", "0.1")
    try:
        _wait_step(tmp_path / f"{run_id}.mcap", 12)
        (pid,) = _role_pids(run_id, b" fusion ")
        t_kill = time.time()
        os.kill(pid, signal.SIGKILL)
        out, err = p.communicate(timeout=180)
    finally:
        left = reap(p, run_id)
    assert left == []
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    clean = swarm_json("sim", "--steps", str(steps), "--trace", "--quiet")
    assert s["trace"][-1] == clean["trace"][-1]  # the final estimate, bit for bit
    assert s["trace"] == clean["trace"]  # and every step on the way
    kinds = [e["kind"] for e in s["events"]]
    assert "resume" in kinds and "fault" in kinds
    rec = read_pieces(s["pieces"])
    detect = _first_after(rec, "/event", t_kill, lambda d: d["kind"] == "fault")
    back = _first_after(rec, "/fusion/estimate", t_kill)
    fault_report(fault="fusion SIGKILL + resume", injected=1, survived=True, **delivery(rec),
                 detect_s=detect - t_kill, recover_s=back - t_kill)


def test_paused_uav_is_slow_not_dead(tmp_path, fault_report):
    run_id = f"t-stop-{uuid.uuid4().hex[:8]}"
    steps = 40  # paced so that the run is still going well after step 8 shows in the file
    p = _run(tmp_path, run_id, steps, "--pace", "0.2", "--deadline", "30")
    try:
        _wait_step(tmp_path / f"{run_id}.mcap", 8)
        (pid,) = _role_pids(run_id, b"--id 2 ")
        os.kill(pid, signal.SIGSTOP)
        time.sleep(3.0)  # well under the 10 s lease: the token stays, the step waits
        t_cont = time.time()
        os.kill(pid, signal.SIGCONT)
        out, err = p.communicate(timeout=180)
    finally:
        reap(p, run_id)
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    kinds = [e["kind"] for e in s["events"]]
    assert "leave" not in kinds
    clean = swarm_json("sim", "--steps", str(steps), "--trace", "--quiet")
    assert s["trace"] == clean["trace"]  # a slow UAV changes timing, not results
    assert s["lost"] == 0
    rec = read_recording(s["mcap"])
    back = _first_after(rec, "/fusion/estimate", t_cont)
    fault_report(fault="uav SIGSTOP 3 s/SIGCONT", injected=1, survived=True, **delivery(rec),
                 detect_s="slow, no leave", recover_s=back - t_cont)


def test_recorder_killed_run_goes_on_in_a_new_piece_and_info_merges(tmp_path, fault_report):
    run_id = f"t-rrec-{uuid.uuid4().hex[:8]}"
    steps = 60  # (the recorder flushes once a second: seconds of run left after step 15)
    p = _run(tmp_path, run_id, steps, "--pace", "0.1")
    try:
        _wait_step(tmp_path / f"{run_id}.mcap", 15)
        (pid,) = _role_pids(run_id, b" record ")
        t_kill = time.time()
        os.kill(pid, signal.SIGKILL)
        out, err = p.communicate(timeout=180)
    finally:
        reap(p, run_id)
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    assert len(s["pieces"]) == 2
    first, second = (read_recording(x) for x in s["pieces"])
    assert not first.complete and second.complete
    steps_of = lambda r: {json.loads(m.data)["step"] for m in r.by_topic("/fusion/estimate")}
    assert max(steps_of(first)) >= 10 and steps in steps_of(second)
    assert second.by_topic("/truth")  # each piece carries the truth
    merged = tmp_path / "merged.mcap"
    q = subprocess.run([*SWARM, "info", *s["pieces"], "--merge", str(merged), "--json"],
                       capture_output=True, text=True, timeout=60)
    assert q.returncode == 0, q.stderr
    m = read_recording(merged)
    assert m.complete
    assert steps_of(m) == steps_of(first) | steps_of(second)
    # the whole mission is there except what flew by while no recorder listened
    assert len(steps_of(m)) >= steps - 15
    assert s["trace"][-1]["step"] == steps
    rec = read_pieces(s["pieces"])
    fault = [json.loads(m.data) for m in second.by_topic("/event")
             if json.loads(m.data)["kind"] == "fault"]
    assert fault and fault[0]["detail"]["child"] == "recorder"
    back = min(x.log_time for x in second.by_topic("/fusion/estimate")) / 1e9  # live again
    d = delivery(rec)
    assert d["lost"] == 0  # the new recorder backfilled the gap from the UAVs' histories
    fault_report(fault="recorder SIGKILL", injected=1, survived=True, **d,
                 detect_s=fault[0]["detail"]["seen_at"] - t_kill, recover_s=back - t_kill)


def test_uav_killed_and_restarted_rejoins_at_its_last_known_pose(tmp_path, fault_report):
    run_id = f"t-urej-{uuid.uuid4().hex[:8]}"
    steps = 50
    p = _run(tmp_path, run_id, steps, "--pace", "0.1")
    try:
        mcap = tmp_path / f"{run_id}.mcap"
        _wait_step(mcap, 10)
        (pid,) = _role_pids(run_id, b"--id 2 ")
        argv = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")[:-1]
        t_kill = time.time()
        os.kill(pid, signal.SIGKILL)
        time.sleep(1.5)
        t_restart = time.time()
        again = subprocess.Popen([a.decode() for a in argv], stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        out, err = p.communicate(timeout=180)
        again.wait(30)
    finally:
        reap(p, run_id)
    assert p.returncode == 0, err[-2000:]
    s = json.loads(out)
    rec = read_recording(s["mcap"])
    events = [json.loads(m.data) for m in rec.by_topic("/event")]
    assert [e for e in events if e["kind"] == "leave" and e["detail"].get("uav") == 2]
    assert len([e for e in events if e["kind"] == "join" and e["detail"].get("uav") == 2]) == 2
    assert not [e for e in events if e["kind"] == "reject"]  # no jump: it came back in place
    ests = {d["step"]: d for d in (json.loads(m.data) for m in rec.by_topic("/fusion/estimate"))}
    fused2 = [k for k, e in ests.items() if 2 in [f["uav_id"] for f in e["fused"]]]
    gap = [k for k in range(1, steps + 1) if k not in fused2]
    assert gap and max(fused2) == steps  # out for a while, then back to the end
    # its first sample after the restart is where the fusion last saw or sent it
    samples = sorted((json.loads(m.data) for m in rec.by_topic("/uav/2/rss")),
                     key=lambda d: d["t_wall"])
    before = [x for x in samples if x["step"] < gap[0]]
    after = [x for x in samples if x["step"] > gap[-1]]
    d = ((after[0]["position"][0] - before[-1]["position"][0]) ** 2 +
         (after[0]["position"][1] - before[-1]["position"][1]) ** 2) ** 0.5
    assert d <= 416.67 * 2 + 1.0
    assert ests[steps]["members"] == [1, 2, 3]
    left_at = _first_after(rec, "/event", t_kill, lambda e: e["kind"] == "leave")
    joined_at = _first_after(rec, "/event", t_restart,
                             lambda e: e["kind"] == "join" and e["sender"] == "fusion")
    fault_report(fault="uav SIGKILL + restart", injected=1, survived=True, **delivery(rec),
                 detect_s=left_at - t_kill, recover_s=joined_at - t_restart)
