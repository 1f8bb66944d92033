"""swarm export --format rosbag2: a ROS 2 bag that ``rosbags`` and Foxglove's own decoder
(``@foxglove/rosmsg`` + ``@foxglove/rosmsg2-serialization``, tests/js) read whole, of one real
run recorded in two pieces (its recorder killed at step 3 and started again at step 5)."""

import json
import re
import shutil
import subprocess
import uuid
from collections import Counter
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from helpers import SWARM, swarm_json, wait_gone

ROOT = Path(__file__).resolve().parents[1]
JS = ROOT / "tests" / "js"
KILL_RECORDER = '[[fault]]\nkind = "kill"\ntarget = "recorder"\nstep = 3\nuntil_step = 5\n'
ROS_TOKEN = re.compile(r"^[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*$")  # no '__', no trailing '_'


def cli(*args, timeout=300):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rosbag2")
    (out / "faults.toml").write_text(KILL_RECORDER)
    run_id = f"t-rb2.{uuid.uuid4().hex[:8]}"  # '-' and '.': characters a ROS name has not
    # paced so that the first recorder has closed a chunk or two when it is killed (one a
    # second): the run's messages are then in both pieces, the second backfilled
    s = swarm_json("run", "--steps", "10", "--pace", "0.5", "--out", str(out), "--run-id",
                   run_id, "--faults", str(out / "faults.toml"), "--quiet", "--no-report")
    assert wait_gone(run_id) == []
    assert [Path(p).name for p in s["pieces"]] == [f"{run_id}.mcap", f"{run_id}.2.mcap"]
    s["run_id"] = run_id
    return s


@pytest.fixture(scope="module")
def tables(run):
    from logs import load

    return load(run["pieces"])


@pytest.fixture(scope="module")
def bag(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("bag") / "bag"
    p = cli("export", *run["pieces"], "--format", "rosbag2", "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["bag"] == str(out) and sorted(p.name for p in out.iterdir()) == \
        ["bag.mcap", "metadata.yaml"]
    summary["mcap"] = out / "bag.mcap"
    return summary


@pytest.fixture(scope="module")
def read_back(bag):
    """Every message of the bag, deserialised by rosbags: [(topic, type, log time, msg)]."""
    from rosbags.rosbag2 import Reader

    from logs.rosbag2 import typestore

    ts = typestore()
    with Reader(bag["mcap"].parent) as reader:
        return [(c.topic, c.msgtype, t, ts.deserialize_cdr(raw, c.msgtype))
                for c, t, raw in reader.messages()]


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def expected_topics(tables, run_id: str) -> dict[str, int]:
    """Topic -> messages, from the recording's tables (one row per recorded message)."""
    prefix = "/swarm/" + run_id.replace("-", "_").replace(".", "_")
    want = {f"{prefix}/fusion/estimate": len(tables.estimates),
            f"{prefix}/scene": len(tables.estimates), f"{prefix}/events": len(tables.events),
            f"{prefix}/truth": len(tables.truth)}
    for uav, n in tables.rss.groupby("uav").size().items():
        want[f"{prefix}/uav_{uav}/rss"] = want[f"{prefix}/uav_{uav}/pose"] = int(n)
    for uav, n in tables.waypoints.groupby("uav").size().items():
        want[f"{prefix}/uav_{uav}/waypoint"] = int(n)
    for uav, n in tables.ticks.groupby("uav").size().items():
        want[f"{prefix}/uav_{uav}/tick"] = int(n)
    return want


def estimate_track(tables) -> list[tuple]:
    """The recording's estimates: (x, y, P row by row), floats as recorded."""
    return [(*e.msg.estimate, *e.msg.P_flat) for e in tables.history.estimates()]


def test_rosbags_reads_and_deserialises_every_message(run, tables, bag, read_back):
    counts, track, rss, stamps, scenes, ticks = Counter(), [], [], [], [], []
    for topic, msgtype, t, msg in read_back:
        counts[topic] += 1
        if msgtype == "geometry_msgs/msg/PoseWithCovarianceStamped":
            c = msg.pose.covariance
            assert not c[[i for i in range(36) if i not in (0, 1, 6, 7)]].any()
            track.append((msg.pose.pose.position.x, msg.pose.pose.position.y, *c[[0, 1, 6, 7]]))
        elif msgtype == "swarm_msgs/msg/RssSample":
            rss.append((msg.uav_id, msg.seq, msg.x, msg.y, msg.rss_db, t))
            stamps.append(stamp_ns(msg))
        elif msgtype == "visualization_msgs/msg/MarkerArray":
            scenes.append({m.ns for m in msg.markers})
        elif msgtype == "swarm_msgs/msg/Tick":
            ticks.append((msg.uav_id, msg.step, msg.seq, msg.fused_seq, msg.commanded,
                          stamp_ns(msg)))
    want = expected_topics(tables, run["run_id"])
    assert dict(counts) == want == bag["topics"]
    assert bag["messages"] == sum(want.values())
    assert track == estimate_track(tables)  # exactly the recording's floats, in its order
    r = tables.rss
    assert sorted(rss) == sorted(zip(r["uav"], r["seq"], r["x"], r["y"], r["rss_db"],
                                     r["log_time"].astype("int64")))
    assert sorted(stamps) == sorted(r["t_wall"].astype("int64"))  # the senders' clocks
    assert all("estimate" in s for s in scenes)  # each with the UAVs and truth seen so far
    assert scenes[-1] >= {"uav", "uav_label", "estimate", "source"}
    k = tables.ticks  # the end's word to every member at least
    assert len(k) >= len(set(r["uav"])) and sorted(ticks) == sorted(zip(
        k["uav"], k["step"], k["seq"], k["fused_seq"], k["commanded"], k["t_wall"].astype("int64")))
    assert set(bag["left_out"]) <= {"control", "alive"}  # nothing else without a ROS type


def test_the_bag_is_a_rosbag2_folder_with_ros2msg_schemas(run, bag):
    meta = yaml.safe_load((bag["mcap"].parent / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 8 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["bag.mcap"]
    assert info["message_count"] == bag["messages"]
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"]} == bag["topics"]
    assert info["custom_data"]["swarm.run_id"] == run["run_id"]
    for topic in bag["topics"]:
        assert topic.startswith("/") and all(ROS_TOKEN.match(t) for t in topic[1:].split("/"))
    with open(bag["mcap"], "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        times = [m.log_time for _s, _c, m in reader.iter_messages(log_time_order=False)]
    assert times == sorted(times)  # written in recording order
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    schemas = {s.name: s for s in summary.schemas.values()}
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    for name, s in schemas.items():
        text = s.data.decode()
        # every type a field names is defined below it, under that very name
        fields = set(re.findall(r"^(\w+/\w+)(?:\[\d*\])? \w+", text, flags=re.M))
        defined = set(re.findall(r"^={80}\nMSG: (\S+)$", text, flags=re.M))
        assert fields <= defined, name
    rss = schemas["swarm_msgs/msg/RssSample"].data.decode()
    assert "float64 rss_db" in rss and "MSG: std_msgs/Header" in rss


def test_foxglove_decodes_every_message(tables, bag, run):
    assert shutil.which("node"), "node is missing (bash tests/run installs it)"
    assert (JS / "node_modules" / "@foxglove" / "rosmsg2-serialization").is_dir(), \
        "tests/js/node_modules is missing: bash tests/run installs it (npm install)"
    p = subprocess.run(["node", str(JS / "decode_bag.mjs"), str(bag["mcap"])],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout)
    assert out["topics"] == bag["topics"] == expected_topics(tables, run["run_id"])
    assert set(out["schemas"].values()) == {"ros2msg"}
    assert set(out["encodings"].values()) == {"cdr"}
    got = [(e["x"], e["y"], *(e["covariance"][i] for i in (0, 1, 6, 7)))
           for e in out["estimates"]]
    assert got == estimate_track(tables)
    assert [e["stamp"] for e in out["estimates"]] == \
        [list(divmod(int(e.msg.t_wall * 1e9), 10**9)) for e in tables.history.estimates()]
    r = tables.rss
    assert sorted(map(tuple, out["rss"])) == sorted(zip(r["uav"], r["seq"], r["x"], r["y"],
                                                        r["rss_db"]))
    assert sum(out["markers"].values()) >= 4 * len(tables.estimates)  # estimate, ring...


def bag_keys(read_back) -> dict[str, Counter]:
    """What identifies each message of the bag, by kind (a multiset)."""
    out = {k: Counter() for k in ("rss", "waypoints", "estimates", "events")}
    for topic, msgtype, _t, m in read_back:
        kind = topic.rsplit("/", 1)[1]
        if kind == "rss":
            out["rss"][(m.uav_id, m.seq)] += 1
        elif kind == "waypoint":
            uav = int(topic.split("/")[3].removeprefix("uav_"))
            out["waypoints"][(uav, stamp_ns(m), m.pose.position.x, m.pose.position.y)] += 1
        elif kind == "estimate":
            out["estimates"][(stamp_ns(m), m.pose.pose.position.x)] += 1
        elif kind == "events":
            out["events"][(m.sender, m.seq)] += 1
    return out


def table_keys(t) -> dict[str, Counter]:
    """The same of a recording's tables."""
    ns = lambda col: col.astype("int64")  # noqa: E731
    return {"rss": Counter(zip(t.rss["uav"], t.rss["seq"])),
            "waypoints": Counter(zip(t.waypoints["uav"], ns(t.waypoints["t_wall"]),
                                     t.waypoints["x"], t.waypoints["y"])),
            "estimates": Counter(zip(ns(t.estimates["t_wall"]), t.estimates["x"])),
            "events": Counter(zip(t.events["sender"], t.events["seq"]))}


def test_pieces_of_one_run_are_one_bag_nothing_doubled_or_lost(run, bag, read_back, tmp_path):
    from logs import load

    p = cli("export", *run["pieces"], "--format", "parquet", "--out", str(tmp_path / "pq"),
            "--json")
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)["rows"]
    per_kind = Counter()
    for topic, n in bag["topics"].items():
        per_kind[topic.rsplit("/", 1)[1]] += n
    assert (per_kind["rss"], per_kind["waypoint"], per_kind["estimate"], per_kind["events"],
            per_kind["truth"]) == (rows["rss"], rows["waypoints"], rows["estimates"],
                                   rows["events"], rows["truth"])
    # a message both pieces recorded is in the bag once, and each of either piece is there
    # (as often as the piece that has it most often holds it: the merge's rule)
    pieces = [table_keys(load(p)) for p in run["pieces"]]
    got = bag_keys(read_back)
    for kind in got:
        assert got[kind] == pieces[0][kind] | pieces[1][kind], kind
    assert sum(got["rss"].values()) > 0 and sum(got["events"].values()) > 0
    # a third piece holding again all the second holds adds nothing
    copy = tmp_path / Path(run["pieces"][1]).name.replace(".2.mcap", ".3.mcap")
    shutil.copyfile(run["pieces"][1], copy)
    thrice = cli("export", *run["pieces"], str(copy), "--format", "rosbag2", "--out",
                 str(tmp_path / "thrice"), "--json")
    assert thrice.returncode == 0, thrice.stderr
    assert json.loads(thrice.stdout)["topics"] == bag["topics"]
    # one piece alone: a bag of what it holds
    alone = cli("export", run["pieces"][1], "--format", "rosbag2", "--out",
                str(tmp_path / "one"), "--json")
    assert alone.returncode == 0, alone.stderr
    assert json.loads(alone.stdout)["topics"] == expected_topics(load(run["pieces"][1]),
                                                                 run["run_id"])


def test_a_cut_recording_is_exported_as_far_as_read(run, tmp_path):
    from logs import load

    data = Path(run["pieces"][1]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    p = cli("export", str(cut), "--format", "rosbag2", "--out", str(tmp_path / "bag"),
            "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["complete"] is False and "exported what was read" in p.stderr
    assert 0 < out["messages"] and out["topics"] == expected_topics(load(cut), run["run_id"])


def test_refusals_write_nothing(run, bag, tmp_path):
    piece = run["pieces"][1]
    full = tmp_path / "full"
    full.mkdir()
    (full / "notes.txt").write_text("mine")
    for extra in ([], ["--overwrite"]):  # a folder with other files is never replaced
        p = cli("export", piece, "--format", "rosbag2", "--out", str(full), *extra)
        assert p.returncode == 2 and str(full) in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
    assert [f.name for f in full.iterdir()] == ["notes.txt"]
    again = tmp_path / "again"
    assert cli("export", piece, "--format", "rosbag2", "--out", str(again)).returncode == 0
    p = cli("export", piece, "--format", "rosbag2", "--out", str(again))
    assert p.returncode == 2 and "--overwrite" in p.stderr
    p = cli("export", piece, "--format", "rosbag2", "--out", str(again), "--overwrite",
            "--json")
    assert p.returncode == 0 and json.loads(p.stdout)["messages"] > 0, p.stderr
    assert sorted(f.name for f in tmp_path.iterdir()) == ["again", "full"]  # no leftovers
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    for source, why in ((text, "not an MCAP file"),
                        (bag["mcap"], "not a swarm recording")):  # a bag is no recording
        p = cli("export", str(source), "--format", "rosbag2", "--out", str(tmp_path / "x"))
        assert p.returncode == 2 and why in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("run_id, token", [("t-rb.1", "t_rb_1"), ("run_3", "run_3"),
                                           ("7x", "run_7x"), ("a--b..c-", "a_b_c"),
                                           ("A_-_B", "A_B")])
def test_run_ids_become_ros_name_tokens(run_id, token):
    from logs.rosbag2 import ros_name

    assert ros_name(run_id) == token and ROS_TOKEN.match(token)
