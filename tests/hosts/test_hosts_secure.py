"""`swarm run --hosts --secure` on the lab: every link TLS with a certificate per process
(router-to-router included), the run's access control on every router, etcd over TLS with
client certificates. The leader's host crashes and a standby on another host leads: the run
completes, equals `swarm sim`, and `swarm check` passes, while outsiders try their luck: no
certificate, a certificate of another run, plain TCP (no session to any router), and UAV 2's
own credentials used on UAV 3's keys (denied, counted in the run's summary)."""

import json
import subprocess
import time

import pytest
import zenoh

from helpers import SWARM, swarm_json, wait_gone
from hosts.leftover import leftovers
from hosts.runs import check, rid, schedule
from logs.reader import read_recording
from swarm.kernel.bus import make_config, open_session

pytestmark = pytest.mark.root

ROLES = [["router", "recorder", "etcd", "uav/1", "uav/2", "uav/3"],
         ["router", "fusion", "etcd"], ["router", "fusion", "etcd"]]
STEPS = 16


def _open(conf) -> bool:
    """Whether a session opens with ``conf`` (closed again at once)."""
    try:
        s = zenoh.open(conf)
    except zenoh.ZError:
        return False
    s.close()
    return True


def _creds(certs, name: str, endpoint: str) -> zenoh.Config:
    return make_config("client", connect=[endpoint], extra={
        "transport/link/tls/root_ca_certificate": str(certs / "ca.pem"),
        "transport/link/tls/enable_mtls": True,
        "transport/link/tls/connect_certificate": str(certs / f"{name}.pem"),
        "transport/link/tls/connect_private_key": str(certs / f"{name}.key"),
        "transport/link/tls/verify_name_on_connect": False})


def _received(session, keys: list[str], until) -> dict[str, int]:
    """How many samples of each key ``session`` is sent while ``until()`` runs."""
    got = {k: 0 for k in keys}

    def count(sample) -> None:
        got[str(sample.key_expr)] += 1

    subs = [session.declare_subscriber(k, count) for k in keys]
    until()
    for sub in subs:
        sub.undeclare()
    return got


def _step_seen(session, run_id: str) -> int:
    replies = [r.ok for r in session.get(f"swarm/{run_id}/fusion/estimate", timeout=2.0)
               if r.ok is not None]
    return max([json.loads(r.payload.to_bytes()).get("step", 0) for r in replies] or [-1])


def test_a_secure_run_over_hosts_survives_a_crash_and_keeps_outsiders_out(lab, tmp_path):
    from swarm.runtime.security import make_pki

    cluster = lab.write_cluster(ROLES, name="secure.toml", secure=True)
    assert "[bus]\nsecure = true" in cluster.read_text()
    run_id = rid("hsec")
    faults = schedule(tmp_path, '[[fault]]\nstep = 5\nkind = "crash"\n'
                                'target = "fusion/leader"\nfor_s = 6\n')
    p = subprocess.Popen([*SWARM, "run", "--hosts", str(cluster), "--out", str(tmp_path),
                          "--run-id", run_id, "--quiet", "--no-report", "--json", "--trace",
                          "--steps", str(STEPS), "--seed", "7", "--lease-ttl", "2", "--pace",
                          "0.5", "--faults", faults],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    certs = tmp_path / "certs" / run_id
    routers = [f"tls/{h['address']}:7447" for h in lab.state["hosts"]]
    try:
        end = time.monotonic() + 120
        while not (certs / "viewer.json5").exists() and p.poll() is None:
            assert time.monotonic() < end, "the run made no credentials"
            time.sleep(0.1)
        viewer = open_session(zenoh.Config.from_file(str(certs / "viewer.json5")), retries=60)
        try:
            seen = [0]

            def step_now() -> int:  # (the highest step seen: a fusion host down answers none)
                seen[0] = max(seen[0], _step_seen(viewer, run_id))
                return seen[0]

            def until_step(k):
                def wait():
                    while step_now() < k and p.poll() is None:
                        assert time.monotonic() < end, f"the run never reached step {k}"
                        time.sleep(0.05)
                return wait

            until_step(2)()
            # 1. nobody without a certificate of this run opens a session to any router
            other = make_pki(tmp_path / "other-run", ["uav-2"])
            assert other["uav-2"]["cert"]
            for ep in routers:
                assert not _open(make_config("client", connect=[ep], extra={
                    "transport/link/tls/root_ca_certificate": str(certs / "ca.pem")}))
                assert not _open(make_config("client", connect=[ep.replace("tls/", "tcp/")]))
                assert not _open(_creds(tmp_path / "other-run", "uav-2", ep))
            # 2. UAV 2's own credentials: its own waypoints yes, UAV 3's no, and its puts
            # on UAV 3's keys are denied where they enter the bus
            uav2 = zenoh.open(_creds(certs, "uav-2", routers[0]))
            try:
                start = step_now()
                forged = json.dumps({"run": run_id, "sender": "uav/3", "step": start + 1,
                                     "seq": 10**8, "uav_id": 3, "position": [0.0, 0.0],
                                     "heading": 0.0, "rss_db": -50.0}).encode()

                def forge_then_two_steps():
                    for _ in range(20):
                        uav2.put(f"swarm/{run_id}/uav/3/rss", forged)
                    until_step(start + 2)()

                got = _received(uav2, [f"swarm/{run_id}/uav/3/waypoint",
                                       f"swarm/{run_id}/uav/2/waypoint"], forge_then_two_steps)
                assert got[f"swarm/{run_id}/uav/3/waypoint"] == 0
                assert got[f"swarm/{run_id}/uav/2/waypoint"] > 0  # (its own: yes)
            finally:
                uav2.close()
        finally:
            viewer.close()
        out, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:  # (a failure above: what it leaves is removed, not judged)
            p.kill()
            wait_gone(run_id, 90)
            subprocess.run(["rm", "-rf", f"/tmp/swarm-{lab.name}/{run_id}"])
    assert p.returncode == 0, err[-3000:]
    assert leftovers(lab, run_id) == []  # the hosts' copies of the keys went with it
    s = json.loads(out)
    sim = swarm_json("sim", "--uavs", "3", "--steps", str(STEPS), "--seed", "7", "--trace",
                     "--quiet")
    assert s["trace"] == sim["trace"] and s["lost"] == 0 and s["complete"]
    assert s["check"]["status"] == "ok", s["check"]
    sec = s["security"]
    assert sec["mode"] == "tls-acl" and sec["denied_by"].get("uav-2", 0) >= 20, sec
    assert sec["refused_links"] >= 3, sec  # the certificate-less and foreign ones
    assert not certs.exists()  # nor did the controller keep them
    rec = read_recording(s["mcap"])
    assert not [m for m in rec.messages if b'"seq":100000000' in m.data.replace(b" ", b"")]
    assert any(e.get("kind") == "leader" for e in s["events"][1:])  # a failover happened
    c = check(s["mcap"])
    assert c.returncode == 0, c.stdout[-3000:]
    assert "security: tls-acl" in c.stdout
