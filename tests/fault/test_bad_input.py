"""Hostile input on the bus during a lockstep run: every kind rejected, counted, reported, and
the per-step estimates exactly those of a clean run."""

import json
import subprocess
import time
import uuid

from helpers import SWARM, Bus, kill_all, start, swarm_json
from logs.reader import read_recording
from swarm.kernel.bus import free_port, reliable_publisher

STEPS = 25


def hostile_batch(run_id: str, step: int, last: dict) -> list[tuple[str, bytes, str]]:
    """(key, payload, expected rejection kind) for one step, modelled on UAV 1's last sample."""
    base = dict(last)
    k = f"swarm/{run_id}/uav/1/rss"

    def sample(**changes):
        d = dict(base, step=step, seq=base["seq"] + 10**7)  # 10**7: the test tells its own apart
        d.update(changes)
        return json.dumps(d).encode()

    return [
        (k, b"{not json", "malformed"),
        (k, json.dumps({"run": run_id, "sender": "uav/1"}).encode(), "schema"),
        (k, sample(rss_db="loud"), "schema"),
        (k, sample(rss_db=float("nan")), "non_finite"),  # json writes a bare NaN token
        (k, sample(position=[float("inf"), 0.0]), "non_finite"),  # ... and Infinity
        (k, sample(rss_db=-1.5).replace(b"-1.5", b"1e999"), "non_finite"),  # valid JSON, inf
        (k, sample(rss_db=5000.0), "out_of_range"),
        (k, sample(position=[1e12, 0.0]), "out_of_range"),
        (k, sample(position=[base["position"][0] + 5000.0, base["position"][1]]), "jump"),
        (k, json.dumps(last).encode(), "duplicate"),
        (k, sample(step=step - 3), "stale"),
        (k, sample(step=step + 7), "future"),
        (f"swarm/{run_id}/uav/2/rss", sample(), "spoofed"),
        (f"swarm/{run_id}/uav/99/rss", sample(uav_id=99, sender="uav/99"), "unknown_sender"),
        (k, sample(run="another-run"), "wrong_run"),
    ]


def test_hostile_messages_are_rejected_and_change_nothing(tmp_path, fault_report):
    run_id = f"t-bad-{uuid.uuid4().hex[:8]}"
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = start("router", "--listen", ep)
    bus = None
    run = None
    expected = {}
    # files, not pipes: the services log every rejection, and a full pipe nobody reads
    # would block the run until this loop gave up
    out_f, err_f = open(tmp_path / "run.out", "w+"), open(tmp_path / "run.err", "w+")
    try:
        time.sleep(0.5)
        bus = Bus(ep)
        bus.subscribe(f"swarm/{run_id}/uav/1/rss", "rss")
        bus.subscribe(f"swarm/{run_id}/fusion/estimate", "est")
        run = subprocess.Popen([*SWARM, "run", "--connect", ep, "--run-id", run_id, "--steps",
                                str(STEPS), "--pace", "0.15", "--out", str(tmp_path), "--json",
                                "--trace", "--quiet", "--no-report"],
                               stdout=out_f, stderr=err_f)
        pubs = {}
        last = None
        injected = 0
        end = time.monotonic() + 120
        while run.poll() is None and time.monotonic() < end:
            item = bus.inbox.get(0.05)
            if item is None:
                continue
            tag, payload = item[0], item[2]
            try:
                msg = json.loads(payload)
            except ValueError:
                continue
            if tag == "rss" and msg.get("sender") == "uav/1" and msg.get("seq", 0) < 10**6:
                last = msg
            elif tag == "est" and last is not None and 2 <= msg.get("step", 0) < STEPS - 1:
                for k, data, kind in hostile_batch(run_id, msg["step"] + 1, last):
                    pub = pubs.get(k) or pubs.setdefault(k, reliable_publisher(bus.session, k))
                    pub.put(data)
                    expected[kind] = expected.get(kind, 0) + 1
                    injected += 1
                # garbage for the UAVs too
                for k in (f"swarm/{run_id}/uav/1/waypoint", f"swarm/{run_id}/fusion/estimate"):
                    pub = pubs.get(k) or pubs.setdefault(k, reliable_publisher(bus.session, k))
                    pub.put(b"\x00\xffnot a message")
        run.wait(timeout=120)
        out, err = (open(f.name).read() for f in (out_f, err_f))
        assert run.returncode == 0, err[-2000:]
    finally:
        if bus:
            bus.close()
        if run and run.poll() is None:
            run.kill()
        router.kill()
        kill_all(run_id)
        kill_all(f"127.0.0.1:{port}")
    summary = json.loads(out)
    assert injected > 100
    clean = swarm_json("sim", "--steps", str(STEPS), "--trace", "--quiet")
    assert summary["trace"] == clean["trace"], "hostile input changed the estimates"
    rec = read_recording(summary["mcap"])
    final = json.loads(rec.by_topic("/fusion/estimate")[-1].data)
    got = dict(final["rejected"])
    # the "jump" sample is for the step after the estimate heard; one that arrives after the
    # fusion went past that step (this loop behind, on a loaded machine) is stale first
    assert got.pop("jump", 0) + got["stale"] == expected["jump"] + expected["stale"], \
        (final["rejected"], expected)
    assert final["rejected"].get("jump", 0) > 0, (final["rejected"], expected)
    got.pop("stale")
    assert got == {k: v for k, v in expected.items() if k not in ("jump", "stale")}, \
        (final["rejected"], expected)
    events = [json.loads(m.data) for m in rec.by_topic("/event")]
    reasons = {e["detail"].get("reason") for e in events if e["kind"] == "reject"}
    assert set(expected) <= reasons
    uav_rejects = [e for e in events if e["kind"] == "reject" and e["sender"].startswith("uav/")]
    assert uav_rejects, "the UAVs did not report the garbage they were sent"
    assert summary["lost"] == 0
    from fault.conftest import delivery

    d = delivery(rec)
    for kind, n in sorted(expected.items()):
        fault_report(fault=f"bad input: {kind}", injected=n,
                     rejected=final["rejected"].get(kind, 0), survived=True, **d)
