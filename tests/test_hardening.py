"""Nothing silent, nothing mixed: collisions, overwrites, damaged and foreign files, bad values,
broken pipes and signals each get a clear line and an honest exit code (issue 12)."""

import hashlib
import json
import signal
import subprocess
import time
import uuid
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from crafted import chunk_offsets, flip_byte, rewrite
from foxglove_rules import foxglove_schema_problems
from helpers import SWARM, kill_all, start, swarm_json, tear_down, wait_gone
from logs.reader import read_recording
from swarm.kernel.bus import free_port
from swarm.kernel.messages import kind_of_key

STEPS = 20


def cli(*args, timeout=300, **kw):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout,
                          **kw)


def one_error_line(p, code=2, text=None):
    assert p.returncode == code, (p.returncode, p.stdout[-500:], p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr
    lines = [line for line in p.stderr.strip().splitlines() if "error" in line]
    assert len(lines) == 1, p.stderr
    if text:
        assert text in lines[0], lines[0]
    return lines[0]


def digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("hard")
    run_id = f"t-hard-{uuid.uuid4().hex[:8]}"
    s = swarm_json("run", "--steps", str(STEPS), "--out", str(out), "--run-id", run_id,
                   "--quiet")
    assert wait_gone(run_id) == []
    return out, run_id, s


@pytest.fixture(scope="module")
def chunked(run_dir, tmp_path_factory):
    """The run's recording rewritten with small chunks (many chunks to damage one of)."""
    _, _, s = run_dir
    return rewrite(s["mcap"], tmp_path_factory.mktemp("chunked") / "chunked.mcap",
                   chunk_size=4096)


# -- runs that collide or overwrite ------------------------------------------------------------
def test_a_recording_is_never_overwritten_and_overwrite_replaces_it(run_dir):
    out, run_id, s = run_dir
    before = {p.name: digest(p) for p in out.iterdir() if p.is_file()}
    again = cli("run", "--steps", "3", "--out", str(out), "--run-id", run_id, "--quiet")
    one_error_line(again, 2, "exists")
    assert {p.name: digest(p) for p in out.iterdir() if p.is_file()} == before
    # a failed start (an unreachable router) beside it writes nothing either
    bad = cli("run", "--steps", "3", "--out", str(out), "--run-id", run_id, "--connect",
              f"tcp/127.0.0.1:{free_port()}")
    one_error_line(bad, 2)
    assert {p.name: digest(p) for p in out.iterdir() if p.is_file()} == before


def test_overwrite_replaces_the_earlier_run(tmp_path):
    run_id = f"t-ovw-{uuid.uuid4().hex[:8]}"
    first = swarm_json("run", "--steps", "3", "--out", str(tmp_path), "--run-id", run_id,
                       "--quiet", "--no-report")
    second = swarm_json("run", "--steps", "4", "--out", str(tmp_path), "--run-id", run_id,
                        "--quiet", "--no-report", "--overwrite")
    assert first["mcap"] == second["mcap"]
    steps = {json.loads(m.data)["step"] for m in read_recording(second["mcap"]).by_topic(
        "/fusion/estimate")}
    assert max(steps) == 4


def test_a_failed_start_writes_nothing(tmp_path):
    run_id = f"t-fail-{uuid.uuid4().hex[:8]}"
    p = cli("run", "--out", str(tmp_path), "--run-id", run_id, "--connect",
            f"tcp/127.0.0.1:{free_port()}")
    line = one_error_line(p, 2, "cannot reach a Zenoh router at tcp/127.0.0.1:")
    assert "ZError" not in line
    assert [f.name for f in tmp_path.iterdir() if not f.name.startswith(".")] == []
    p = cli("run", "--out", str(tmp_path), "--run-id", run_id, "--connect", "nonsense")
    one_error_line(p, 2, "not a Zenoh endpoint")
    p = cli("replay", "/nonexistent.mcap", "--connect", "tcp/host:99999")
    one_error_line(p, 2)


def test_two_runs_at_once_in_one_out_dir_one_is_refused(tmp_path):
    run_id = f"t-twin-{uuid.uuid4().hex[:8]}"
    args = [*SWARM, "run", "--steps", "30", "--pace", "0.05", "--out", str(tmp_path),
            "--run-id", run_id, "--quiet", "--no-report", "--json"]
    a = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    b = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        (oa, ea), (ob, eb) = a.communicate(timeout=180), b.communicate(timeout=180)
    finally:
        kill_all(run_id)
    codes = sorted([a.returncode, b.returncode])
    assert codes == [0, 2], (ea[-1000:], eb[-1000:])
    refused = ea if a.returncode == 2 else eb
    assert "in use by another swarm run" in refused
    with open(tmp_path / f"{run_id}.mcap", "rb") as fh:  # an indexed reader reads it whole
        n = sum(1 for _ in make_reader(fh).iter_messages())
    assert n == json.loads(oa if a.returncode == 0 else ob)["messages"]


def test_a_run_id_live_on_the_router_is_refused(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = start("router", "--listen", ep)
    run_id = f"t-live-{uuid.uuid4().hex[:8]}"
    first = None
    try:
        time.sleep(0.5)
        first = subprocess.Popen([*SWARM, "run", "--connect", ep, "--run-id", run_id,
                                  "--steps", "40", "--pace", "0.1", "--out",
                                  str(tmp_path / "a"), "--quiet", "--no-report", "--json"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        mcap = tmp_path / "a" / f"{run_id}.mcap"
        end = time.monotonic() + 60
        while not (mcap.exists() and mcap.stat().st_size > 2000) and time.monotonic() < end:
            time.sleep(0.1)
        second = cli("run", "--connect", ep, "--run-id", run_id, "--steps", "5", "--out",
                     str(tmp_path / "b"), "--quiet", "--no-report")
        one_error_line(second, 2, "already live on this router")
        uav = cli("uav", "--id", "1", "--run-id", run_id, "--connect", ep)
        one_error_line(uav, 2, "uav 1 of run")
        fusion = cli("fusion", "--run-id", run_id, "--connect", ep)
        one_error_line(fusion, 2, "a fusion of run")
        out, err = first.communicate(timeout=120)
        assert first.returncode == 0, err[-2000:]
    finally:
        for p in (first, router):
            if p is not None and p.poll() is None:
                p.kill()
        kill_all(run_id)
        kill_all(ep)
    s = json.loads(out)
    assert s["lost"] == 0 and s["truth"] and s["complete"]
    assert not (tmp_path / "b" / f"{run_id}.mcap").exists()


def test_replay_refuses_wildcard_run_ids_and_keys(run_dir, tmp_path):
    _, _, s = run_dir
    p = cli("replay", s["mcap"], "--run-id", "*", "--max")
    one_error_line(p, 2, "--run-id")
    wild = rewrite(s["mcap"], tmp_path / "wild.mcap", extra=[
        ("swarm/*/uav/1/rss", "json", "", 1, b"{}"),
        ("swarm/a/$*/x", "json", "", 2, b"{}")])
    port = free_port()
    router = start("router", "--listen", f"tcp/127.0.0.1:{port}")
    try:
        time.sleep(0.5)
        ep = ["--connect", f"tcp/127.0.0.1:{port}", "--warmup", "0", "--max"]
        p = cli("replay", str(wild), *ep, "--json")
        assert p.returncode == 0, p.stderr
        res = json.loads(p.stdout)
        assert res["skipped"]["on topics that are not Zenoh keys"] == 2
        assert "not replayed" in p.stderr and "swarm/*/uav/1/rss" in p.stderr
        assert "of protobuf encoding" in p.stderr  # the /viz channels, said, not silent
        p = cli("replay", str(wild), *ep, "--topics", "swarm/*")
        one_error_line(p, 2, "not a concrete Zenoh key")
        p = cli("replay", s["mcap"], *ep, "--topics", "/viz/*")
        one_error_line(p, 2, "'/viz/")
    finally:
        router.kill()
        kill_all(f"127.0.0.1:{port}")


@pytest.mark.parametrize("args", [["--warmup", "-1"], ["--warmup", "nan"], ["--warmup", "inf"],
                                  ["--rate", "1e-300"], ["--rate", "0"], ["--start", "-3"]])
def test_replay_bad_numbers_exit_2(run_dir, args):
    one_error_line(cli("replay", run_dir[2]["mcap"], *args), 2)


def test_merge_refuses_pieces_of_different_runs(run_dir, tmp_path):
    _, _, s = run_dir
    other = tmp_path / "other"
    o = swarm_json("run", "--steps", "2", "--out", str(other), "--run-id", "t-other-run",
                   "--quiet", "--no-report")
    p = cli("info", s["mcap"], o["mcap"], "--merge", str(tmp_path / "m.mcap"))
    one_error_line(p, 2, "not pieces of one run")
    assert not (tmp_path / "m.mcap").exists()


def test_analysis_checks_the_payloads_run(run_dir, tmp_path):
    """A well-formed estimate of another run on this run's key is not this run's."""
    from logs.analysis import trace_of

    _, run_id, s = run_dir
    rec = read_recording(s["mcap"])
    last = [m for m in rec.by_topic("/fusion/estimate")][-1]
    forged = json.loads(last.data)
    forged.update(run="someone-else", estimate=[1.0, 2.0], step=STEPS + 5)
    f = rewrite(rec, tmp_path / "forged.mcap", extra=[
        (last.topic, "json", last.schema, last.log_time + 1, json.dumps(forged).encode())])
    trace = trace_of(read_recording(f))
    assert max(r["step"] for r in trace) == STEPS
    p = cli("report", str(f), "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "not part of the run's history: 1 messages" in p.stdout


# -- failures reported as success --------------------------------------------------------------
def test_a_flipped_byte_is_found_named_and_the_rest_salvaged(chunked, tmp_path):
    chunks = chunk_offsets(chunked)
    assert len(chunks) >= 5
    off, length = chunks[len(chunks) // 2]
    bad = flip_byte(chunked, off + 9 + length // 2, tmp_path / "flipped.mcap")
    good = read_recording(chunked)
    rec = read_recording(bad)
    assert not rec.complete and rec.damaged and rec.damaged[0].what == f"chunk {len(chunks) // 2 + 1}"
    lost = rec.damaged[0].messages
    assert lost and len(rec.messages) == len(good.messages) - lost  # everything else is there
    assert rec.messages[-1].data == good.messages[-1].data  # also what came after the damage
    p = cli("info", str(bad), "--json")
    assert p.returncode == 1 and "DAMAGED" in p.stderr
    info = json.loads(p.stdout)["files"][0]
    assert info["complete"] is False and info["lost_in_damage"] == lost
    rr = cli("rerun", str(bad))
    assert rr.returncode != 0 and "identical" not in rr.stdout
    assert "Traceback" not in rr.stderr
    rp = cli("report", str(bad), "--out", str(tmp_path))
    assert rp.returncode == 1 and "damaged" in rp.stdout.lower()
    assert f"{lost} messages in damaged parts" in rp.stdout
    fixed = tmp_path / "fixed.mcap"
    p = cli("info", str(bad), "--repair", str(fixed))
    assert p.returncode == 0, p.stderr
    assert read_recording(fixed).complete and len(read_recording(fixed).messages) == len(
        rec.messages)


def test_a_damaged_chunk_length_resynchronises_at_the_next_chunk(chunked, tmp_path):
    chunks = chunk_offsets(chunked)
    off, _ = chunks[2]
    bad = flip_byte(chunked, off + 3, tmp_path / "length.mcap")  # the chunk's length field
    rec = read_recording(bad)
    assert not rec.complete and rec.damaged
    good = read_recording(chunked)
    assert rec.messages[-1].data == good.messages[-1].data  # reading resumed after it


@pytest.mark.parametrize("payload", [b"{not json", b'{"estimate": "far away"}',
                                     b'"just a string"', None])
def test_garbled_recorded_messages_are_named_not_tracebacks(run_dir, tmp_path, payload):
    _, _, s = run_dir
    target = {"step": 7}

    def edit(m):
        if m.topic.endswith("/fusion/estimate") and json.loads(m.data)["step"] == 7:
            if payload is None:  # valid JSON, wrong types everywhere
                d = json.loads(m.data)
                d.update(P=None, fused=[["x", 1]], estimate="here")
                return json.dumps(d).encode()
            target["seq"] = m.sequence
            return payload
        return m.data

    f = rewrite(s["mcap"], tmp_path / "garbled.mcap", edit=edit)
    p = cli("rerun", str(f))
    line = one_error_line(p, 2, "no readable estimate of step 7")
    assert "fusion/estimate seq" in line
    p = cli("report", str(f), "--out", str(tmp_path))
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    assert "not a valid Estimate" in p.stdout


def test_repair_and_merge_keep_every_record(run_dir, tmp_path):
    _, _, s = run_dir
    rec = read_recording(s["mcap"])
    rss = rec.by_topic("/uav/1/rss")[3]
    twin = (rss.topic, "json", rss.schema, rss.log_time, rss.data)  # same time, same bytes
    topic = rss.topic
    f = rewrite(rec, tmp_path / "rich.mcap", extra=[twin],
                attachments=[dict(create_time=1, log_time=2, name="notes.txt",
                                  media_type="text/plain", data=b"hello")],
                channel_metadata={topic: {"sensor": "rss", "unit": "dB"}})
    src = read_recording(f)
    out = tmp_path / "copy.mcap"
    p = cli("info", str(f), "--repair", str(out), "--json")
    assert p.returncode == 0, p.stderr
    copy = read_recording(out)
    key = lambda m: (m.topic, m.log_time, m.publish_time, m.sequence, m.data)  # noqa: E731
    assert sorted(map(key, copy.messages)) == sorted(map(key, src.messages))
    assert [a.name for a in copy.attachments] == ["notes.txt"]
    assert [c.metadata for c in copy.channels.values() if c.topic == topic] == [
        {"sensor": "rss", "unit": "dB"}]
    assert "notes.txt" in cli("info", str(out)).stdout
    # a piece that recorded some of the same messages again: those are kept once
    half = rewrite(rec, tmp_path / "piece2.mcap",
                   edit=lambda m: m.data if m.log_time >= rss.log_time else None)
    merged = tmp_path / "merged.mcap"
    p = cli("info", str(f), str(half), "--merge", str(merged))
    assert p.returncode == 0, p.stderr
    assert len(read_recording(merged).messages) == len(src.messages)
    p = cli("info", str(f), str(half), "--merge", str(merged))
    one_error_line(p, 2, "exists")
    p = cli("info", str(f), "--repair", str(f))
    one_error_line(p, 2, "input files")


@pytest.mark.root
def test_disk_full_fails_the_run_with_the_cause(tmp_path):
    """A tiny file system: the recorder dies of ENOSPC (the run exits non-zero naming it);
    with room for the recording but not the report, the report's failure is the exit."""
    import os

    for size, expect in (("40k", "No space left on device"), ("96k", "report not written")):
        mnt = tmp_path / f"tiny{size}"
        mnt.mkdir()
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                       check=True)
        run_id = f"t-full-{uuid.uuid4().hex[:6]}"
        try:
            steps = "400" if size == "40k" else "3"
            p = cli("run", "--steps", steps, "--pace", "0.01", "--out", str(mnt), "--run-id",
                    run_id, "--quiet", timeout=240)
        finally:
            kill_all(run_id)
            subprocess.run(["umount", "-l", str(mnt)], check=False)
        assert p.returncode != 0, p.stdout[-1500:]
        last = p.stderr.strip().splitlines()[-1]
        assert expect in last and "Traceback" not in p.stderr, p.stderr[-2000:]
        assert not os.path.ismount(mnt)


# -- tracebacks and misleading exits ----------------------------------------------------------
def _wait_file(path, timeout=60):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not Path(path).exists():
        time.sleep(0.01)


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_early_or_mid_run_exits_with_its_code(tmp_path, sig, code):
    for when in ("early", "mid"):
        run_id = f"t-sig-{when}-{uuid.uuid4().hex[:6]}"
        p = subprocess.Popen([*SWARM, "run", "--steps", "100000", "--out", str(tmp_path),
                              "--run-id", run_id, "--quiet", "--no-report"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            if when == "early":
                _wait_file(tmp_path / f"{run_id}.toml")
            else:
                mcap = tmp_path / f"{run_id}.mcap"
                end = time.monotonic() + 60
                while time.monotonic() < end and not (mcap.exists() and
                                                      mcap.stat().st_size > 5000):
                    time.sleep(0.05)
            p.send_signal(sig)
            out, err = p.communicate(timeout=60)
        finally:
            kill_all(run_id)
        assert p.returncode == code, (when, err[-1500:])
        assert "cannot open" not in err and "Traceback" not in err
        assert wait_gone(run_id) == []
        mcap = tmp_path / f"{run_id}.mcap"
        if mcap.exists():
            assert read_recording(mcap).complete


@pytest.mark.parametrize("toml,field", [
    ("[channel]\nd0_m = 1e-9\n", "d0_m"),
    ("[channel]\nsigma_db = 1e-300\n", "sigma_db"),
    ("[channel]\npath_loss_exponent = 1e300\n", "path_loss_exponent"),
    ("[area]\ncenter_m = [1e300, 0.0]\n", "center_m"),
    ("[uavs]\nstarts_m = [[1e300, 0.0]]\n", "starts_m"),
    ("[uavs]\nspeed_mps = 999.0\nperiod_s = 3000.0\n", "speed_mps * period_s"),
    ("x = " + "[" * 3000 + "]" * 3000 + "\n", "nested too deeply"),
])
def test_values_that_pass_types_but_not_physics_exit_2(tmp_path, toml, field):
    f = tmp_path / "s.toml"
    f.write_text(toml)
    one_error_line(cli("sim", "--scenario", str(f), "--quiet"), 2, field)


WIDE = str(Path(__file__).parent / "data" / "wide-swarm.toml")  # thousands of UAVs fit r_max


@pytest.mark.parametrize("args,text", [
    (["sim", "--runs", "1000000", "--steps", "100000"], "GB of memory"),
    (["sim", "--workers", "4096"], "cores"),
    (["sim", "--planner", "exhaustive", "--uavs", "5"], "at most 3 UAVs"),
    (["run", "--planner", "exhaustive", "--uavs", "5"], "at most 3 UAVs"),
    (["run", "--uavs", "5000", "--scenario", WIDE], "GB of memory"),
])
def test_sizes_are_checked_up_front(args, text):
    t = time.monotonic()
    one_error_line(cli(*args, "--quiet"), 2, text)
    assert time.monotonic() - t < 30  # refused, not attempted


@pytest.mark.parametrize("command", ["report", "info"])
def test_a_reader_that_leaves_early_is_not_an_error(run_dir, tmp_path, command):
    _, _, s = run_dir
    args = [*SWARM, command, s["mcap"]] + (["--out", str(tmp_path)] if command == "report"
                                           else [])
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.readline()
    p.stdout.close()  # as `| head -1` does
    err = p.stderr.read().decode()
    p.wait(60)
    assert p.returncode in (0, 141) and "Broken pipe" not in err and "Traceback" not in err, err


# -- foreign tools ---------------------------------------------------------------------------
def test_every_recorded_message_validates_against_its_schema_with_a_standard_validator(run_dir):
    _, _, s = run_dir
    counts = {}
    with open(s["mcap"], "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            if schema is None or schema.encoding != "jsonschema":
                continue
            js = json.loads(schema.data)
            assert js["type"] == "object" and js["$schema"].startswith(
                "http://json-schema.org/draft-07")
            text = json.dumps(js)
            assert "prefixItems" not in text and "$ref" not in text
            jsonschema.Draft7Validator(js).validate(json.loads(message.data))
            counts[kind_of_key(channel.topic) or "alive"] = counts.get(
                kind_of_key(channel.topic) or "alive", 0) + 1
    assert {"rss", "waypoint", "estimate", "truth", "event", "alive"} <= set(counts)


def test_every_schema_passes_foxgloves_parser_rules(run_dir):
    from swarm.kernel.messages import KINDS, json_schema

    for kind in KINDS:  # every kind (control: only in faulted runs)
        assert foxglove_schema_problems(json.loads(json_schema(kind))) == [], kind
    _, _, s = run_dir
    seen = set()
    with open(s["mcap"], "rb") as fh:
        for schema, _channel, _message in make_reader(fh).iter_messages():
            if schema is not None and schema.encoding == "jsonschema" and \
                    schema.name not in seen:
                seen.add(schema.name)
                assert foxglove_schema_problems(json.loads(schema.data)) == [], schema.name
    assert {"swarm.Estimate", "swarm.Event", "swarm.Truth"} <= seen
    # the rules themselves catch what Foxglove rejects
    bad = {"type": "object", "properties": {"P": {"type": "array", "items": {
        "type": "array", "items": {"type": "number"}}}, "detail": {"type": "object"},
        "x": {"type": ["number", "null"]}}}
    assert len(foxglove_schema_problems(bad)) == 3


def test_a_recording_of_the_earlier_wire_shape_is_read_by_every_command(tmp_path):
    """tests/data/recording-0.1.mcap: estimates with nested P and fused pairs, as version
    0.1 recorded them (a replicated run over three hosts)."""
    old = str(Path(__file__).parent / "data" / "recording-0.1.mcap")
    for args in (["info", old], ["export", old, "--out", str(tmp_path / "t")],
                 ["report", old, "--out", str(tmp_path / "r")]):
        p = subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=120)
        assert p.returncode == 0, (args, p.stderr[-2000:])
    # 0.1 recorded no numerics fingerprint: where re-fusing it differs (a machine of another
    # SIMD level than the one that fused it), refusion is unknown (exit 3), never failed
    p = subprocess.run([*SWARM, "check", old, "--json"], capture_output=True, text=True,
                       timeout=120)
    verdict = json.loads(p.stdout)
    assert p.returncode in (0, 3) and not verdict["violations"], p.stdout[-2000:]
    assert all("refusion" in u and "no numerics fingerprint" in u for u in verdict["unknown"])
    assert (p.returncode == 3) == bool(verdict["unknown"])
    from logs import load

    est = load(old).estimates
    assert len(est) == 11 and est["P_xx"].gt(0).all() and est["n_fused"].iloc[-1] == 3
    assert len(load(old).problems) == 0


def test_foxglove_markers_are_seen_at_the_default_view_and_show_the_ellipse(run_dir):
    import numpy as np

    from foxglove_rules import recorded_protobuf

    _, _, s = run_dir
    rec = read_recording(s["mcap"])
    scene = recorded_protobuf(rec, rec.by_topic("/viz/scene")[-1])
    est = [e for e in scene.entities if e.id == "estimate"][0]
    pts = np.array([[p.x, p.y] for p in est.lines[0].points])
    center = np.array([est.spheres[0].pose.position.x, est.spheres[0].pose.position.y])
    semi_minor = np.min(np.linalg.norm(pts - center, axis=1))
    assert est.lines[0].scale_invariant and est.lines[0].thickness >= 2
    # the layout's camera: orthographic, `distance` away, fovy: metres per pixel of an
    # 800-pixel-high 3D panel; every marker at least 5 pixels across there
    import json as js
    from pathlib import Path

    layout = js.loads((Path(__file__).parents[1] / "swarm/view/foxglove_layout.json")
                      .read_text())
    cam = next(c["cameraState"] for c in layout["configById"].values() if "cameraState" in c)
    m_per_px = 2 * cam["distance"] * np.tan(np.radians(cam["fovy"] / 2)) / 800
    source = [e for e in scene.entities if e.id == "source"][0]
    markers = [s.size.x for e in scene.entities for s in e.spheres] + \
        [c.size.x for c in source.cubes]
    assert len(markers) == 5 and min(markers) / m_per_px >= 5, (markers, m_per_px)
    for e in scene.entities:  # translucent where larger than the ellipse: it shows through
        for s in list(e.spheres) + list(e.cubes):
            assert s.size.x / 2 < semi_minor or s.color.a < 1, e.id
        assert [t.text for t in e.texts] and all(t.scale_invariant for t in e.texts), e.id
    assert {t.text for e in scene.entities for t in e.texts} >= {"estimate", "source"}
    assert [e for e in scene.entities if e.id.startswith("uav-")][0].lines[0].points  # trails


def test_payloads_carry_their_encoding_and_the_latest_estimate_answers_a_get(tmp_path):
    import zenoh

    from helpers import Bus

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = start("router", "--listen", ep)
    run_id = f"t-enc-{uuid.uuid4().hex[:8]}"
    run = bus = None
    encodings = []
    try:
        time.sleep(0.5)
        bus = Bus(ep)
        bus.subs.append(bus.session.declare_subscriber(
            f"swarm/{run_id}/**", lambda smp: encodings.append(str(smp.encoding))))
        run = subprocess.Popen([*SWARM, "run", "--connect", ep, "--run-id", run_id, "--steps",
                                "30", "--pace", "0.1", "--out", str(tmp_path), "--quiet",
                                "--no-report"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        got = None
        end = time.monotonic() + 60
        while got is None and time.monotonic() < end:
            for reply in bus.session.get(f"swarm/{run_id}/fusion/estimate", timeout=1.0):
                if reply.ok is not None and json.loads(reply.ok.payload.to_bytes())["step"] > 2:
                    got = reply.ok
            time.sleep(0.2)
        assert got is not None, "no estimate answered the get"
        assert got.encoding == zenoh.Encoding.APPLICATION_JSON
        keys = set()
        end = time.monotonic() + 30  # a wildcard get reaches every queryable: each answers
        while not {"fusion/estimate", "fusion/poses"} <= keys and time.monotonic() < end:
            keys |= {str(r.ok.key_expr).split("/", 2)[2] for r in
                     bus.session.get(f"swarm/{run_id}/**", timeout=1.0) if r.ok is not None}
        assert {"fusion/estimate", "fusion/poses"} <= keys, keys
        run.wait(120)
    finally:
        tear_down(bus, (run, router), run_id, ep)
    assert encodings and set(encodings) == {"application/json"}


def test_the_recorders_memory_for_a_resuming_fusion_reads_both_wire_shapes():
    """What the recorder answers a fusion that resumes with no UAV left: every step's fused
    samples, from today's estimates and from those of the earlier shape alike."""
    from logs.backfill import RunMemory
    from swarm.kernel.messages import Estimate, FusedRef, encode

    new = Estimate(run="r", sender="fusion", step=3, seq=9, estimate=(1.0, 2.0),
                   P_flat=(4.0, 0.5, 0.5, 3.0), information_flat=(1.0, 0.0, 0.0, 1.0),
                   members=[1, 2], fused=[FusedRef(1, 4), FusedRef(2, 5)], estimator="grid",
                   planner="fim")
    data = json.loads(encode(new))
    assert data["P"] == [4.0, 0.5, 0.5, 3.0] and data["fused"][0] == {"uav_id": 1, "seq": 4}
    old = dict(data, step=4, seq=10, P=[[4.0, 0.5], [0.5, 3.0]],
               information=[[1.0, 0.0], [0.0, 1.0]], fused=[[1, 6], [2, 7]])
    m = RunMemory()
    m.take("estimate", encode(new))
    m.take("estimate", json.dumps(old).encode())
    assert json.loads(m.answer())["fused"] == {"3": [[1, 4], [2, 5]], "4": [[1, 6], [2, 7]]}
    from swarm.kernel.messages import decode

    assert decode(json.dumps(old).encode(), Estimate).P == ((4.0, 0.5), (0.5, 3.0))
