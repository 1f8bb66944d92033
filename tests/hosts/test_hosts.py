"""A swarm over three hosts (network namespaces, each with its own sshd), reached only over
ssh: the controller here, every service on its host under ``swarm keep``, a router per host.
"""

import json
import signal
import subprocess
import time

import pytest

from helpers import SWARM, swarm_json, wait_gone
from hosts.leftover import leftovers
from hosts.runs import check, events, faulted, rid, run, schedule
from logs.reader import read_recording

pytestmark = pytest.mark.root


def test_lockstep_over_three_hosts_equals_sim_bit_for_bit(lab, tmp_path):
    run_id = rid("h3")
    try:
        s = run(lab, tmp_path, run_id, "--steps", "10", "--seed", "7", "--trace")
    finally:
        assert leftovers(lab, run_id) == []
    sim = swarm_json("sim", "--uavs", "3", "--steps", "10", "--seed", "7", "--trace", "--quiet")
    assert s["trace"] == sim["trace"]
    assert s["lost"] == 0 and s["complete"] and s["members"] == [1, 2, 3]
    assert check(s["mcap"]).returncode == 0
    log = (tmp_path / f"{run_id}.log").read_text()
    for host in ("lab-1", "lab-2", "lab-3"):  # every host's output, prefixed with its name
        assert f"[{host}] swarm router" in log


def test_a_host_crash_its_uavs_rejoin_and_nothing_fused_is_lost(lab, tmp_path):
    s = faulted(lab, tmp_path, "hcrash", '[[fault]]\nstep = 4\nkind = "crash"\n'
                'target = "host/lab-2"\nuntil_step = 7\n', "--steps", "10")
    assert s["lost"] == 0 and s["complete"]
    assert check(s["mcap"]).returncode == 0
    ev = events(s["mcap"])
    crash = next(e for e in ev if e["kind"] == "fault")
    heal = next(e for e in ev if e["kind"] == "heal")
    assert crash["detail"]["targets"] == ["host/lab-2"] and heal["step"] == 7
    left = [e for e in ev if e["kind"] == "leave" and e["detail"].get("uav") == 2]
    back = [e for e in ev if e["kind"] == "join" and e["sender"] == "fusion"
            and e["detail"].get("uav") == 2 and e["t_wall"] > crash["t_wall"]]
    assert left and back  # gone with its host, back when the host came back
    assert not [e for e in ev if e["kind"] == "leave" and e["detail"].get("uav") != 2]


def test_a_host_partitioned_then_a_bridge_partition_then_a_lossy_host_each_healed(lab, tmp_path):
    s = faulted(lab, tmp_path, "hpart", '''
[[fault]]
step = 3
kind = "partition"
target = "host/lab-2"
until_step = 5

[[fault]]
step = 6
kind = "partition"
target = "host/lab-3"
peers = ["host/lab-2"]
until_step = 8

[[fault]]
step = 8
kind = "loss"
target = "host/lab-3"
percent = 20
until_step = 9
''', "--steps", "10")
    assert s["lost"] == 0 and s["complete"]
    assert check(s["mcap"]).returncode == 0
    ev = events(s["mcap"])
    assert [e["detail"]["index"] for e in ev if e["kind"] == "heal"] == [1, 2, 3]
    t_bridge = next(e["t_wall"] for e in ev if e["kind"] == "fault" and e["detail"]["index"] == 2)
    # the bridge (lab-2 and lab-3 apart, lab-1 joined to both) separates no UAV from the
    # fusion: the routers relay through lab-1
    assert not [e for e in ev if e["kind"] == "leave" and e["t_wall"] > t_bridge]


def test_a_host_with_little_bandwidth_and_a_delay_this_kernel_cannot_make(lab, tmp_path):
    s = faulted(lab, tmp_path, "hbw", '[[fault]]\nstep = 3\nkind = "bandwidth"\n'
                'target = "host/lab-3"\nkbit = 64\nuntil_step = 5\n', "--steps", "8")
    assert s["lost"] == 0 and check(s["mcap"]).returncode == 0
    heal = next(e for e in events(s["mcap"]) if e["kind"] == "heal")
    assert heal["detail"]["targets"] == ["host/lab-3"]
    # netem is probed on the host before anything starts (this kernel has none)
    delay = schedule(tmp_path, '[[fault]]\nstep = 3\nkind = "delay"\ntarget = "host/lab-2"\n'
                               'ms = 50\nuntil_step = 5\n')
    run_id = rid("hdelay")
    p = subprocess.run([*SWARM, "run", "--hosts", str(lab.dir / "cluster.toml"), "--out",
                        str(tmp_path / "d"), "--run-id", run_id, "--faults", delay,
                        "--quiet"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "host lab-2: a delay fault needs the netem qdisc" in p.stderr
    assert leftovers(lab, run_id) == []


def test_a_uav_clock_skewed_on_its_host_in_real_time(lab, tmp_path):
    """The clock file of UAV 2 written on its host (lab-2) over ssh: its samples' clock runs
    1.5 s off for the window, then back."""
    s = faulted(lab, tmp_path, "hclk", '[[fault]]\nat_s = 2.0\nkind = "clock"\n'
                'target = "uav/2"\noffset_s = 1.5\nfor_s = 2.0\n', "--steps", "8",
                "--realtime", "--speed", "5")
    assert s["lost"] == 0
    rec = read_recording(s["mcap"])
    skew = [json.loads(m.data)["t_wall"] - m.log_time / 1e9
            for m in rec.by_topic("/uav/2/rss")]
    assert max(skew) > 1.0 and abs(skew[-1]) < 0.5, skew  # off in the window, back after


def test_ctrl_c_and_a_killed_controller_leave_nothing_on_any_host(lab, tmp_path):
    run_id = rid("hint")
    cmd = [*SWARM, "run", "--hosts", str(lab.dir / "cluster.toml"), "--out", str(tmp_path),
           "--run-id", run_id, "--quiet", "--no-report", "--steps", "400", "--pace", "0.2"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_step(lab, run_id)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 130, err[-2000:]
    finally:
        if p.poll() is None:
            p.kill()
    assert leftovers(lab, run_id) == []
    rec = read_recording(tmp_path / f"{run_id}.mcap")  # copied back, finished cleanly
    assert rec.footer_seen and rec.cut is None
    assert len(rec.by_topic("/fusion/estimate")) >= 4
    # the controller SIGKILLed: the keepers stop their services, the guardian cleans up
    run_id = rid("hkill")
    p = subprocess.Popen([*cmd[:9], run_id, *cmd[10:]], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    _wait_for_step(lab, run_id)
    p.kill()
    p.wait(30)
    # done once the guardian (and every ssh of the run) here has exited: its cleanup over
    # ssh is the last thing that touches the hosts
    assert wait_gone(run_id, 90) == []
    assert [x for x in leftovers(lab, run_id) if "exists" not in x] == []
    # its files stay (they may hold the only copy of its recording): the next run from this
    # machine finds the dead controller's directories, copies the pieces back, removes them
    assert leftovers(lab, run_id) == [f"/tmp/swarm-{lab.name}/{run_id} exists"]
    out = tmp_path / "next"
    p = subprocess.run([*cmd[:7], str(out), cmd[8], rid("hnext"), *cmd[10:12], "--steps",
                        "3"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert f"host lab-1: copied {run_id}.mcap to {out / (run_id + '.mcap')}" in p.stdout
    for host in ("lab-1", "lab-2", "lab-3"):
        assert (f"host {host}: removed /tmp/swarm-{lab.name}/{run_id}/{host} (left by run "
                f"'{run_id}', whose controller died)") in p.stdout, p.stdout
    assert leftovers(lab, run_id) == []
    assert read_recording(out / f"{run_id}.mcap").messages  # what it recorded, kept


def _wait_for_step(lab, run_id: str, step: int = 3) -> None:
    """Until the run's fusion has published ``step``: its estimate key read through lab-1's
    router by ``swarm`` itself (a client of its own, in a process of its own)."""
    end = time.monotonic() + 120
    key = f"swarm/{run_id}/fusion/estimate"
    ep = f"tcp/{lab.state['hosts'][0]['address']}:7447"
    probe = ("import json, sys, zenoh\n"
             "from swarm.kernel.bus import make_config, open_session\n"
             f"s = open_session(make_config('client', connect=[{ep!r}]), retries=5.0)\n"
             f"r = [x.ok for x in s.get({key!r}, timeout=2.0) if x.ok is not None]\n"
             "print(max([json.loads(x.payload.to_bytes()).get('step', 0) for x in r] or [-1]))\n"
             "s.close()\n")
    while time.monotonic() < end:
        p = subprocess.run([SWARM[0], "-c", probe], capture_output=True, text=True, timeout=60)
        if p.returncode == 0 and int(p.stdout.strip() or -1) >= step:
            return
        time.sleep(0.5)
    raise TimeoutError(f"run {run_id} never reached step {step}: {p.stderr[-500:]}")


def test_chaos_over_hosts_is_seeded_and_draws_host_kinds(lab, tmp_path):
    from swarm.runtime.faults.chaos import generate_hosts

    hosts = ["lab-1", "lab-2", "lab-3"]
    draws = [generate_hosts(s, hosts=hosts, fusion_host="lab-1", uavs=3, steps=12,
                            kinds=["crash", "partition", "pause", "kill"]) for s in range(40)]
    assert draws == [generate_hosts(s, hosts=hosts, fusion_host="lab-1", uavs=3, steps=12,
                                    kinds=["crash", "partition", "pause", "kill"])
                     for s in range(40)]  # a pure function of the seed
    kinds = {e["kind"] for d in draws for e in d}
    assert kinds == {"crash", "partition", "pause", "kill"}
    shapes = {("peers" in e, len(e.get("peers", [])) + len(e["target"]) if "peers" in e else 1)
              for d in draws for e in d if e["kind"] == "partition"}
    assert (False, 1) in shapes and (True, 3) in shapes and (True, 2) in shapes  # all shapes
    out = tmp_path / "chaos"
    p = subprocess.run([*SWARM, "chaos", "--hosts", str(lab.dir / "cluster.toml"), "--seed", "2",
                        "--runs", "1", "--steps", "10", "--out", str(out), "--quiet", "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    summary = json.loads(p.stdout)
    assert summary["ok"] and summary["runs"][0]["kinds"] == ["partition"]
    assert "--hosts " in summary["runs"][0]["reproduce"]
    assert leftovers(lab, "chaos-2") == []
