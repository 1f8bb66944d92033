"""Every registered fault kind injected for real on this machine and its effect seen (or its
probe seen to refuse it); a kind added from a test module runs through a schedule, chaos and
the timeline without touching anything else.

Link kinds are shown on a real link of a real ``Lab`` (a namespace and its veth pair), with
traffic between the namespace and this one; ``delay`` also through a real Zenoh router, the
round trip growing by twice the delay and shrinking back when healed. Process kinds are shown
in one real run, each on its own UAV, by what the recording says."""

import json
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from helpers import SWARM, swarm_json, wait_gone
from logs.reader import read_recording
from swarm.runtime.faults import kinds as registry
from swarm.runtime.faults.chaos import generate
from swarm.runtime.faults.netns import Lab, leftovers
from swarm.runtime.faults.schedule import parse

HERE = Path(__file__).resolve().parent
PROCESS_EFFECTS = {"kill", "stop", "pause", "partition", "inject"}  # seen in one run
LINK_EFFECTS = {"partition", "loss", "bandwidth", "delay"}  # seen on a real link
REALTIME_EFFECTS = {"clock"}  # tests/fault/test_schedules.py::test_clock_skew_* (real time)
MESSAGE_EFFECTS = {"drop", "duplicate", "reorder", "late"}  # seen in one run, below
HOST_EFFECTS = {"crash"}  # tests/hosts/test_hosts.py (a lab of hosts over ssh)


def test_every_registered_kind_has_an_effect_test():
    assert set(registry.names()) == (PROCESS_EFFECTS | LINK_EFFECTS | REALTIME_EFFECTS |
                                     MESSAGE_EFFECTS | HOST_EFFECTS)


# -- link kinds on a real link ------------------------------------------------------------
class Host:
    """The part of a FaultHost the link kinds use."""

    def __init__(self, lab):
        self.lab = lab


def fault(kind: str, **params):
    entry = {"kind": kind, "target": "uav/1", "step": 2, "until_step": 3, **params}
    return parse({"fault": [entry]}, uavs=1, steps=4, realtime=False).faults[0]


def ns_python(lab, code: str, timeout: float = 60) -> str:
    p = subprocess.run(lab.exec_argv("uav-1", [sys.executable, "-c", code]),
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


@pytest.fixture
def lab():
    if os.geteuid() != 0:
        pytest.fail("link kinds need root (network namespaces): run the tests as root")
    prefix = f"swk{uuid.uuid4().hex[:5]}"
    lab = Lab(prefix, ["uav-1"], seed=os.getpid(), relayed=True).create()
    try:
        yield lab
    finally:
        lab.close()
        assert leftovers(prefix) == []


def echo_server(host: str, udp: bool = False):
    """A TCP (or UDP) echo server on ``host`` in this namespace; its port."""
    kind = socket.SOCK_DGRAM if udp else socket.SOCK_STREAM
    srv = socket.socket(socket.AF_INET, kind)
    srv.bind((host, 0))
    stop = threading.Event()

    def serve_udp():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                data, addr = srv.recvfrom(2048)
                srv.sendto(data, addr)
            except OSError:
                continue

    def serve_tcp():
        srv.listen()
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            threading.Thread(target=pump, args=(conn,), daemon=True).start()

    def pump(conn):
        with conn:
            while data := conn.recv(65536):
                conn.sendall(data)

    threading.Thread(target=serve_udp if udp else serve_tcp, daemon=True).start()
    return srv.getsockname()[1], stop


UDP_PROBE = """
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.settimeout(0.05)
got = 0
for i in range(200):
    try:  # a packet the OUTPUT chain drops is EPERM here
        s.sendto(b"x", ({host!r}, {port}))
        s.recvfrom(16); got += 1
    except OSError:
        pass
print(got)
"""

TCP_SEND = """
import socket, time
s = socket.create_connection(({host!r}, {port}), timeout=5)
data = b"x" * {size}
t = time.perf_counter(); s.sendall(data); n = 0
while n < len(data):
    n += len(s.recv(65536))
print(time.perf_counter() - t)
"""

TCP_CONNECT = """
import socket
try:
    socket.create_connection(({host!r}, {port}), timeout=1.5).close(); print("up")
except OSError:
    print("down")
"""


def test_partition_hard_and_silent_cut_the_link_and_heal(lab):
    here = lab.router_address("uav-1")
    port, stop = echo_server(here)
    try:
        probe = TCP_CONNECT.format(host=here, port=port)
        assert ns_python(lab, probe) == "up"
        for mode in ("hard", "silent"):
            f = fault("partition", mode=mode)
            kind = registry.get("partition")
            kind.apply(Host(lab), f, "uav/1", None)
            assert ns_python(lab, probe) == "down", mode
            kind.heal(Host(lab), f, "uav/1")
            assert ns_python(lab, probe) == "up", mode
    finally:
        stop.set()


def test_loss_drops_a_share_of_packets_and_heals(lab):
    here = lab.router_address("uav-1")
    port, stop = echo_server(here, udp=True)
    try:
        probe = UDP_PROBE.format(host=here, port=port)
        assert int(ns_python(lab, probe)) >= 195
        f, kind = fault("loss", percent=50), registry.get("loss")
        kind.apply(Host(lab), f, "uav/1", None)
        lossy = int(ns_python(lab, probe))  # 50 % each way: ~25 % come back
        assert 15 <= lossy <= 110, lossy
        kind.heal(Host(lab), f, "uav/1")
        assert int(ns_python(lab, probe)) >= 195
    finally:
        stop.set()


def test_bandwidth_limits_the_link_and_heals(lab):
    here = lab.router_address("uav-1")
    port, stop = echo_server(here)
    try:
        send = TCP_SEND.format(host=here, port=port, size=48_000)
        fast = float(ns_python(lab, send))
        f, kind = fault("bandwidth", kbit=512), registry.get("bandwidth")
        kind.apply(Host(lab), f, "uav/1", None)
        slow = float(ns_python(lab, send))  # 384 kbit at 512 kbit/s: ~0.75 s
        kind.heal(Host(lab), f, "uav/1")
        again = float(ns_python(lab, send))
        assert slow > 0.4 and slow > 5 * fast and again < slow / 3, (fast, slow, again)
    finally:
        stop.set()


ZENOH_RTT = """
import statistics, time, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", '["{endpoint}"]')
conf.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(conf)
rtts = []
for i in range(12):
    t = time.perf_counter()
    replies = list(s.get("{key}", timeout=10.0))
    assert replies and replies[0].ok is not None, replies
    rtts.append(time.perf_counter() - t)
print(statistics.median(rtts[2:]))
s.close()
"""


def test_delay_grows_the_round_trip_through_the_router_and_heals(lab, tmp_path):
    """A querier in the namespace, a queryable here, a real router between them: the get's
    round trip grows by twice the delay (once each way) and comes back when healed."""
    import zenoh

    from swarm.kernel.bus import free_port

    here = lab.router_address("uav-1")
    port = free_port()
    router = subprocess.Popen([*SWARM, "router", "--listen", f"tcp/127.0.0.1:{port}",
                               "--listen", f"tcp/{here}:{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    key = f"t/delay/{uuid.uuid4().hex[:6]}"
    try:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        for _ in range(100):
            try:
                session = zenoh.open(conf)
                break
            except Exception:
                time.sleep(0.1)
        answer = session.declare_queryable(key, lambda q: q.reply(key, b"pong"))
        probe = ZENOH_RTT.format(endpoint=lab.endpoint("uav-1", port), key=key)
        before = float(ns_python(lab, probe))
        f, kind = fault("delay", ms=150), registry.get("delay")
        kind.apply(Host(lab), f, "uav-1".replace("-", "/"), None)
        during = float(ns_python(lab, probe))
        kind.heal(Host(lab), f, "uav/1")
        after = float(ns_python(lab, probe))
        # 150 ms each way: no round trip can be shorter than 0.3 s while it lasts, however
        # loaded the machine (a loaded one inflates the baseline, seen at 43 ms); the growth
        # is the delay's, not load's; healed, the delay is gone
        assert during >= 0.29 and 0.15 <= during - before <= 0.6, (before, during)
        assert after < during - 0.15, (before, during, after)
        answer.undeclare()
        session.close()
    finally:
        router.terminate()
        router.wait(10)


# -- process kinds in one real run --------------------------------------------------------
PROCESS_SCHEDULE = """
[[fault]]
step = 3
kind = "kill"
target = "uav/1"
until_step = 5

[[fault]]
step = 3
kind = "stop"
target = "uav/2"
until_step = 5

[[fault]]
step = 3
kind = "pause"
target = "uav/3"
until_step = 5

[[fault]]
step = 3
kind = "partition"
target = "uav/4"
until_step = 5

[[fault]]
step = 3
kind = "inject"
target = "uav/5"
input = "jump"
count = 3
"""


@pytest.fixture(scope="module")
def process_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("kinds")
    sched = out / "faults.toml"
    sched.write_text(PROCESS_SCHEDULE)
    run_id = f"t-kinds-{uuid.uuid4().hex[:8]}"
    s = swarm_json("run", "--uavs", "5", "--steps", "8", "--out", str(out), "--run-id",
                   run_id, "--faults", str(sched), "--quiet", "--no-report")
    assert wait_gone(run_id) == []
    return s, read_recording(s["mcap"])


def fused_steps(rec, uav: int) -> set[int]:
    out = set()
    for m in rec.by_topic("/fusion/estimate"):
        d = json.loads(m.data)
        if any(f["uav_id"] == uav for f in d["fused"]):
            out.add(d["step"])
    return out


@pytest.mark.parametrize("kind,uav", [("kill", 1), ("stop", 2), ("pause", 3),
                                      ("partition", 4)])
def test_a_process_kind_takes_its_uav_out_of_its_window_only(process_run, kind, uav):
    s, rec = process_run
    steps = fused_steps(rec, uav)
    assert {1, 2, 5, 6, 7, 8} <= steps and not {3, 4} & steps, (kind, sorted(steps))


def test_inject_forgeries_are_rejected_and_named(process_run):
    s, rec = process_run
    rejects = [json.loads(m.data) for m in rec.by_topic("/event")
               if json.loads(m.data)["kind"] == "reject"]
    assert rejects and fused_steps(rec, 5) == set(range(1, 9))
    events = [json.loads(m.data) for m in rec.by_topic("/event")]
    fault = [e for e in events if e["kind"] == "fault" and e["detail"]["action"] == "inject"]
    assert fault and fault[0]["detail"].get("lane") is None  # drawn as a mark


def test_the_process_run_checks_ok(process_run):
    s, rec = process_run
    p = subprocess.run([*SWARM, "check", s["mcap"], "--json"], capture_output=True,
                       text=True, timeout=120)
    v = json.loads(p.stdout)
    assert p.returncode == 0 and v["status"] == "ok", v["violations"] + v["unknown"]


def test_the_tables_of_a_faulted_run_add_up_to_its_bus_messages(process_run):
    """Every message on a run's bus keys is a row of exactly one table (the controls of the
    barriers included), or of ``problems``."""
    from logs import load
    from swarm.kernel.messages import kind_of_key

    s, rec = process_run
    t = load(s["mcap"])
    assert {"barrier", "resume"} <= set(t.controls["action"])
    bus = sum(1 for m in rec.messages if kind_of_key(m.topic) is not None)
    rows = sum(len(getattr(t, name)) for name in ("rss", "estimates", "waypoints", "ticks",
                                                  "events", "controls", "truth"))
    assert rows + len(t.problems) == bus


# -- a kind of one's own ------------------------------------------------------------------
def toy_env() -> dict:
    return {**os.environ, "SWARM_FAULT_KINDS": "toy_kinds",
            "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}


def test_a_toy_kind_runs_through_schedule_run_check_and_timeline(tmp_path):
    sched = tmp_path / "toy.toml"
    sched.write_text('[[fault]]\nstep = 2\nkind = "tag"\nlabel = "red"\ntarget = "uav/1"\n'
                     'until_step = 4\n')
    run_id = f"t-toy-{uuid.uuid4().hex[:8]}"
    p = subprocess.run([*SWARM, "run", "--steps", "6", "--out", str(tmp_path), "--run-id",
                        run_id, "--faults", str(sched), "--quiet", "--json"],
                       capture_output=True, text=True, timeout=300, env=toy_env())
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    kinds = [e["kind"] for e in s["events"]]
    assert "tagged" in kinds and "untagged" in kinds
    assert (tmp_path / f"{run_id}_timeline.png").exists()
    from logs.history import History
    from logs.timeline import fault_windows

    (w,) = fault_windows(History.of(read_recording(s["mcap"])))
    assert (w.kind, w.lane, w.color) == ("tag", "degraded", "#00897b") and w.t_heal
    q = subprocess.run([*SWARM, "check", s["mcap"]], capture_output=True, text=True,
                       timeout=120, env=toy_env())
    assert q.returncode == 0, q.stdout[-2000:]


def test_a_toy_kind_is_drawn_by_chaos_and_validated_like_the_others(tmp_path, monkeypatch):
    sys.path.insert(0, str(HERE))
    try:
        import toy_kinds  # registers tag and flux in this process
    finally:
        sys.path.remove(str(HERE))
    assert registry.get("tag") is registry.KINDS[toy_kinds.Tag.name]
    entries = [e for seed in range(30) for e in generate(seed, uavs=3, steps=20,
                                                         kinds=["tag", "pause"])]
    tags = [e for e in entries if e["kind"] == "tag"]
    assert tags and all(e["label"] in ("red", "blue") and "until_step" in e for e in tags)
    bad = tmp_path / "bad.toml"
    bad.write_text('[[fault]]\nstep = 2\nkind = "tag"\nlabel = "green"\ntarget = "uav/1"\n'
                   'until_step = 3\n')
    p = subprocess.run([*SWARM, "run", "--steps", "5", "--faults", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=60,
                       env=toy_env())
    assert p.returncode == 2 and "label 'green' is not one of red, blue" in p.stderr


def test_a_kind_this_machine_cannot_inject_is_refused_up_front(tmp_path):
    f = tmp_path / "flux.toml"
    f.write_text('[[fault]]\nstep = 2\nkind = "flux"\ntarget = "uav/1"\n')
    for cmd in (["run", "--steps", "5", "--faults", str(f), "--out", str(tmp_path / "o")],
                ["chaos", "--kinds", "flux", "--runs", "1", "--out", str(tmp_path / "c")]):
        p = subprocess.run([*SWARM, *cmd], capture_output=True, text=True, timeout=60,
                           env=toy_env())
        assert p.returncode == 2 and "needs a flux capacitor" in p.stderr, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
    assert not list((tmp_path / "o").glob("*.mcap"))


# -- message kinds in one real run --------------------------------------------------------
MESSAGE_SCHEDULE = """
[[fault]]
step = 2
kind = "drop"
percent = 100
target = "uav/1"
until_step = 4

[[fault]]
step = 2
kind = "duplicate"
target = "uav/2"
until_step = 4

[[fault]]
step = 5
kind = "late"
steps = 1
target = "uav/3"
until_step = 7

[[fault]]
step = 5
kind = "reorder"
window = 2
target = "uav/1"
until_step = 7
"""


def test_message_kinds_act_on_samples_as_they_enter_the_fusion(tmp_path):
    sched = tmp_path / "messages.toml"
    sched.write_text(MESSAGE_SCHEDULE)
    run_id = f"t-msg-{uuid.uuid4().hex[:8]}"
    s = swarm_json("run", "--steps", "8", "--out", str(tmp_path), "--run-id", run_id,
                   "--faults", str(sched), "--quiet", "--no-report")
    rec = read_recording(s["mcap"])
    events = [json.loads(m.data) for m in rec.by_topic("/event")]
    done = {(e["detail"]["action"], e["detail"]["uav"]) for e in events
            if e["kind"] == "message-fault"}
    assert done == {("drop", 1), ("duplicate", 2), ("late", 3), ("reorder", 1)}
    # dropped: uav 1 not fused at 2-3; late: uav 3 not at 5-6 (its samples came a step late
    # and were refused as stale); reordered (window 2): uav 1's step-6 sample on time, its
    # step-5 one after it, stale; duplicated: fused once, the copy refused
    assert not {2, 3} & fused_steps(rec, 1) and {1, 4, 6} <= fused_steps(rec, 1)
    assert not {5, 6} & fused_steps(rec, 3) and {4, 7} <= fused_steps(rec, 3)
    assert {2, 3} <= fused_steps(rec, 2)
    reasons = {e["detail"]["reason"] for e in events if e["kind"] == "reject"}
    assert {"duplicate", "stale"} <= reasons
    p = subprocess.run([*SWARM, "check", s["mcap"]], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stdout[-2000:]
