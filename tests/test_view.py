"""The viewer in a real browser (headless Chromium) during a real ``swarm run``, its
Foxglove server through a real client of the Foxglove WebSocket protocol, recordings played
back, bad input, and a viewer on another "machine" (network namespaces)."""

import asyncio
import base64
import json
import re
import struct
import subprocess
import time
import urllib.request
import uuid

import pytest

from helpers import SWARM, chromium, kill_all, start, wait_gone
from swarm.kernel.bus import free_port


def state(port: int) -> dict:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/state.json", timeout=5) as r:
        return json.loads(r.read())


def wait_state(port: int, predicate, timeout: float = 90.0) -> dict:
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        try:
            last = state(port)
            if predicate(last):
                return last
        except OSError:
            pass
        time.sleep(0.2)
    raise TimeoutError(f"viewer state never matched: {last}")


def dom(url: str, until: str = r'id="step">\d+<', tries: int = 5, **kw) -> str:
    """The page's DOM once it shows ``until``: the page fills itself from a WebSocket, whose
    first message can come after Chromium's virtual-time budget on a loaded machine, so a
    dump without it is taken again (with a longer budget) rather than judged."""
    budget = kw.pop("budget_ms", 3000)
    for _ in range(tries):
        p = chromium(url, "--dump-dom", budget_ms=budget, **kw)
        assert p.returncode == 0, p.stderr[-2000:]
        if re.search(until, p.stdout):
            break
        budget *= 2
    return p.stdout


def page_step(html: str) -> int:
    return int(re.search(r'id="step">(\d+)<', html).group(1))


def trails(html: str) -> dict[int, int]:
    return {int(a): int(b) for a, b in re.findall(r'data-uav="(\d+)" data-trail="(\d+)"', html)}


@pytest.fixture
def live_run(tmp_path):
    http, fox = free_port(), free_port()
    run_id = f"t-view-{uuid.uuid4().hex[:8]}"
    p = subprocess.Popen([*SWARM, "run", "--steps", "200", "--pace", "0.15", "--out",
                          str(tmp_path), "--run-id", run_id, "--view", "--view-http",
                          f"127.0.0.1:{http}", "--view-foxglove", f"127.0.0.1:{fox}", "--quiet",
                          "--no-report", "--json"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        yield {"http": http, "fox": fox, "run_id": run_id, "proc": p, "out": tmp_path}
    finally:
        if p.poll() is None:
            p.send_signal(2)
            try:
                p.wait(60)
            except subprocess.TimeoutExpired:
                p.kill()
        kill_all(run_id)
        assert wait_gone(run_id) == []


def test_the_page_in_a_real_browser_during_a_real_run(live_run, tmp_path):
    http = live_run["http"]
    wait_state(http, lambda s: (s["step"] or 0) >= 6)
    first = dom(f"http://127.0.0.1:{http}/", until=r'id="uav-count">3<')
    assert re.search(r'id="uav-count">3<', first)
    k1 = page_step(first)
    assert k1 >= 6
    t = trails(first)
    assert sorted(t) == [1, 2, 3]
    # opened mid-run, it has the whole trail so far, not only what came after it connected
    assert all(n >= k1 - 1 for n in t.values()), t
    assert "following run" in first
    wait_state(http, lambda s: s["step"] >= k1 + 4)
    second = dom(f"http://127.0.0.1:{http}/")
    assert page_step(second) > k1  # the step advances
    shot = tmp_path / "page.png"
    p = chromium(f"http://127.0.0.1:{http}/", f"--screenshot={shot}", "--window-size=1400,900")
    assert p.returncode == 0 and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image
    import numpy as np

    img = matplotlib.image.imread(shot)
    colors = {tuple(c) for c in (img[::7, ::7, :3] * 255).astype(int).reshape(-1, 3)}
    assert len(colors) > 50, "the screenshot is (nearly) blank"
    s = state(http)
    assert set(s) >= {"run", "step", "members", "estimate", "P", "error_m", "rejected"}
    assert sorted(map(int, s["members"])) == [1, 2, 3] and s["error_m"] is not None
    live_run["proc"].send_signal(2)
    out, _ = live_run["proc"].communicate(timeout=60)
    summary = json.loads(out)
    from logs.reader import read_recording

    senders = {json.loads(m.data).get("sender") for m in read_recording(summary["mcap"]).messages
               if m.topic.startswith("swarm/") and "/alive/" not in m.topic}
    assert senders == {"launcher", "fusion", "uav/1", "uav/2", "uav/3"}  # the viewer only listens
    np.testing.assert_equal(bool(summary["complete"]), True)


async def foxglove_scene(port: int, timeout: float = 30.0):
    import websockets

    from foxglove_rules import protobuf_class

    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1"]) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        channels, info = {}, None
        end = time.monotonic() + timeout
        while "/viz/scene" not in channels or not any(t.endswith("/fusion/estimate")
                                                      for t in channels):
            msg = json.loads(await asyncio.wait_for(ws.recv(), end - time.monotonic()))
            if msg["op"] == "serverInfo":
                info = msg
            elif msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        scene = channels["/viz/scene"]
        est = next(c for t, c in channels.items() if t.endswith("/fusion/estimate"))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": scene["id"]}, {"id": 2, "channelId": est["id"]}]}))
        cls = protobuf_class(scene["schemaName"], base64.b64decode(scene["schema"]))
        got = {}
        while len(got) < 2:
            m = await asyncio.wait_for(ws.recv(), end - time.monotonic())
            if isinstance(m, bytes) and m[0] == 0x01:  # messageData
                sub, _t = struct.unpack_from("<IQ", m, 1)
                got[sub] = m[13:]
        return info, scene, est, cls.FromString(got[1]), json.loads(got[2])


def test_the_foxglove_server_speaks_its_protocol(live_run):
    wait_state(live_run["http"], lambda s: (s["step"] or 0) >= 3)
    info, scene_ch, est_ch, scene, estimate = asyncio.run(foxglove_scene(live_run["fox"]))
    assert info["name"] == "swarm view"
    assert scene_ch["encoding"] == "protobuf" and scene_ch["schemaName"] == "foxglove.SceneUpdate"
    ids = {e.id for e in scene.entities}
    assert {"uav-1", "uav-2", "uav-3", "estimate", "source"} <= ids
    assert est_ch["encoding"] == "json" and est_ch["schemaEncoding"] == "jsonschema"
    schema = json.loads(est_ch["schema"])
    assert schema["type"] == "object"
    import jsonschema

    jsonschema.Draft7Validator(schema).validate(estimate)


def test_a_recording_played_back_on_the_same_page(tmp_path):
    run_id = f"t-vrec-{uuid.uuid4().hex[:8]}"
    from helpers import swarm_json

    s = swarm_json("run", "--steps", "12", "--out", str(tmp_path), "--run-id", run_id,
                   "--quiet", "--no-report")
    http = free_port()
    viewer = start("view", s["mcap"], "--http", f"127.0.0.1:{http}", "--no-foxglove")
    try:
        st = wait_state(http, lambda st: st["step"] == 12, timeout=30)
        assert st["mode"] == "recording"
        html = dom(f"http://127.0.0.1:{http}/")
        assert page_step(html) == 12 and 'id="play"' in html and 'id="speed"' in html
        assert re.search(r'id="slider"[^>]*max="13"', html)  # the prior and 12 steps
        assert ">recording<" in html
        assert re.search(r'<button id="live"[^>]*hidden', html)  # nothing newer to follow
        assert "u-cursor-x" in html and "u-cursor-y" not in html  # no stray dashed line
        with urllib.request.urlopen(f"http://127.0.0.1:{http}/foxglove-layout.json",
                                    timeout=10) as r:
            layout = json.loads(r.read())
        raw = [c for k, c in layout["configById"].items() if k.startswith("RawMessages!")]
        assert raw and all(c["topicPath"] == f"swarm/{run_id}/fusion/estimate" for c in raw)
    finally:
        viewer.terminate()
        viewer.wait(10)


def test_a_recording_played_to_foxglove_under_its_playback_control(tmp_path):
    """``swarm view FILE.mcap``: a plain Foxglove client that only subscribes gets the
    recording's scenes and estimates from its start; the server offers Foxglove's playback
    control over the file's time range and says the playback time as it goes."""
    from helpers import swarm_json

    s = swarm_json("run", "--steps", "8", "--out", str(tmp_path), "--run-id",
                   f"t-vfox-{uuid.uuid4().hex[:6]}", "--quiet", "--no-report")
    http, fox = free_port(), free_port()
    viewer = start("view", s["mcap"], "--http", f"127.0.0.1:{http}", "--foxglove",
                   f"127.0.0.1:{fox}")
    try:
        wait_state(http, lambda st: st["step"] == 8, timeout=30)
        info, scene_ch, est_ch, scene, estimate = asyncio.run(foxglove_scene(fox))
        assert {"playbackControl", "time"} <= set(info["capabilities"])
        from logs.reader import read_recording

        played = sorted(m.log_time for m in read_recording(s["mcap"]).messages
                        if m.topic.startswith(("/viz/", "swarm/")) and "/alive/" not in m.topic)
        ns = lambda t: t["sec"] * 10**9 + t["nsec"]  # noqa: E731
        assert (ns(info["dataStartTime"]), ns(info["dataEndTime"])) == (played[0], played[-1])
        assert "estimate" in {e.id for e in scene.entities}
        assert estimate["step"] == 0 and estimate["sender"] == "fusion"  # from its start
    finally:
        viewer.terminate()
        viewer.wait(10)


def test_bad_input_a_busy_port_and_a_run_that_does_not_exist(tmp_path):
    import socket

    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    try:
        p = subprocess.run([*SWARM, "view", "--http", f"127.0.0.1:{port}", "--no-foxglove"],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and f"127.0.0.1:{port}: the port is in use" in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1
        p = subprocess.run([*SWARM, "run", "--view", "--view-http", f"127.0.0.1:{port}",
                            "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and "the port is in use" in p.stderr
        assert not list(tmp_path.glob("*.mcap"))
    finally:
        busy.close()
    router_port, http = free_port(), free_port()
    router = start("router", "--listen", f"tcp/127.0.0.1:{router_port}")
    viewer = start("view", "--run-id", "no-such-run", "--connect",
                   f"tcp/127.0.0.1:{router_port}", "--http", f"127.0.0.1:{http}",
                   "--no-foxglove")
    try:
        st = wait_state(http, lambda st: "no run" in st["status"], timeout=30)
        assert st["step"] is None
        html = dom(f"http://127.0.0.1:{http}/", until="no run 'no-such-run'")
        assert "no run 'no-such-run' on this router" in html
    finally:
        for p in (viewer, router):
            p.terminate()
            p.wait(10)
        kill_all(f"127.0.0.1:{router_port}")


def test_a_stalled_page_slows_nobody(live_run):
    """A client that connects and never reads: the run and another page go on."""
    import socket

    http = live_run["http"]
    wait_state(http, lambda s: (s["step"] or 0) >= 2)
    stalled = socket.create_connection(("127.0.0.1", http))
    stalled.sendall(b"GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade"
                    b"\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                    b"Sec-WebSocket-Version: 13\r\n\r\n")
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    try:
        k = state(http)["step"]
        wait_state(http, lambda s: s["step"] >= k + 10, timeout=60)
        html = dom(f"http://127.0.0.1:{http}/")
        assert page_step(html) >= k + 10
    finally:
        stalled.close()


@pytest.mark.root
def test_a_viewer_on_another_machine(tmp_path):
    """Router, run and viewer each in their own network namespace (198.18.0.0/15)."""
    from fault.netns import Hosts, leftovers

    prefix = f"sv{uuid.uuid4().hex[:5]}"
    run_id = f"t-vnet-{uuid.uuid4().hex[:6]}"
    hosts = Hosts(prefix, ["runner", "viewer"])
    procs = []
    try:
        hosts.create()

        def launch(name, *argv):
            procs.append(subprocess.Popen(hosts.exec_argv(name, [*SWARM, *argv]),
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))

        launch("router", "router", "--listen", "tcp/0.0.0.0:7447")
        time.sleep(1.0)
        launch("viewer", "view", "--run-id", run_id, "--connect", "tcp/router:7447",
               "--http", "127.0.0.1:8080", "--no-foxglove")
        launch("runner", "run", "--connect", "tcp/router:7447", "--run-id", run_id,
               "--steps", "300", "--pace", "0.1", "--out", str(tmp_path), "--quiet",
               "--no-report")
        html = ""
        end = time.monotonic() + 90
        while time.monotonic() < end:
            html = dom("http://127.0.0.1:8080/", tries=1, wrap=hosts.exec_argv("viewer", []))
            if re.search(r'id="step">([5-9]|\d\d+)<', html):
                break
            time.sleep(1.0)
        assert re.search(r'id="uav-count">3<', html), html[-2000:]
        assert page_step(html) >= 5
    finally:
        for p in reversed(procs):
            p.send_signal(2)
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        kill_all(run_id)
        hosts.close()
    assert leftovers(prefix) == []
