"""Network faults between hosts: docker-compose.yml's services, each in its own namespace.

Hard cut (links down) of UAV 3, silent cut (iptables DROP) of UAV 2, each healed; the run
goes on with the reachable UAVs, every UAV is back at the end, and every sample the fusion
fused (delivered) is in the recording. Needs root (CI runs as root).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import yaml

from logs.reader import read_recording
from fault.netns import Hosts, is_root, leftovers

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.root


def compose_services(run_id: str, pace: str) -> dict:
    env = dict(os.environ, RUN_ID=run_id, PACE=pace)
    exe = shutil.which("docker-compose")
    assert exe, "docker-compose is missing (bash tests/run installs it)"
    out = subprocess.run([exe, "-f", str(ROOT / "docker-compose.yml"),
                          "config"], capture_output=True, text=True, env=env, check=True,
                         timeout=60).stdout
    return yaml.safe_load(out)["services"]


class Timeline:
    """What the recording on disk says so far (the recorder flushes every second)."""

    def __init__(self, path: Path):
        self.path = path

    def events(self):
        try:
            rec = read_recording(self.path)
        except Exception:
            return [], []
        return ([json.loads(m.data) for m in rec.by_topic("/event")],
                [json.loads(m.data) for m in rec.by_topic("/fusion/estimate")])

    def wait(self, predicate, timeout: float, what: str):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            evs, ests = self.events()
            if predicate(evs, ests):
                return time.monotonic()
            time.sleep(0.25)
        raise TimeoutError(what)


def _membership(uav, kind):
    return lambda evs, ests: any(e["kind"] == kind and e["sender"] == "fusion" and
                                 e["detail"].get("uav") == uav for e in evs)


def _count(uav, kind):
    return lambda evs, ests: sum(1 for e in evs if e["kind"] == kind and e["sender"] == "fusion"
                                 and e["detail"].get("uav") == uav)


def _step(evs_ests):
    return max((e["step"] for e in evs_ests[1]), default=0)


def test_hard_and_silent_cuts_heal_and_nothing_delivered_is_lost(tmp_path, fault_report):
    assert is_root()
    prefix = f"sw{uuid.uuid4().hex[:5]}"
    run_id = f"t-net-{prefix}"
    services = compose_services(run_id, "0.3")
    names = ["recorder", "fusion", "uav1", "uav2", "uav3"]
    hosts = Hosts(prefix, names)
    procs = {}
    report = {}
    mcap = tmp_path / f"{run_id}.mcap"
    log = open(tmp_path / "services.log", "wb")
    try:
        hosts.create()

        def launch(name, argv):
            procs[name] = subprocess.Popen(hosts.exec_argv(name, [sys.executable, "-m",
                                                                   "swarm.cli", *argv]),
                                           cwd=ROOT, stdin=subprocess.DEVNULL, stdout=log,
                                           stderr=log)

        launch("router", ["router", "--listen", "tcp/0.0.0.0:7447"])
        time.sleep(1.0)
        for name in names:
            cmd = [c.replace("/runs/", f"{tmp_path}/") for c in services[name]["command"]]
            launch(name, cmd)
        tl = Timeline(mcap)
        tl.wait(lambda e, s: _step((e, s)) >= 8, 90, "step 8")

        # a hard cut of uav 3, then a silent one of uav 2: each detected, survived, healed
        for label, uav, cut, heal in (("hard_cut", 3, hosts.link_down, hosts.link_up),
                                      ("silent_cut", 2, hosts.silent_cut, hosts.heal_silent)):
            t_cut = time.monotonic()
            cut(f"uav{uav}")
            t_det = tl.wait(_membership(uav, "leave"), 40, f"uav {uav} leave after {label}")
            step_at = _step(tl.events())
            tl.wait(lambda e, s: _step((e, s)) >= step_at + 3, 60, f"steps go on without {uav}")
            t_heal = time.monotonic()
            heal(f"uav{uav}")
            t_back = tl.wait(lambda e, s: _count(uav, "join")(e, s) >= 2, 60, f"uav {uav} back")
            report[label] = {"detect_s": t_det - t_cut, "recover_s": t_back - t_heal}

        tl.wait(lambda e, s: any(x["step"] == 60 for x in s), 120, "the last step")
        for name in ("fusion", "uav1", "uav2", "uav3"):
            procs[name].wait(30)
        time.sleep(1.0)
        procs["recorder"].send_signal(signal.SIGINT)
        procs["recorder"].wait(30)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
        log.close()
        hosts.close()
    assert leftovers(prefix) == []
    rec = read_recording(mcap)
    assert rec.complete
    ests = {}
    for m in rec.by_topic("/fusion/estimate"):
        d = json.loads(m.data)
        ests[d["step"]] = d
    assert ests[60]["members"] == [1, 2, 3]  # every UAV is back
    recorded = set()
    for m in rec.by_topic("/rss"):
        d = json.loads(m.data)
        recorded.add((d["uav_id"], d["seq"]))
    fused = {(f["uav_id"], f["seq"]) for e in ests.values() for f in e["fused"]}
    assert fused and fused <= recorded  # every delivered sample is in the recording
    during = [e for k, e in ests.items() if 3 not in [f["uav_id"] for f in e["fused"]] and k > 8]
    assert during, "the run went on during the cut"
    from fault.conftest import delivery

    d = delivery(rec)
    assert d["lost"] == 0
    fault_report(fault="link down (uav 3)", injected=1, survived=True, **d,
                 detect_s=report["hard_cut"]["detect_s"],
                 recover_s=report["hard_cut"]["recover_s"])
    fault_report(fault="iptables DROP (uav 2)", injected=1, survived=True, **d,
                 detect_s=report["silent_cut"]["detect_s"],
                 recover_s=report["silent_cut"]["recover_s"])
