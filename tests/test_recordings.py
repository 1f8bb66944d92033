"""Recordings: complete, schema'd, re-fusable, replayable, salvageable, and robust to garbage."""

import json
import os
import signal
import subprocess
import time
import uuid
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from mcap.reader import make_reader

from helpers import SWARM, Bus, kill_all, start, swarm_json, tear_down, wait_gone, wait_token
from logs.info import write_recording
from logs.reader import read_recording
from swarm.kernel.bus import free_port
from swarm.kernel.errors import RecordingError
from swarm.kernel.messages import KINDS, decode, kind_of_key

N, STEPS = 3, 12


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    run_id = f"t-rec-{uuid.uuid4().hex[:8]}"
    s = swarm_json("run", "--uavs", str(N), "--steps", str(STEPS), "--out", str(out),
                   "--run-id", run_id, "--quiet", "--no-report")
    assert wait_gone(run_id) == []
    return s


def test_mcap_library_reads_every_message_with_valid_schemas(recorded_run):
    path = recorded_run["mcap"]
    counts = Counter()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        for schema, channel, message in reader.iter_messages():
            kind = kind_of_key(channel.topic)
            if kind is None:
                continue
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            js = json.loads(schema.data)
            assert js.get("type") == "object" and "$ref" not in json.dumps(js)
            decode(message.data, KINDS[kind])  # the payload is valid for its class
            assert message.publish_time > 0 and message.log_time > 0
            counts[kind] += 1
    assert counts["rss"] == N * STEPS
    assert counts["waypoint"] == N * (STEPS - 1)
    assert counts["estimate"] == STEPS + 1
    assert counts["truth"] == 1
    assert recorded_run["lost"] == 0
    meta = read_recording(path).metadata
    assert meta["swarm.run"]["seed"] == "0" and "toml" in meta["swarm.scenario"]
    assert "eclipse-zenoh" in meta["swarm.versions"]


def test_per_channel_sequence_counts_up(recorded_run):
    rec = read_recording(recorded_run["mcap"])
    by_topic = {}
    for m in rec.messages:
        by_topic.setdefault(m.topic, []).append(m.sequence)
    for topic, seqs in by_topic.items():
        assert seqs == list(range(1, len(seqs) + 1)), topic


def test_foxglove_channels_use_foxglove_schemas(recorded_run):
    from foxglove_rules import recorded_protobuf

    rec = read_recording(recorded_run["mcap"])
    scenes = rec.by_topic("/viz/scene")
    assert len(scenes) == STEPS + 1
    assert scenes[0].schema == "foxglove.SceneUpdate" and scenes[0].encoding == "protobuf"
    last = recorded_protobuf(rec, scenes[-1])  # with the recorded FileDescriptorSet alone
    ids = {e.id for e in last.entities}
    assert {"uav-1", "uav-2", "uav-3", "estimate", "source"} <= ids
    est = [e for e in last.entities if e.id == "estimate"][0]
    assert len(est.lines[0].points) == 48  # the uncertainty ellipse
    trail = [e for e in last.entities if e.id == "uav-1"][0].lines[0]
    assert len(trail.points) == STEPS
    logs = rec.by_topic("/viz/log")
    assert logs and logs[0].schema == "foxglove.Log"
    first = recorded_protobuf(rec, logs[0])
    assert first.message.startswith("[") and first.level in (2, 3)  # INFO, WARNING
    assert first.timestamp.seconds * 10**9 + first.timestamp.nanos == logs[0].log_time


def _cli(*args):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=120)


def test_rerun_identical_and_detects_a_tampered_copy(recorded_run, tmp_path):
    p = _cli("rerun", recorded_run["mcap"], "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["identical"] and res["compared"]["estimates"] == STEPS
    assert res["compared"]["waypoints"] == N * (STEPS - 1)
    rec = read_recording(recorded_run["mcap"])
    # tamper: one RSS sample 0.001 dB off
    for m in rec.messages:
        if m.topic.endswith("/uav/2/rss"):
            d = json.loads(m.data)
            if d["step"] == 7:
                d["rss_db"] += 0.001
                m.data = json.dumps(d).encode()
    bad = tmp_path / "tampered.mcap"
    write_recording([rec], bad)
    p = _cli("rerun", str(bad))
    assert p.returncode == 1
    assert "DIFFERENT at step 7" in p.stdout


def test_rerun_counterfactual_side_by_side(recorded_run):
    p = _cli("rerun", recorded_run["mcap"], "--estimator", "ekf", "--json", "--per-step")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["counterfactual"] and res["rerun"]["estimator"] == "ekf"
    assert len(res["per_step"]) == STEPS and "rerun_error_m" in res["per_step"][0]


def test_replay_re_recorded_gives_the_same_payloads(recorded_run, tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = start("router", "--listen", ep)
    out = tmp_path / "again.mcap"
    rec_proc = None
    try:
        rec_proc = start("record", "--connect", ep, "--output", str(out), "--no-foxglove")
        bus = Bus(ep)
        try:
            wait_token(bus.session, "swarm/alive/recorder/*")
        finally:
            bus.close()
        p = _cli("replay", recorded_run["mcap"], "--max", "--connect", ep, "--json")
        assert p.returncode == 0, p.stderr
        # the replay closes once the recorder answered its flush, behind every message
        assert json.loads(p.stdout)["recorders_flushed"]
        rec_proc.send_signal(signal.SIGINT)
        rec_proc.wait(20)
    finally:
        for proc in (rec_proc, router):
            if proc and proc.poll() is None:
                proc.kill()
        kill_all(f"127.0.0.1:{port}")
    original = read_recording(recorded_run["mcap"])
    again = read_recording(out)
    assert again.complete

    def payloads(rec):
        return Counter((m.topic, m.data) for m in rec.messages
                       if kind_of_key(m.topic) is not None)

    assert payloads(again) == payloads(original)


def test_replay_filters_window_and_remap(recorded_run, tmp_path):
    from logs.replay import remap, select

    rec = read_recording(recorded_run["mcap"])
    rss = select(rec.messages, topics=["swarm/*/uav/1/rss"]).messages
    assert len(rss) == STEPS and all(m.topic.endswith("/uav/1/rss") for m in rss)
    no_events = select(rec.messages, exclude=["*/event"]).messages
    assert not any(m.topic.endswith("/event") for m in no_events)
    assert not any("/alive/" in m.topic or m.topic.startswith("/viz") for m in no_events)
    t0 = min(m.log_time for m in rec.messages)
    window = select(rec.messages, start_s=0.2, end_s=0.5).messages
    assert all(0.2 <= (m.log_time - t0) / 1e9 <= 0.5 for m in window)
    assert remap("swarm/abc/uav/1/rss", "new") == "swarm/new/uav/1/rss"


def test_recorder_sigkill_loses_at_most_the_last_second(tmp_path):
    run_id = f"t-kill-{uuid.uuid4().hex[:8]}"
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs = []
    bus = None
    path = tmp_path / "killed.mcap"
    try:
        procs.append(start("router", "--listen", ep))
        time.sleep(0.5)
        bus = Bus(ep)
        bus.subscribe(f"swarm/{run_id}/**")
        recorder = start("record", "--run-id", run_id, "--connect", ep, "--output", str(path))
        procs.append(recorder)
        wait_token(bus.session, f"swarm/{run_id}/alive/recorder/*")
        common = ["--run-id", run_id, "--connect", ep, "--steps", "100000", "--uavs", "2"]
        procs += [start("uav", "--id", str(j), *common) for j in (1, 2)]
        time.sleep(0.5)
        procs.append(start("fusion", *common, "--expect", "2", "--pace", "0.02"))
        seen = []  # (receive time, key, payload) at an independent subscriber
        # a mission well under way (by what was heard, not a time: a loaded machine starts
        # slowly), then 1.5 s more: the recorder's last second is what it may lose
        end, more = time.monotonic() + 120.0, None
        while time.monotonic() < end and (more is None or time.monotonic() < more):
            item = bus.inbox.get(0.05)
            if item is not None:
                seen.append((time.time(), item[1], item[2]))
            if more is None and len(seen) >= 150:
                more = time.monotonic() + 1.5
        t_kill = time.time()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(5)
    finally:
        tear_down(bus, procs, run_id)
    rec = read_recording(path)
    assert not rec.complete
    got = Counter((m.topic, m.data) for m in rec.messages)
    old = [(k, d) for t, k, d in seen if t < t_kill - 1.0]
    assert len(old) > 100
    missing = [x for x in old if got[x] == 0]
    assert missing == [], f"{len(missing)} messages older than 1 s not salvaged"
    p = _cli("info", str(path), "--json", "--repair", str(tmp_path / "fixed.mcap"))
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert info["files"][0]["complete"] is False and info["files"][0]["messages"] > 0
    fixed = read_recording(tmp_path / "fixed.mcap")
    assert fixed.complete and len(fixed.messages) == len(rec.messages)


@pytest.mark.parametrize("content", [b"", b"hello world", os.urandom(5000),
                                     b"\x89MCAP0\r\n" + os.urandom(3000)],
                         ids=["empty", "text", "random", "magic+random"])
def test_garbage_files_give_one_clear_line(tmp_path, content):
    f = tmp_path / "bad.mcap"
    f.write_bytes(content)
    for cmd in (["info"], ["rerun"], ["report"]):
        p = _cli(*cmd, str(f))
        assert p.returncode == 2, (cmd, p.stderr)
        assert "Traceback" not in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_missing_file_is_a_clear_error(tmp_path):
    p = _cli("info", str(tmp_path / "nope.mcap"))
    assert p.returncode == 2 and "cannot open" in p.stderr


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_reader_fuzz_truncation_and_bit_flips(recorded_run, tmp_path, data):
    raw = Path(recorded_run["mcap"]).read_bytes()
    cut = data.draw(st.integers(0, len(raw)))
    blob = bytearray(raw[:cut])
    for _ in range(data.draw(st.integers(0, 5))):
        if blob:
            i = data.draw(st.integers(0, len(blob) - 1))
            blob[i] ^= data.draw(st.integers(1, 255))
    f = tmp_path / "fuzz.mcap"
    f.write_bytes(bytes(blob))
    try:
        rec = read_recording(f)
    except RecordingError:
        return
    assert len(rec.messages) <= len(read_recording(recorded_run["mcap"]).messages) + 1000


def test_a_backfill_hears_every_fusion_that_answers_for_the_run():
    """The leader and each standby answer ``fusion/history`` on one key: a backfill must take
    every answer (Zenoh's default consolidation keeps one of replies on one key)."""
    import msgspec

    from logs.backfill import backfill_messages
    from swarm.kernel.bus import JSON
    from swarm.kernel.keys import Keys
    from swarm.runtime.launcher import wait_port

    run_id = f"t-hist-{uuid.uuid4().hex[:6]}"
    keys = Keys(run_id)
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = start("router", "--listen", ep)
    buses = []
    try:
        wait_port("127.0.0.1", port, 15.0)
        buses = [Bus(ep) for _ in range(3)]
        sent = []
        for i, bus in enumerate(buses[:2]):  # two lives of the fusion, their own word each
            text = json.dumps({"run": run_id, "sender": f"standby/{i + 1}", "seq": 1,
                               "t_wall": 1.0, "kind": "fenced", "text": "x", "step": 1})
            sent.append(text.encode())
            body = msgspec.json.encode({"messages": [[keys.event, text]]})
            buses[i].subs.append(bus.session.declare_queryable(
                keys.fusion_history,
                lambda q, body=body: q.reply(keys.fusion_history, body, encoding=JSON)))
        end, got = time.monotonic() + 20, set()
        while time.monotonic() < end and len(got) < 2:  # (until both queryables are known)
            got = {data for key, data, _, _ in backfill_messages(buses[2].session, keys, 1.0)
                   if key == keys.event}
        assert got == set(sent)
    finally:
        for bus in buses:
            bus.close()
        router.kill()
        router.wait()

