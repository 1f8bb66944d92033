"""Every fault kind through ``swarm run --faults`` on real processes and links, checked by
``swarm check`` (exit 0, nothing lost); seeded chaos; and nothing left behind, whatever ends
the run."""

import json
import os
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from fault.conftest import delivery
from helpers import SWARM, kill_all, processes_with, wait_gone
from logs.reader import read_pieces, read_recording
from swarm.runtime.faults.netns import leftovers

PROCESS = """
[[fault]]
step = 4
kind = "kill"
target = "uav/2"
until_step = 8

[[fault]]
step = 10
kind = "pause"
target = "uav/3"
until_step = 12

[[fault]]
step = 14
kind = "stop"
target = "uav/1"
until_step = 16

[[fault]]
step = 18
kind = "kill"
target = "fusion"

[[fault]]
step = 21
kind = "kill"
target = "recorder"
until_step = 23

[[fault]]
step = 25
kind = "stop"
target = "fusion"
for_s = 1.0

[[fault]]
step = 27
kind = "pause"
target = "recorder"
until_step = 29
"""

NETWORK = """
[[fault]]
step = 4
kind = "partition"
target = "uav/3"
until_step = 7

[[fault]]
step = 9
kind = "partition"
mode = "silent"
target = ["uav/1", "uav/2"]
until_step = 11

[[fault]]
step = 13
kind = "loss"
percent = 30
target = "uav/*"
until_step = 16

[[fault]]
step = 17
kind = "bandwidth"
kbit = 32
target = "uav/2"
until_step = 19

[[fault]]
step = 20
kind = "partition"
target = "recorder"
until_step = 22
"""

INJECT = "".join(f"""
[[fault]]
step = {3 + i}
kind = "inject"
target = "uav/{1 + i % 3}"
input = "{kind}"
count = 2
""" for i, kind in enumerate(["malformed", "schema", "non_finite", "out_of_range", "jump",
                              "duplicate", "stale", "future", "spoofed", "unknown_sender",
                              "wrong_run"]))

CLOCK = """
[[fault]]
at_s = 2.0
kind = "clock"
target = "uav/1"
offset_s = 1.5
for_s = 2.0

[[fault]]
at_s = 5.0
kind = "kill"
target = "uav/2"
for_s = 1.5
"""


def run_with(tmp_path, schedule: str, steps: int, *extra, tag="sched"):
    sched = tmp_path / "faults.toml"
    sched.write_text(schedule)
    run_id = f"t-{tag}-{uuid.uuid4().hex[:8]}"
    p = subprocess.run([*SWARM, "run", "--faults", str(sched), "--steps", str(steps),
                        "--out", str(tmp_path), "--run-id", run_id, "--json", "--quiet",
                        "--no-report", "--deadline", "2", *extra],
                       capture_output=True, text=True, timeout=600)
    assert wait_gone(run_id) == []
    assert p.returncode == 0, p.stderr[-3000:]
    return {**json.loads(p.stdout), "schedule": str(sched)}


def checked(s, fault_report, label, entries):
    p = subprocess.run([*SWARM, "check", *s["pieces"], "--json"], capture_output=True,
                       text=True, timeout=300)
    v = json.loads(p.stdout)
    assert not v["violations"], v["violations"][:5]
    blind = {"recorder", "router"} & {t for e in entries_of(s) for t in targets_of(e)}
    if blind:  # what the recorder could not see is unknown, and only that: exit 3
        assert p.returncode == 3 and v["status"] == "unknown", v
        assert {u.split(":")[0] for u in v["unknown"]} <= {"members_only", "membership"}, v
    else:
        assert p.returncode == 0 and v["ok"], v
    rec = read_pieces(s["pieces"])
    d = delivery(rec)
    assert d["lost"] == 0
    faults = [json.loads(m.data) for m in rec.by_topic("/event")
              if json.loads(m.data)["kind"] == "fault" and json.loads(m.data)["sender"] ==
              "launcher"]
    assert len({f["detail"]["index"] for f in faults if "index" in f["detail"]}) == entries
    fault_report(fault=label, injected=entries, survived=True, **d)
    return v, rec


def entries_of(s) -> list[dict]:
    import tomllib

    return tomllib.loads(Path(s["schedule"]).read_text()).get("fault", [])


def targets_of(entry) -> list[str]:
    t = entry["target"]
    return t if isinstance(t, list) else [t]


def test_process_faults_from_a_schedule(tmp_path, fault_report):
    s = run_with(tmp_path, PROCESS, 32, tag="proc")
    v, rec = checked(s, fault_report, "schedule: process kinds", 7)
    assert len(s["pieces"]) >= 2  # the recorder was killed: a second piece
    events = [json.loads(m.data) for m in rec.by_topic("/event")]
    assert sum(e["kind"] == "resume" for e in events) == 2  # the fusion came back, twice
    assert s["members"] == [1, 2, 3]


@pytest.mark.root
def test_network_faults_from_a_schedule(tmp_path, fault_report):
    import zlib

    s = run_with(tmp_path, NETWORK, 24, tag="net")
    checked(s, fault_report, "schedule: network kinds", 5)
    run_id = Path(s["mcap"]).stem
    assert leftovers(f"sw{zlib.crc32(run_id.encode()) % 16**6:06x}") == []


def test_every_kind_of_hostile_input_from_a_schedule(tmp_path, fault_report):
    s = run_with(tmp_path, INJECT, 16, tag="inj")
    v, rec = checked(s, fault_report, "schedule: inject, 11 inputs", 11)
    last = [json.loads(m.data) for m in rec.by_topic("/fusion/estimate")][-1]
    assert last["rejected"] == {k: 2 for k in ["malformed", "schema", "non_finite",
                                               "out_of_range", "jump", "duplicate", "stale",
                                               "future", "spoofed", "unknown_sender",
                                               "wrong_run"]}


def test_a_clock_fault_in_real_time(tmp_path, fault_report):
    s = run_with(tmp_path, CLOCK, 12, "--realtime", "--speed", "5", tag="clk")
    v, rec = checked(s, fault_report, "schedule: clock skew (real time)", 2)
    samples = [json.loads(m.data) for m in rec.by_topic("/uav/1/rss")]
    skewed = [x for x in samples if abs(x["t_wall"] - m_time(rec, x)) > 1.0]
    assert skewed, "uav 1's clock never ran off"


def m_time(rec, sample):
    for m in rec.by_topic(f"/uav/{sample['uav_id']}/rss"):
        if json.loads(m.data)["seq"] == sample["seq"]:
            return m.log_time / 1e9
    return sample["t_wall"]


def test_chaos_runs_pass_and_the_same_seed_writes_the_same_schedules(tmp_path):
    out = tmp_path / "chaos"
    p = subprocess.run([*SWARM, "chaos", "--seed", "7", "--runs", "2", "--steps", "20",
                        "--out", str(out), "--json", "--quiet", "--kinds",
                        "kill,stop,pause,inject" + (",partition,loss" if os.geteuid() == 0
                                                    else "")],
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    summary = json.loads(p.stdout)
    assert summary["ok"] and len(summary["runs"]) == 2
    assert json.loads((out / "summary.json").read_text())["ok"]
    for r in summary["runs"]:
        assert r["ok"] and Path(r["schedule"]).exists() and Path(r["mcap"]).exists()
        assert (Path(r["schedule"]).parent / "verdict.json").exists()
        assert r["faults"] >= 1 and Path(r["timeline"]).read_bytes()[:4] == b"\x89PNG"
    from swarm.runtime.faults.chaos import generate
    from swarm.runtime.faults.schedule import to_toml

    kinds = summary["kinds"]
    for r in summary["runs"]:
        again = to_toml(generate(r["seed"], uavs=3, steps=20, kinds=kinds))
        assert again.encode() == Path(r["schedule"]).read_bytes()
    assert to_toml(generate(8, uavs=3, steps=20, kinds=kinds)) != to_toml(
        generate(9, uavs=3, steps=20, kinds=kinds))


def _wait_fault(path: Path, action: str, timeout: float = 90.0):
    """Until the recording on disk has the fault event of ``action`` (flushed every second)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            for m in read_recording(path).by_topic("/event"):
                d = json.loads(m.data)
                if d["kind"] == "fault" and d["detail"].get("action") == action:
                    return
        except Exception:
            pass
        time.sleep(0.2)
    raise TimeoutError(action)


@pytest.mark.root
@pytest.mark.parametrize("how", ["sigint", "sigkill"])
def test_nothing_outlives_a_run_stopped_during_open_faults(tmp_path, how):
    """Ctrl-C (the launcher heals) or SIGKILL (the guardian heals) while a partition and a
    pause are open: no namespace, link, rule or paused process is left."""
    sched = tmp_path / "faults.toml"
    sched.write_text('[[fault]]\nstep = 3\nkind = "partition"\ntarget = "uav/1"\n'
                     'until_step = 200\n\n[[fault]]\nstep = 3\nkind = "pause"\n'
                     'target = "uav/2"\nuntil_step = 200\n')
    run_id = f"t-heal-{how}-{uuid.uuid4().hex[:6]}"
    p = subprocess.Popen([*SWARM, "run", "--faults", str(sched), "--steps", "300", "--out",
                          str(tmp_path), "--run-id", run_id, "--quiet", "--no-report",
                          "--deadline", "1", "--pace", "0.05"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    import zlib

    prefix = f"sw{zlib.crc32(run_id.encode()) % 16**6:06x}"
    try:
        _wait_fault(tmp_path / f"{run_id}.mcap", "pause")  # (the partition came first)
        assert leftovers(prefix), "the partition's namespaces should exist now"
        paused = [pid for pid in processes_with(run_id) if _state(pid) == "T"]
        assert paused, "uav 2 should be paused now"
        p.send_signal(signal.SIGINT if how == "sigint" else signal.SIGKILL)
        p.wait(60)
        left = wait_gone(run_id, 30)
    finally:
        kill_all(run_id)
        from swarm.runtime.faults.netns import remove_all

        remove_all(prefix)
    assert left == []
    end = time.monotonic() + 15
    while leftovers(prefix) and time.monotonic() < end:
        time.sleep(0.2)
    assert leftovers(prefix) == []
    if how == "sigint":
        assert p.returncode == 130
        assert read_recording(tmp_path / f"{run_id}.mcap").complete


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "?"
