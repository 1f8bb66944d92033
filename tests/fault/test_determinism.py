"""Same seed, same schedule, same history: lockstep runs with process, link and message
faults, run again and compared step by step (estimates, members, fused samples by content
and sequence number, waypoints), with ``swarm check --same-as``; and a difference of one
fused sample is caught."""

import json
import subprocess
import uuid

import pytest

from crafted import rewrite
from helpers import SWARM, wait_gone
from logs.reader import read_recording

PROCESS = """
[[fault]]
step = 3
kind = "kill"
target = "uav/2"
until_step = 5

[[fault]]
step = 6
kind = "stop"
target = "uav/1"
until_step = 8

[[fault]]
step = 9
kind = "pause"
target = "uav/3"
until_step = 12

[[fault]]
step = 13
kind = "kill"
target = "fusion"

[[fault]]
step = 14
kind = "kill"
target = "recorder"
until_step = 16
"""

LINK = """
[[fault]]
step = 4
kind = "partition"
mode = "silent"
target = "uav/1"
until_step = 7
"""

MESSAGE = """
[[fault]]
step = 3
kind = "drop"
percent = 50
target = "uav/*"
until_step = 7

[[fault]]
step = 8
kind = "duplicate"
target = "uav/2"
until_step = 10

[[fault]]
step = 11
kind = "reorder"
window = 3
target = "uav/1"
until_step = 17

[[fault]]
step = 12
kind = "late"
steps = 2
target = "uav/3"
until_step = 15
"""


def run(tmp_path, schedule: str, steps: int, tag: str) -> dict:
    sched = tmp_path / f"{tag}.toml"
    sched.write_text(schedule)
    run_id = f"t-det-{tag}-{uuid.uuid4().hex[:6]}"
    out = tmp_path / run_id
    p = subprocess.run([*SWARM, "run", "--seed", "123", "--steps", str(steps), "--faults",
                        str(sched), "--out", str(out), "--run-id", run_id, "--json",
                        "--quiet", "--no-report"], capture_output=True, text=True,
                       timeout=600)
    assert wait_gone(run_id) == []
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["lost"] == 0
    return s


def same(a: dict, b: dict) -> subprocess.CompletedProcess:
    extra = [x for piece in b["pieces"] for x in ("--same-as", piece)]
    return subprocess.run([*SWARM, "check", *a["pieces"], *extra, "--json"],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("schedule,steps,runs", [(PROCESS, 18, 3), (MESSAGE, 18, 3),
                                                 (LINK, 10, 2)],
                         ids=["process-kinds", "message-kinds", "partition"])
def test_the_same_seed_and_schedule_give_the_same_history(tmp_path, schedule, steps, runs):
    tag = schedule.split('kind = "')[1].split('"')[0]
    first = run(tmp_path, schedule, steps, f"{tag}0")
    for i in range(1, runs):
        again = run(tmp_path, schedule, steps, f"{tag}{i}")
        p = same(first, again)
        verdict = json.loads(p.stdout)
        assert p.returncode == 0 and verdict["same"], verdict["first_difference"]


def test_one_fused_sample_different_is_named(tmp_path):
    s = run(tmp_path, MESSAGE, 18, "base")
    rec = read_recording(s["mcap"])
    est = [json.loads(m.data) for m in rec.by_topic("/fusion/estimate")
           if json.loads(m.data)["step"] == 9][-1]
    uav, seq = est["fused"][0]["uav_id"], est["fused"][0]["seq"]

    def edit(m):  # the same sample, one dB off
        if m.topic.endswith(f"/uav/{uav}/rss") and json.loads(m.data)["seq"] == seq:
            d = json.loads(m.data)
            d["rss_db"] += 1.0
            return json.dumps(d).encode()
        return m.data

    other = rewrite(rec, tmp_path / "other.mcap", edit=edit)
    p = subprocess.run([*SWARM, "check", s["mcap"], "--same-as", str(other), "--json"],
                       capture_output=True, text=True, timeout=120)
    d = json.loads(p.stdout)["first_difference"]
    assert p.returncode == 1 and d["step"] == 9 and d["key"].endswith(f"/uav/{uav}/rss")
    assert "DIFFERENT: step 9" in p.stderr


def test_chaos_replay_check_runs_every_seed_twice_and_finds_them_identical(tmp_path):
    out = tmp_path / "chaos"
    p = subprocess.run([*SWARM, "chaos", "--seed", "11", "--runs", "2", "--steps", "14",
                        "--kinds", "kill,stop,pause,drop,duplicate,reorder,late",
                        "--replay-check", "--out", str(out), "--quiet", "--json"],
                       capture_output=True, text=True, timeout=900)
    summary = json.loads(p.stdout)
    # a fault on the recorder leaves some token checks unknown (exit 3), never a violation
    assert p.returncode in (0, 3), [r["violations"] for r in summary["runs"]]
    assert not [v for r in summary["runs"] for v in r["violations"]]
    assert [r["replay"] for r in summary["runs"]] == ["identical", "identical"]
    assert all((out / f"run-{r['seed']}" / "again").is_dir() for r in summary["runs"])
