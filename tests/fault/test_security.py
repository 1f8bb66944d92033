"""--secure: TLS everywhere, per-process certificates, access control by certificate."""

import json
import subprocess
import time
import uuid

import pytest
import zenoh

from helpers import SWARM, kill_all, swarm_json, wait_gone
from logs.reader import read_recording
from swarm.kernel.bus import make_config


def test_secure_run_equals_sim_and_loses_nothing(tmp_path):
    run_id = f"t-sec-{uuid.uuid4().hex[:8]}"
    try:
        s = swarm_json("run", "--secure", "--steps", "10", "--out", str(tmp_path), "--run-id",
                       run_id, "--trace", "--quiet", "--no-report")
    finally:
        assert wait_gone(run_id) == []
    sim = swarm_json("sim", "--steps", "10", "--trace", "--quiet")
    assert s["trace"] == sim["trace"] and s["lost"] == 0
    certs = tmp_path / "certs" / run_id
    router_conf = json.loads((certs / "router.json5").read_text())
    assert router_conf["access_control"]["default_permission"] == "deny"
    assert router_conf["listen"]["endpoints"][0].startswith("tls/")
    assert (certs / "uav-1.key").stat().st_mode & 0o077 == 0  # keys are private


def _session_receives(conf, key: str, seconds: float) -> int:
    got = []
    s = zenoh.open(conf)
    try:
        sub = s.declare_subscriber(key, lambda sample: got.append(1))
        time.sleep(seconds)
        sub.undeclare()
    finally:
        s.close()
    return len(got)


def test_strangers_get_nothing_and_a_uav_publishes_only_on_its_own_keys(tmp_path, fault_report):
    run_id = f"t-acl-{uuid.uuid4().hex[:8]}"
    p = subprocess.Popen([*SWARM, "run", "--secure", "--steps", "80", "--pace", "0.1", "--out",
                          str(tmp_path), "--run-id", run_id, "--json", "--quiet", "--no-report"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        certs = tmp_path / "certs" / run_id
        end = time.monotonic() + 60
        while not (tmp_path / f"{run_id}.mcap").exists() and time.monotonic() < end:
            time.sleep(0.2)
        time.sleep(2.0)
        router_conf = json.loads((certs / "router.json5").read_text())
        endpoint = router_conf["listen"]["endpoints"][0]
        port = endpoint.rsplit(":", 1)[1]
        # 1. no certificate at all (TLS, trusting the CA): the router refuses the link
        anon = make_config("client", connect=[endpoint], extra={
            "transport/link/tls/root_ca_certificate": str(certs / "ca.pem")})
        with pytest.raises(zenoh.ZError):
            zenoh.open(anon)
        # 2. plain TCP to the TLS port: no session either
        with pytest.raises(zenoh.ZError):
            zenoh.open(make_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
        # 3. UAV 1's own credentials: it may not listen to UAV 2's commands or the truth ...
        uav1 = zenoh.Config.from_file(str(certs / "uav-1.json5"))
        assert _session_receives(uav1, f"swarm/{run_id}/uav/2/waypoint", 2.0) == 0
        assert _session_receives(zenoh.Config.from_file(str(certs / "uav-1.json5")),
                                 f"swarm/{run_id}/uav/1/waypoint", 2.0) > 0  # (its own: yes)
        # ... nor speak for UAV 2 or the fusion
        s = zenoh.open(zenoh.Config.from_file(str(certs / "uav-1.json5")))
        forged = json.dumps({"run": run_id, "sender": "uav/2", "step": 5, "seq": 10**8,
                             "uav_id": 2, "position": [0.0, 0.0], "heading": 0.0,
                             "rss_db": -50.0}).encode()
        for _ in range(20):
            s.put(f"swarm/{run_id}/uav/2/rss", forged)
            s.put(f"swarm/{run_id}/fusion/estimate", b'{"forged": true}')
            time.sleep(0.05)
        s.close()
        out, err = p.communicate(timeout=180)
    finally:
        if p.poll() is None:
            p.kill()
        wait_gone(run_id, 10)
        kill_all(run_id)
    assert p.returncode == 0, err[-2000:]
    summary = json.loads(out)
    rec = read_recording(summary["mcap"])
    assert not [m for m in rec.messages if b"forged" in m.data or b'"seq":100000000' in
                m.data.replace(b" ", b"")]
    final = json.loads(rec.by_topic("/fusion/estimate")[-1].data)
    assert final["rejected"] == {}  # nothing forged even reached the fusion's gate
    assert summary["lost"] == 0
    from fault.conftest import delivery

    d = delivery(rec)
    fault_report(fault="stranger, no certificate", injected=2, rejected=2, survived=True, **d)
    fault_report(fault="uav-1 forging uav-2/fusion", injected=40, rejected=40, survived=True,
                 **d)
