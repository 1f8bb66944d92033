"""``swarm check`` on recordings made wrong on purpose: it must fail, and name each violation
(check, step, key, sequence). And bad fault schedules are refused before anything starts."""

import json
import subprocess
import uuid

import pytest

from crafted import rewrite
from helpers import SWARM, swarm_json, wait_gone
from logs.reader import read_recording

STEPS = 16
SCHEDULE = """[[fault]]
step = 5
kind = "kill"
target = "uav/2"
until_step = 8
"""


def cli(*args, timeout=300):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def faulted(tmp_path_factory):
    out = tmp_path_factory.mktemp("checker")
    sched = out / "faults.toml"
    sched.write_text(SCHEDULE)
    run_id = f"t-chk-{uuid.uuid4().hex[:8]}"
    s = swarm_json("run", "--steps", str(STEPS), "--out", str(out), "--run-id", run_id,
                   "--faults", str(sched), "--quiet", "--no-report")
    assert wait_gone(run_id) == []
    return s


def verdict(path) -> tuple[int, dict]:
    p = cli("check", str(path), "--json")
    assert p.returncode in (0, 1, 3), p.stderr
    assert "Traceback" not in p.stderr
    return p.returncode, json.loads(p.stdout)


def payload(m):
    return json.loads(m.data)


def estimate_of(rec, step):
    return [m for m in rec.by_topic("/fusion/estimate") if payload(m)["step"] == step][-1]


def test_the_clean_faulted_run_passes(faulted):
    code, v = verdict(faulted["mcap"])
    assert code == 0 and v["ok"], v["violations"]
    names = {c["name"] for c in v["checks"]}
    assert {"schedule", "acknowledged_recorded", "fused_once", "members_only", "membership",
            "steps", "speed_turn", "distance", "refusion", "nees"} <= names
    assert faulted["lost"] == 0


def test_every_schema_of_a_faulted_recording_passes_foxgloves_parser(faulted):
    from mcap.reader import make_reader

    from foxglove_rules import foxglove_schema_problems

    names = set()
    with open(faulted["mcap"], "rb") as fh:
        for schema, _channel, _message in make_reader(fh).iter_messages():
            if schema is not None and schema.encoding == "jsonschema":
                names.add(schema.name)
                assert foxglove_schema_problems(json.loads(schema.data)) == [], schema.name
    assert {"swarm.Estimate", "swarm.Event", "swarm.Control", "swarm.Truth"} <= names


def test_a_removed_acknowledged_sample_is_named(faulted, tmp_path):
    rec = read_recording(faulted["mcap"])
    ref = list(payload(estimate_of(rec, 10))["fused"][0].values())  # [uav, seq]
    f = rewrite(rec, tmp_path / "lost.mcap", edit=lambda m: None if (
        m.topic.endswith("/rss") and [payload(m)["uav_id"], payload(m)["seq"]] == ref)
        else m.data)
    code, v = verdict(f)
    assert code == 1
    lost = [x for x in v["violations"] if x["check"] == "acknowledged_recorded"]
    assert lost and lost[0]["step"] == 10 and lost[0]["seq"] == ref[1]
    assert lost[0]["key"].endswith(f"/uav/{ref[0]}/rss")


def test_a_sample_fused_twice_is_named(faulted, tmp_path):
    rec = read_recording(faulted["mcap"])
    again = payload(estimate_of(rec, 11))["fused"][0]  # {uav_id, seq}

    def edit(m):
        if m.topic.endswith("/fusion/estimate") and payload(m)["step"] == 12:
            d = payload(m)
            d["fused"].append(again)
            return json.dumps(d).encode()
        return m.data

    code, v = verdict(rewrite(rec, tmp_path / "twice.mcap", edit=edit))
    assert code == 1
    twice = [x for x in v["violations"] if x["check"] == "fused_once"]
    assert twice and twice[0]["step"] == 12 and twice[0]["seq"] == again["seq"]


def test_an_r_min_violation_is_named(faulted, tmp_path):
    rec = read_recording(faulted["mcap"])
    fused = {(r["uav_id"], r["seq"]) for r in payload(estimate_of(rec, 13))["fused"]}
    samples = {(payload(m)["uav_id"], payload(m)["seq"]): payload(m)
               for m in rec.by_topic("/rss")}
    a, b = sorted(k for k in fused)[:2]
    where = samples[a]["position"]

    def edit(m):  # b flies to 10 m from a at step 13
        if m.topic.endswith("/rss") and (payload(m)["uav_id"], payload(m)["seq"]) == b:
            d = payload(m)
            d["position"] = [where[0] + 10.0, where[1]]
            return json.dumps(d).encode()
        return m.data

    code, v = verdict(rewrite(rec, tmp_path / "close.mcap", edit=edit))
    assert code == 1
    close = [x for x in v["violations"] if x["check"] == "distance"]
    assert close and close[0]["step"] == 13 and "10.0 m apart" in close[0]["text"]


def test_an_estimate_changed_by_1e_9_is_named(faulted, tmp_path):
    rec = read_recording(faulted["mcap"])
    target = estimate_of(rec, 7)

    def edit(m):
        if m is target:
            d = payload(m)
            d["estimate"][0] += 1e-9
            return json.dumps(d).encode()
        return m.data

    code, v = verdict(rewrite(rec, tmp_path / "nudged.mcap", edit=edit))
    assert code == 1
    ref = [x for x in v["violations"] if x["check"] == "refusion"]
    assert ref and ref[0]["step"] == 7 and ref[0]["seq"] == payload(target)["seq"]


def test_a_missing_heal_is_named(faulted, tmp_path):
    rec = read_recording(faulted["mcap"])
    f = rewrite(rec, tmp_path / "unhealed.mcap", edit=lambda m: None if (
        m.topic.endswith("/event") and payload(m)["kind"] == "heal") else m.data)
    code, v = verdict(f)
    assert code == 1
    heal = [x for x in v["violations"] if x["check"] == "schedule"]
    assert heal and "never healed" in heal[0]["text"] and heal[0]["step"] == 8


def test_a_recording_cut_at_half_is_not_ok(faulted, tmp_path):
    small = rewrite(read_recording(faulted["mcap"]), tmp_path / "small.mcap", chunk_size=4096)
    data = small.read_bytes()  # many chunks: the cut keeps whole ones before it
    half = tmp_path / "half.mcap"
    half.write_bytes(data[:len(data) // 2])
    code, v = verdict(half)
    assert code == 1 and v["status"] == "failed"
    assert {x["check"] for x in v["violations"]} >= {"complete"}
    assert any(u.startswith("recording:") for u in v["unknown"])


def test_a_recording_without_its_last_three_estimates_fails(faulted, tmp_path):
    f = rewrite(read_recording(faulted["mcap"]), tmp_path / "short.mcap", edit=lambda m: None
                if m.topic.endswith("/fusion/estimate") and payload(m)["step"] > STEPS - 3
                else m.data)
    code, v = verdict(f)
    assert code == 1
    assert [x for x in v["violations"] if x["check"] == "complete"]


def test_every_waypoint_removed_fails(faulted, tmp_path):
    f = rewrite(read_recording(faulted["mcap"]), tmp_path / "nowp.mcap",
                edit=lambda m: None if m.topic.endswith("/waypoint") else m.data)
    code, v = verdict(f)
    assert code == 1
    assert [x for x in v["violations"] if x["check"] == "waypoints_recorded"]
    assert [c for c in v["checks"] if c["name"] == "refusion"][0]["status"] == "unknown"


def test_two_different_runs_given_together_exit_2(faulted, tmp_path):
    other = swarm_json("run", "--steps", "3", "--out", str(tmp_path), "--run-id",
                       f"t-chk2-{uuid.uuid4().hex[:8]}", "--quiet", "--no-report")
    for cmd in ("check", "export"):
        extra = ["--out", str(tmp_path / "tables")] if cmd == "export" else []
        p = cli(cmd, faulted["mcap"], other["mcap"], *extra)
        assert p.returncode == 2 and "different runs" in p.stderr, (cmd, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr


def test_check_on_a_file_that_is_not_a_swarm_recording_exits_2(tmp_path):
    from crafted import foreign_mcap

    f = foreign_mcap(tmp_path / "foreign.mcap")
    for path in (f, tmp_path / "nope.mcap"):
        p = cli("check", str(path))
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("entry,text", [
    ('kind = "explode"\nstep = 2\ntarget = "uav/1"', "fault 1: kind 'explode' is not one of"),
    ('kind = "kill"\nstep = 2\ntarget = "uav/9"', "fault 1 (kill): target 'uav/9'"),
    ('kind = "kill"\nstep = 6\nuntil_step = 4\ntarget = "uav/1"', "until_step 4 ends the window"),
    ('kind = "kill"\nstep = 99\ntarget = "uav/1"', "step must be a step of the mission"),
    ('kind = "loss"\nstep = 2\nuntil_step = 4\ntarget = "uav/1"', "percent is missing"),
    ('kind = "pause"\nstep = 2\ntarget = "uav/1"', "until_step is missing"),
    ('kind = "kill"\ntarget = "uav/1"', "step is missing"),
    ('kind = "pause"\nstep = 2\nuntil_step = 4\ntarget = "fusion"', "cannot end a window on the fusion"),
    ('kind = "clock"\nstep = 2\nuntil_step = 4\noffset_s = 2.0\ntarget = "uav/1"', "needs --realtime"),
    ('kind = "kill"\nstep = 2\ntarget = "uav/1"\nbogus = 1', "bogus is not a field"),
])
def test_bad_schedules_exit_2_naming_entry_and_field(tmp_path, entry, text):
    f = tmp_path / "bad.toml"
    f.write_text("[[fault]]\n" + entry + "\n")
    p = cli("run", "--steps", "10", "--faults", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], p.stderr
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").glob("*.mcap"))
