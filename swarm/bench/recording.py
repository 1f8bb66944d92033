"""Benchmarks of recording: the recorder's sustained rate against a bare subscriber fed
the same flood, replay's against a bare publishing loop, bytes per message; each baseline
measured in the same run (raw Zenoh throughput into Python, what the two are held to)."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from swarm.bench.core import Target, benchmark, result, swarm_cli
from swarm.bench.runtime import Router
from swarm.kernel.interpreter import python_module, swarm_command


def count_main(endpoint: str, key: str, count: str) -> int:
    """A bare Python subscriber, the recorder's baseline: each message of ``key`` only
    counted; prints the wall time at which it had ``count`` of them (JSON)."""
    import threading

    from swarm.kernel.bus import make_config, open_session

    session = open_session(make_config("client", connect=[endpoint]))
    got, done, last = [0], threading.Event(), [None]

    def counted(_sample):
        got[0] += 1
        if got[0] == int(count):
            last[0] = time.time()
            done.set()

    sub = session.declare_subscriber(key, counted)
    token = session.liveliness().declare_token(key + "/ready")
    done.wait(120.0)
    print(json.dumps({"received": got[0], "last_wall": last[0]}), flush=True)
    token.undeclare()
    sub.undeclare()
    session.close()
    return 0


def wait_ready(session, key: str, timeout: float = 20.0) -> None:
    """Until a liveliness token on ``key`` is held (a subscriber process declared it)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not any(
            r.ok is not None for r in session.liveliness().get(key, timeout=1.0)):
        time.sleep(0.1)


def flood_messages(run_id: str, count: int) -> list[bytes]:
    from swarm.kernel.messages import RssSample, encode

    return [encode(RssSample(run=run_id, sender="uav/1", step=i, seq=i, t_wall=0.0, uav_id=1,
                             position=(1234.5678 + i, -987.654321), heading=0.123456789,
                             rss_db=-71.23456789)) for i in range(1, count + 1)]


def flood_bare(endpoint: str, count: int) -> float:
    """Seconds until a bare subscriber process had ``count`` samples one publisher sent as
    fast as it can: the raw Zenoh throughput into Python that the recorder is held to."""
    import subprocess

    from swarm.kernel.bus import make_config, open_session, reliable_publisher
    from swarm.kernel.keys import Keys

    run_id = f"bench-raw-{os.urandom(3).hex()}"
    key = Keys(run_id).rss(1)
    counter = subprocess.Popen([*python_module("swarm.bench.recording"), "count", endpoint, key,
                                str(count)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True)
    session = open_session(make_config("client", connect=[endpoint]))
    try:
        wait_ready(session, key + "/ready")
        pub = reliable_publisher(session, key)
        msgs = flood_messages(run_id, count)
        t0 = time.time()
        for m in msgs:
            pub.put(m)
        out, _ = counter.communicate(timeout=150)
    finally:
        session.close()
        if counter.poll() is None:
            counter.kill()
            counter.wait(10)
    res = json.loads(out)
    return res["last_wall"] - t0 if res["last_wall"] else float("nan")


# the recorder writes, indexes and compresses each message a bare subscriber only counts
RECORDER_VS_BARE = 0.04
# replay reads the file, selects and stamps each message a bare loop only puts
REPLAY_VS_BARE = 0.03


@benchmark("recorder")
def bench_recorder(quick: bool):
    """Recorder sustained rate with nothing lost, replay --max rate, bytes per message."""
    count = 20000 if quick else 100000
    with tempfile.TemporaryDirectory() as out, Router() as router:
        path = Path(out) / "flood.mcap"
        t_bare = flood_bare(router.endpoint, count)
        msgs, t_pub, t_all = flood_recorder(router.endpoint, path, count)
        from logs.reader import read_recording

        recorded = len(read_recording(path).by_topic("/rss"))
        rate, raw = count / t_all, float(np.mean([len(m) for m in msgs]))
        rows = [result("recorder_msgs_per_s", rate, "msg/s", baseline=count / t_bare,
                       ratio=rate / (count / t_bare),
                       target=Target(">=", RECORDER_VS_BARE, "x a bare subscriber, lost 0"),
                       also=recorded == count, lost=count - recorded,
                       publisher_msgs_per_s=count / t_pub),
                result("recording_bytes_per_msg", path.stat().st_size / max(recorded, 1),
                       "B/msg", baseline=raw, ratio=path.stat().st_size / max(recorded, 1) / raw,
                       target="(zstd vs. raw JSON)")]
        # replay --max, to the same router (nobody subscribed: the publish path only)
        p = swarm_cli("replay", str(path), "--max", "--json", "--connect", router.endpoint,
                      "--warmup", "0")
        res = json.loads(p.stdout)
        # end to end: read the file, select, publish every message (no subscriber attached)
        e2e = res["published"] / (res["read_s"] + res["wall_s"])
        bare = bare_publish_rate(router.endpoint, msgs)
        rows.append(result("replay_max_msgs_per_s", e2e, "msg/s", baseline=bare,
                           ratio=e2e / bare,
                           target=Target(">=", REPLAY_VS_BARE, "x a bare publishing loop "
                                                               "(read + publish)"),
                           publish_only_msgs_per_s=res["messages_per_s"]))
    return rows


def bare_publish_rate(endpoint: str, msgs: list[bytes]) -> float:
    """Messages a second of a bare loop putting ``msgs`` to the router, nobody subscribed:
    replay's baseline (it reads, selects and paces besides)."""
    from swarm.kernel.bus import make_config, open_session, reliable_publisher
    from swarm.kernel.keys import Keys

    session = open_session(make_config("client", connect=[endpoint]))
    try:
        pub = reliable_publisher(session, Keys(f"bench-pub-{os.urandom(3).hex()}").rss(1))
        t0 = time.perf_counter()
        for m in msgs:
            pub.put(m)
        return len(msgs) / (time.perf_counter() - t0)
    finally:
        session.close()


def flood_recorder(endpoint: str, path: Path, count: int):
    """A real ``swarm record`` on ``endpoint`` sent ``count`` samples as fast as one publisher
    can: (the messages, seconds to publish them, seconds until all were recorded)."""
    import signal
    import subprocess

    from swarm.kernel.bus import make_config, open_session, reliable_publisher
    from swarm.kernel.keys import Keys
    from swarm.runtime.watch import recorder_status

    run_id = f"bench-rec-{os.urandom(3).hex()}"
    rec = subprocess.Popen([*swarm_command(), "record", "--run-id", run_id,
                            "--connect", endpoint, "--output", str(path), "--no-foxglove"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    session = open_session(make_config("client", connect=[endpoint]))
    try:
        keys = Keys(run_id)
        wait_ready(session, keys.alive("recorder", "*"))
        pub = reliable_publisher(session, keys.rss(1))
        msgs = flood_messages(run_id, count)
        t0 = time.perf_counter()
        for m in msgs:
            pub.put(m)
        t_pub = time.perf_counter() - t0
        end = time.monotonic() + 120
        while time.monotonic() < end:
            st = recorder_status(session, keys.recorder_status)
            if st and st["messages"] >= count:
                break
            time.sleep(0.05)
        t_all = time.perf_counter() - t0
    finally:
        session.close()
        rec.send_signal(signal.SIGINT)
        rec.wait(60)
    return msgs, t_pub, t_all


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "count":
        sys.exit(count_main(*sys.argv[2:]))
    print("usage: python -m swarm.bench.recording count ENDPOINT KEY N", file=sys.stderr)
    sys.exit(2)
