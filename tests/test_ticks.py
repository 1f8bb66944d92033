"""Each UAV's own word from the fusion (#36: the fan-out N, not N x N): one message a member
a close, on its own keys, small whatever N; taken in the order of the closes it says (Zenoh
swaps messages across keys); a flush that names the message it waits for; and a starting
UAV's questions answered for it alone."""

import json
import subprocess
import time
import uuid

import msgspec
import pytest

from agents.words import Words
from helpers import SWARM, Bus, start, swarm_json, tear_down, wait_gone, wait_token
from logs.mcap_writer import McapRecorder
from logs.reader import read_recording
from logs.recorder import LIVE, BusRecorder
from swarm.kernel.bus import flush, free_port, reliable_publisher
from swarm.kernel.messages import Event, Tick, Waypoint, encode

N, STEPS = 4, 10


@pytest.fixture(scope="module")
def paused_run(tmp_path_factory):
    """A run whose UAV 2 is paused for steps 3-5 (its words queue up while it is stopped)."""
    out = tmp_path_factory.mktemp("run")
    run_id = f"t-ticks-{uuid.uuid4().hex[:8]}"
    faults = out / "faults.toml"
    faults.write_text('[[fault]]\nkind = "pause"\ntarget = "uav/2"\nstep = 3\n'
                      'until_step = 6\n')
    s = swarm_json("run", "--uavs", str(N), "--steps", str(STEPS), "--out", str(out),
                   "--run-id", run_id, "--faults", str(faults), "--pace", "0.05", "--quiet",
                   "--no-report")
    assert wait_gone(run_id) == []
    return s, read_recording(s["mcap"])


def test_every_member_hears_one_small_word_a_close(paused_run):
    s, rec = paused_run
    assert s["check"]["status"] == "ok" and s["lost"] == 0, s["check"]
    words: dict[tuple[int, int], list] = {}
    for m in rec.messages:
        if m.topic.endswith("/waypoint"):
            w = msgspec.json.decode(m.data, type=Waypoint)
            words.setdefault((w.uav_id, w.step - 1), []).append(("wp", len(m.data)))
        elif m.topic.endswith("/tick"):
            t = msgspec.json.decode(m.data, type=Tick)
            if not t.commanded:  # (a repeated tick says its waypoint was sent too)
                words.setdefault((t.uav_id, t.step), []).append(("tick", len(m.data)))
    for j in range(1, N + 1):
        for k in range(0, STEPS + 1):
            got = words.get((j, k), [])
            assert len(got) == 1, (j, k, got)  # a waypoint or a tick, never both
            assert got[0][1] < 400  # bytes: no list of members or samples in it
    # the paused UAV was not fused while stopped: ticks said those closes, and at the end
    # (no next step) every member's word is a tick
    assert words[(2, 4)][0][0] == "tick" and all(words[(j, STEPS)][0][0] == "tick"
                                                   for j in range(1, N + 1))


def test_the_uavs_acknowledgements_name_the_fused_samples(paused_run):
    """What a UAV keeps for a restarted fusion (its history's ``fused``) comes from its own
    words: each names the sample of its own that the estimate of that step lists."""
    _s, rec = paused_run
    acked = {}
    for m in rec.messages:
        if m.topic.endswith(("/waypoint", "/tick")):
            d = msgspec.json.decode(m.data)
            close = d["step"] - 1 if m.topic.endswith("/waypoint") else d["step"]
            if d.get("fused_seq"):
                acked[(d["uav_id"], close)] = d["fused_seq"]
    listed = {}
    for m in rec.messages:
        if m.topic.endswith("/fusion/estimate"):
            d = msgspec.json.decode(m.data)
            for f in d["fused"]:
                listed[(f["uav_id"], d["step"])] = f["seq"]
    assert listed and acked == listed


def _item(msg) -> tuple:
    tag = "wp" if isinstance(msg, Waypoint) else "tick"
    return (tag, "", encode(msg), False, None)


def _tick(step, since=0):
    return Tick(run="r", sender="fusion", step=step, seq=step, uav_id=1, since=since)


def _wp(step, since=0):
    return Waypoint(run="r", sender="fusion", step=step, seq=100 + step, uav_id=1,
                    waypoint=(0.0, 0.0), heading=0.0, since=since)


def test_words_are_taken_in_the_order_of_their_closes():
    w = Words()
    w.add(_item(_tick(4)))  # close 4 came before the waypoint of close 3 (another key)
    assert w.next(expected=3, now=0.0) is None  # close 3's word was sent: waited for
    assert w.wait_s(0.0, 30.0) == pytest.approx(5.0)
    w.add(_item(_wp(4)))  # the waypoint for step 4 says close 3
    assert w.next(expected=3, now=0.1)[0] == "wp"
    assert w.next(expected=4, now=0.1)[0] == "tick"
    assert w.next(expected=5, now=0.1) is None


def test_a_word_after_a_gap_goes_on_when_nothing_was_sent_for_it_or_it_never_came():
    w = Words()
    w.add(_item(_tick(9, since=9)))  # a member again from close 9 (it left and rejoined)
    assert w.next(expected=3, now=0.0)[0] == "tick"
    w.add(_item(_tick(12)))
    assert w.next(expected=10, now=0.0) is None
    assert w.next(expected=10, now=5.1)[0] == "tick"  # lost: on without it, after 5 s
    w.add(_item(_tick(13)))
    assert w.next(expected=0, now=0.0)[0] == "tick"  # a new life takes any word
    w.add(("tick", "", b"garbage", False, None))
    assert w.next(expected=7, now=0.0)[2] == b"garbage"  # handed on, to be refused


def test_a_flush_naming_a_message_is_answered_once_the_recorder_has_it(tmp_path):
    run_id = f"t-flush-{uuid.uuid4().hex[:8]}"
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs, bus = [], None
    try:
        procs.append(start("router", "--listen", ep))
        _listening(port)
        bus = Bus(ep)
        procs.append(start("record", "--run-id", run_id, "--connect", ep, "--output",
                           str(tmp_path / "f.mcap")))
        wait_token(bus.session, f"swarm/{run_id}/alive/recorder/*")
        key = f"swarm/{run_id}/recorder/flush"
        assert flush(bus.session, key, 5.0)  # naming nothing: answered at once
        t = time.monotonic()
        assert not flush(bus.session, key, 1.0, upto=("uav/7", 2))  # not sent yet
        assert time.monotonic() - t >= 0.9
        pub = reliable_publisher(bus.session, f"swarm/{run_id}/event")
        for seq in (1, 2):
            pub.put(encode(Event(run=run_id, sender="uav/7", step=0, seq=seq, kind="join",
                                 text="uav 7 here")))
        assert flush(bus.session, key, 10.0, upto=("uav/7", 2))
        pub.undeclare()
    finally:
        tear_down(bus, procs, run_id)


def test_a_recorder_turn_ends_while_the_bus_still_talks(tmp_path):
    """The recorder's loop writes for a turn, then answers what is asked (flushes, status):
    a loop that wrote until its queue was empty may not answer for as long as a swarm of
    2000 takes to end. A sync writes what was queued before it, not what comes after."""
    run_id = "t-turn"
    rec = McapRecorder(tmp_path / "t.mcap").start()
    loop = BusRecorder(None, rec, run_id)
    n = 20000
    for seq in range(1, n + 1):
        loop.q.put((f"swarm/{run_id}/event", encode(Event(
            run=run_id, sender="uav/7", step=0, seq=seq, kind="loiter", text="x")),
            time.time_ns(), None, LIVE))
    loop.drain(0, 0.01)
    left = loop.q.qsize()
    assert 0 < left < n  # the turn ended with the queue not empty
    assert loop.max_seq["uav/7"] == n - left  # what it wrote, counted
    loop.q.put((f"swarm/{run_id}/event", encode(Event(
        run=run_id, sender="uav/8", step=0, seq=1, kind="loiter", text="x")),
        time.time_ns(), None, LIVE))
    loop.drain_queued()
    assert loop.q.qsize() == 0 and loop.max_seq == {"uav/7": n, "uav/8": 1}
    rec.finish()
    assert len(read_recording(tmp_path / "t.mcap").messages) == n + 1


def test_a_starting_uav_is_answered_for_itself_alone(tmp_path):
    """``fusion/poses?uav=J`` and ``recorder/status?uav=J`` (what a UAV asks as it starts)
    answer for J only: asked whole by each of a thousand starting UAVs, they made the start
    O(N^2); asked without it, whole as before."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    run_id = f"t-ask-{uuid.uuid4().hex[:8]}"
    router = start("router", "--listen", ep)
    run = bus = None
    try:
        _listening(port)
        bus = Bus(ep)
        run = subprocess.Popen([*SWARM, "run", "--connect", ep, "--run-id", run_id, "--steps",
                                "40", "--pace", "0.1", "--out", str(tmp_path), "--quiet",
                                "--no-report"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)

        def ask(key: str) -> dict:
            for reply in bus.session.get(f"swarm/{run_id}/{key}", timeout=2.0):
                if reply.ok is not None:
                    return json.loads(reply.ok.payload.to_bytes())
            return {}

        end = time.monotonic() + 60
        while len(ask("fusion/poses")) < 3 and time.monotonic() < end:
            time.sleep(0.1)  # (until the fusion has every member's pose)
        assert sorted(ask("fusion/poses")) == ["1", "2", "3"]
        one = ask("fusion/poses?uav=2")
        assert list(one) == ["2"] and set(one["2"]) >= {"position", "heading", "seq"}
        assert ask("fusion/poses?uav=9") == {} and len(ask("fusion/poses?uav=x")) == 3
        whole, mine = ask("recorder/status"), ask("recorder/status?uav=2")
        assert {"uav/1", "uav/2", "uav/3", "fusion"} <= set(whole["max_seq"])
        assert "counts" in whole and set(mine) == {"messages", "max_seq"}
        assert list(mine["max_seq"]) == ["uav/2"] and mine["max_seq"]["uav/2"] >= 1
        assert run.wait(120) == 0
    finally:
        tear_down(bus, (run, router), run_id, ep)


def _listening(port: int, timeout: float = 30.0) -> None:
    """Until the router accepts connections (it is up), not a guess of how long it takes."""
    import socket

    end = time.monotonic() + timeout
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.05)
