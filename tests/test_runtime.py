"""The distributed runtime with real processes on loopback (a real router per test)."""

import json
import os
import signal
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest

from helpers import (SWARM, Bus, kill_all, processes_with, reap, start, swarm_json, wait_gone,
                     wait_token)
from logs.reader import read_recording
from swarm.kernel.bus import free_port


def rid(tag):
    return f"t-{tag}-{uuid.uuid4().hex[:8]}"


@pytest.mark.parametrize("n,steps", [(1, 10), (3, 12), (10, 8)])
def test_lockstep_run_equals_sim_bit_for_bit(tmp_path, n, steps):
    run_id = rid(f"eq{n}")
    try:
        run = swarm_json("run", "--uavs", str(n), "--steps", str(steps), "--seed", "7",
                         "--out", str(tmp_path), "--run-id", run_id, "--trace", "--quiet",
                         "--no-report")
    finally:
        assert wait_gone(run_id) == []
    sim = swarm_json("sim", "--uavs", str(n), "--steps", str(steps), "--seed", "7", "--trace",
                     "--quiet")
    assert run["trace"] == sim["trace"]
    assert run["lost"] == 0
    assert run["members"] == list(range(1, n + 1))
    # every RSS sample, waypoint and estimate is in the recording
    rec = read_recording(run["mcap"])
    assert rec.complete
    assert len(rec.by_topic("/rss")) == n * steps
    assert len(rec.by_topic("/waypoint")) == n * (steps - 1)
    assert len(rec.by_topic("/fusion/estimate")) == steps + 1  # + the prior, step 0


def test_uav_joins_at_step_10_and_one_leaves_at_step_20(tmp_path):
    run_id = rid("join")
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    log = open(tmp_path / "services.log", "wb")
    common = ["--run-id", run_id, "--connect", ep, "--steps", "45", "--uavs", "2"]
    procs = []
    bus = None
    try:
        procs.append(start("router", "--listen", ep, log=log))
        time.sleep(0.5)
        bus = Bus(ep)
        bus.subscribe(f"swarm/{run_id}/fusion/estimate")
        rec_path = tmp_path / "join.mcap"
        procs.append(start("record", "--run-id", run_id, "--connect", ep, "--output",
                           str(rec_path), log=log))
        wait_token(bus.session, f"swarm/{run_id}/alive/recorder/*")
        uavs = {j: start("uav", "--id", str(j), *common, log=log) for j in (1, 2)}
        time.sleep(1.0)
        procs.append(start("fusion", *common, "--expect", "2", "--deadline", "3", "--pace",
                           "0.15", log=log))
        bus.wait_for(lambda k, m: m.get("step") == 10, 60)
        uavs[3] = start("uav", "--id", "3", *common, log=log)
        # UAV 3 takes a process start to join: wait for it, not for a step count
        bus.wait_for(lambda k, m: m.get("step", 0) >= 20 and 3 in m.get("members", []), 60)
        uavs[2].send_signal(signal.SIGKILL)
        final = bus.wait_for(lambda k, m: m.get("step") == 45, 120)
        assert final["members"] == [1, 3]
        for p in list(uavs.values()) + procs[2:]:
            p.wait(20)
        procs[1].send_signal(signal.SIGINT)
        procs[1].wait(20)
    finally:
        if bus:
            bus.close()
        for p in procs + list(locals().get("uavs", {}).values()):
            if p.poll() is None:
                p.kill()
        log.close()
        kill_all(run_id)
    rec = read_recording(rec_path)
    assert rec.complete
    ests = [json.loads(m.data) for m in rec.by_topic("/fusion/estimate")]
    late = [json.loads(m.data) for m in rec.by_topic("/event")
            if json.loads(m.data)["kind"] == "late"]
    assert late == []  # the joiner was ticked at once, nobody waited for a deadline
    members = {e["step"]: e["members"] for e in ests}
    fused = {e["step"]: [f["uav_id"] for f in e["fused"]] for e in ests}
    assert sorted(members) == list(range(0, 46))
    assert members[5] == [1, 2]
    # the steps are told by events (UAV 3's first fused step, UAV 2's last), not by timing
    joined = min(s for s in fused if 3 in fused[s])
    assert 10 < joined < 45 and all(3 not in members[s] for s in range(1, 11))
    assert all(3 in fused[s] for s in range(joined, 46))
    left = max(s for s in fused if 2 in fused[s])
    assert left >= 20 and all(2 in fused[s] for s in range(1, left + 1))
    assert all(2 not in fused[s] for s in range(left + 1, 46)) and members[45] == [1, 3]
    kinds = [(json.loads(m.data)["kind"], json.loads(m.data).get("detail", {}).get("uav"))
             for m in rec.by_topic("/event")]
    assert ("join", 3) in kinds and ("leave", 2) in kinds
    truth_src = np.array(json.loads(rec.by_topic("/truth")[0].data)["source"]) if rec.by_topic(
        "/truth") else None
    est = np.array(ests[-1]["estimate"])
    from swarm.kernel.channel import draw_source
    from swarm.kernel.scenario import Scenario

    truth = draw_source(Scenario().run.seed, Scenario().area)
    assert np.linalg.norm(est - truth) < 100.0  # still converging with the changed swarm
    assert truth_src is None  # no launcher here: nobody published truth


def _launch(tmp_path, run_id, steps, extra=()):
    return subprocess.Popen([*SWARM, "run", "--steps", str(steps), "--out", str(tmp_path),
                             "--run-id", run_id, "--quiet", "--no-report", "--json", *extra],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def niceness_by_name(run_id: str) -> dict[str, int]:
    """The niceness of each process of a run, by its name: a forked UAV's ``comm`` (uav-J),
    else its role on the command line (``uav-J`` for an exec'd UAV too)."""
    out = {}
    for pid in processes_with(run_id):
        try:
            stat = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
            comm = open(f"/proc/{pid}/comm").read().strip()
            argv = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue  # (gone meanwhile)
        words = [a.decode(errors="replace") for a in argv]
        if not comm.startswith("uav-") and "uav" in words and "--id" in words:
            comm = f"uav-{words[words.index('--id') + 1]}"
        elif not comm.startswith("uav-"):
            comm = f"{pid}:{' '.join(words[2:4])}"
        out[comm] = int(stat[16])
    return out


def _wait_for_step(tmp_path, run_id, timeout=60.0):
    """Wait until the recording on disk has fused estimates (the run is under way)."""
    path = tmp_path / f"{run_id}.mcap"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and path.stat().st_size > 20000:
            return
        time.sleep(0.2)
    raise TimeoutError("run did not start")


def test_no_orphans_after_normal_exit(tmp_path):
    run_id = rid("normal")
    p = _launch(tmp_path, run_id, 5)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert wait_gone(run_id, 5) == []
    assert json.loads(out)["lost"] == 0


@pytest.mark.parametrize("uav_start", ["exec", "fork"])
def test_no_orphans_after_sigint_and_valid_mcap(tmp_path, uav_start):
    run_id = rid("sigint")
    p = _launch(tmp_path, run_id, 100000, ["--uav-start", uav_start])
    try:
        _wait_for_step(tmp_path, run_id)
        nice = niceness_by_name(run_id)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        left = reap(p, run_id)
    assert left == []
    assert p.returncode == 130
    # forked UAVs yield to the processes every step waits on; exec'd ones are left alone
    uavs = {name: v for name, v in nice.items() if name.startswith("uav-")}
    assert len(uavs) == 3 and set(uavs.values()) == {19 if uav_start == "fork" else 0}, nice
    assert set(v for name, v in nice.items() if name not in uavs) == {0}, nice
    summary = json.loads(out)
    assert summary["interrupted"] and summary["complete"]
    rec = read_recording(summary["mcap"])
    assert rec.complete and len(rec.by_topic("/rss")) > 0


@pytest.mark.parametrize("uav_start", ["exec", "fork"])
def test_no_orphans_after_launcher_sigkill(tmp_path, uav_start):
    """Forked UAVs die with the zygote, which dies with the launcher (PR_SET_PDEATHSIG)."""
    run_id = rid("lkill")
    p = _launch(tmp_path, run_id, 100000, ["--uav-start", uav_start])
    try:
        _wait_for_step(tmp_path, run_id)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        left = wait_gone(run_id, 15)
    finally:
        kill_all(run_id)
    assert left == []
    # the recorder got SIGTERM from the kernel (parent death) and finished its file
    rec = read_recording(tmp_path / f"{run_id}.mcap")
    assert rec.complete


def test_fusion_crash_without_restarts_stops_the_run_cleanly(tmp_path):
    run_id = rid("fcrash")
    p = _launch(tmp_path, run_id, 100000, ["--restarts", "0"])
    try:
        _wait_for_step(tmp_path, run_id)
        fusion = [pid for pid in processes_with(run_id)
                  if b" fusion " in open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ")]
        assert len(fusion) == 1
        os.kill(fusion[0], signal.SIGKILL)
        out, err = p.communicate(timeout=60)
    finally:
        left = reap(p, run_id)
    assert left == []
    assert p.returncode == 1
    assert "fusion died" in err
    assert read_recording(tmp_path / f"{run_id}.mcap").complete


def test_uav_crash_run_goes_on(tmp_path):
    run_id = rid("ucrash")
    p = _launch(tmp_path, run_id, 60, ["--uavs", "3", "--pace", "0.1"])
    try:
        _wait_for_step(tmp_path, run_id)
        uav3 = [pid for pid in processes_with(run_id)
                if b"--id 3 " in open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ")]
        os.kill(uav3[0], signal.SIGKILL)
        out, err = p.communicate(timeout=120)
    finally:
        left = reap(p, run_id)
    assert left == [] and p.returncode == 0, err
    s = json.loads(out)
    kinds = {e["kind"] for e in s["events"]}
    assert "leave" in kinds and "fault" in kinds
    assert s["lost"] == 0  # what uav 3 sent before dying was recorded (its seq has no gap)


def test_realtime_mode_runs_on_wall_clocks(tmp_path):
    run_id = rid("rt")
    t = time.monotonic()
    try:
        s = swarm_json("run", "--realtime", "--speed", "20", "--steps", "16", "--out",
                       str(tmp_path), "--run-id", run_id, "--quiet", "--no-report", "--trace")
    finally:
        assert wait_gone(run_id) == []
    wall = time.monotonic() - t
    period = 10.0 / 20
    assert wall >= 16 * period * 0.9  # it did wait for the clock
    assert [r["step"] for r in s["trace"]] == list(range(1, 17))
    assert s["lost"] == 0 and s["mode"] == "realtime"
    rec = read_recording(s["mcap"])
    times = sorted(m.log_time for m in rec.by_topic("/fusion/estimate"))[1:]
    gaps = np.diff(times) / 1e9
    assert abs(np.median(gaps) - period) < 0.1  # one estimate per period
    # UAVs measured on their own clocks: their samples of a step are close in time
    by_step = {}
    for m in rec.by_topic("/rss"):
        by_step.setdefault(json.loads(m.data)["step"], []).append(m.log_time / 1e9)
    assert max(max(v) - min(v) for v in by_step.values()) < period


def test_a_signal_ends_an_inbox_wait_at_once():
    """A UAV waits for its tick without a timer (each timed wake-up costs CPU): SIGTERM
    ends a 60 s ``Inbox.get`` at once, through Python's signal wakeup fd, and the stop flag
    is set when it returns."""
    code = ("import sys, time\n"
            "from swarm.kernel.bus import Inbox, StopFlag\n"
            "stop = StopFlag(); inbox = Inbox(); assert inbox.wake_on_signals()\n"
            "print('ready', flush=True); t = time.monotonic()\n"
            "item = inbox.get(60.0)\n"
            "print(item, bool(stop), round(time.monotonic() - t, 1), flush=True)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(signal.SIGTERM)
        item, stopped, waited = p.stdout.readline().split()
        assert item == "None" and stopped == "True" and float(waited) < 30.0
        assert p.wait(timeout=30) == 0
    finally:
        p.kill()
        p.wait()


def test_items_put_back_come_first_in_their_order():
    """A UAV that waits for its waypoint sets aside what comes before it (the estimates of a
    backlog, after a pause) and puts it back: it must come out ahead of what arrived since, in
    its order, or the UAV skips ticks depending on when they arrived (seen under load)."""
    from swarm.kernel.bus import Inbox

    inbox = Inbox()
    for tick in ("est 9", "est 10", "wp 9", "est 11"):
        inbox.put((tick.split()[0], tick, b"", False, None))
    later = []
    while (item := inbox.get(0)) is not None and item[1] != "wp 9":
        later.append(item)
    assert item[1] == "wp 9" and [x[1] for x in later] == ["est 9", "est 10"]
    inbox.put(("est", "est 12", b"", False, None))
    inbox.put_back(later)
    assert [inbox.get(0)[1] for _ in range(4)] == ["est 9", "est 10", "est 11", "est 12"]
    assert inbox.get(0) is None


def test_a_runs_own_router_listens_where_asked(tmp_path):
    """--listen: the run's router listens there too (a viewer on another machine connects
    there): a session connected there hears the run's estimates to the last step. Where the
    run has no router of its own to give it to, the flag is refused in one line."""
    from swarm.kernel.bus import make_config, open_session

    port, run_id = free_port(), rid("listen")
    steps = 40
    p = subprocess.Popen([*SWARM, "run", "--uavs", "2", "--steps", str(steps), "--pace", "0.25",
                          "--listen", f"tcp/127.0.0.1:{port}", "--run-id", run_id, "--out",
                          str(tmp_path), "--json", "--quiet", "--no-report"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    heard = []
    try:
        session = open_session(make_config("client", connect=[f"tcp/127.0.0.1:{port}"]),
                               retries=60.0)
        sub = session.declare_subscriber(f"swarm/{run_id}/fusion/estimate",
                                         lambda s: heard.append(json.loads(
                                             s.payload.to_bytes())["step"]))
        out, err = p.communicate(timeout=300)
        sub.undeclare()
        session.close()
    finally:
        p.kill()
        p.wait()
    assert p.returncode == 0, err[-2000:]
    assert json.loads(out)["lost"] == 0
    assert heard and max(heard) == steps  # (connected before the end: the pace leaves ~10 s)
    for given in (["--connect", "tcp/127.0.0.1:1"], ["--secure"]):
        q = subprocess.run([*SWARM, "run", "--listen", f"tcp/127.0.0.1:{port}", *given,
                            "--out", str(tmp_path)], capture_output=True, text=True,
                           timeout=60)
        assert q.returncode == 2 and q.stderr.strip().count("\n") == 0, q.stderr
        assert q.stderr.startswith("swarm run: error: --listen with " + given[0])


def test_a_mission_waits_for_the_fusions_joins_before_calling_its_start_a_stall(tmp_path):
    """Before the first estimate the stall budget grows by JOIN_S a member (the fusion's
    start takes a join each: 60 s ran out at N = 2000); after it, stall_s alone."""
    import contextlib
    import time

    from swarm.kernel.errors import SwarmError
    from swarm.runtime.follow import JOIN_S, follow

    class Silent:  # a bus on which nothing comes: no estimate, ever
        final, last_estimate, barriers = False, None, []

        def pump(self, timeout):
            time.sleep(timeout)

    @contextlib.contextmanager
    def progress():
        yield lambda step, info="": None

    t = time.monotonic()
    with pytest.raises(SwarmError, match="no progress for .* at step -1"):
        follow(Silent(), [], None, progress=progress(), truth=(0, 0), stall_s=0.2,
               realtime=False, log_path=tmp_path / "log", first_step=lambda: None,
               members=10)
    assert time.monotonic() - t >= 0.2 + 10 * JOIN_S
