"""Benchmarks of the distributed runtime on one machine: the bus round trip and lockstep
step time, the memory of every process of a run (the recorder's and replay's rates:
``swarm.bench.recording``)."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from swarm.bench.core import REFERENCE_MACHINE, Target, benchmark, result, run_json, \
    step_time_from_recording
from swarm.kernel.interpreter import python_module, swarm_command


class Router:
    """A router process on a free loopback port, for the duration of a benchmark."""

    def __enter__(self):
        import subprocess

        from swarm.kernel.bus import free_port
        from swarm.runtime.launcher import Child, wait_port

        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([*swarm_command(), "router", "--listen",
                                      self.endpoint], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_port("127.0.0.1", self.port, 15.0, Child("router", [], self.proc))
        return self

    def __exit__(self, *exc):
        from swarm.bench.core import stop_process

        stop_process(self.proc)


def echo_main(endpoint: str, key_in: str, key_out: str) -> int:
    """A separate echo process for the raw round trip: republish every sample it gets."""
    import queue

    from swarm.kernel.bus import StopFlag, make_config, open_session, reliable_publisher

    stop = StopFlag()
    session = open_session(make_config("client", connect=[endpoint]))
    q: queue.Queue = queue.Queue()
    pub = reliable_publisher(session, key_out)
    sub = session.declare_subscriber(key_in, lambda s: q.put(s.payload.to_bytes()))
    token = session.liveliness().declare_token(key_out + "/ready")
    while not stop:
        try:
            pub.put(q.get(timeout=0.2))
        except queue.Empty:
            pass
    token.undeclare()
    sub.undeclare()
    session.close()
    return 0


def measure_rtt(endpoint: str, count: int = 300) -> float:
    """Median round trip (s) client -> router -> echo process -> router -> client."""
    import queue
    import subprocess

    from swarm.kernel.bus import make_config, open_session, reliable_publisher

    tag = os.urandom(4).hex()
    key_in, key_out = f"bench/{tag}/ping", f"bench/{tag}/pong"
    echo = subprocess.Popen([*python_module("swarm.bench.runtime"), "echo", endpoint, key_in,
                             key_out], stdin=subprocess.DEVNULL)
    session = open_session(make_config("client", connect=[endpoint]))
    try:
        q: queue.Queue = queue.Queue()
        sub = session.declare_subscriber(key_out, lambda s: q.put(1))
        end = time.monotonic() + 20
        while time.monotonic() < end:
            if any(r.ok is not None for r in session.liveliness().get(key_out + "/ready",
                                                                      timeout=1.0)):
                break
            time.sleep(0.1)
        pub = reliable_publisher(session, key_in)
        payload = b"x" * 200  # about the size of an RSS sample
        times = []
        for i in range(count + 20):
            t = time.perf_counter()
            pub.put(payload)
            q.get(timeout=5)
            if i >= 20:
                times.append(time.perf_counter() - t)
        sub.undeclare()
        return float(np.median(times))
    finally:
        session.close()
        echo.terminate()
        echo.wait(10)


@benchmark("lockstep")
def bench_lockstep(quick: bool):
    import tempfile

    from swarm.kernel.scenario import Scenario, with_overrides
    from swarm.sim.mission import run_mission

    rows = []
    with Router() as router:
        rtt = measure_rtt(router.endpoint, 100 if quick else 300)
    rows.append(result("zenoh_rtt", rtt * 1e6, "us", target="(baseline)"))
    steps = 15 if quick else 40
    with tempfile.TemporaryDirectory() as out:
        for n in ((3, 10) if quick else (3, 10, 30)):
            sc = with_overrides(Scenario(), uavs=n, steps=steps)
            t = time.perf_counter()
            run_mission(sc, "grid", "fim")
            compute = (time.perf_counter() - t) / steps
            s = run_json("--uavs", str(n), "--steps", str(steps), "--out", out,
                          "--run-id", f"bench-{n}")
            step = step_time_from_recording(s["mcap"])
            budget = rtt + compute
            rows.append(result(f"lockstep_step_time_N{n}", step * 1e3, "ms/step",
                               baseline=budget * 1e3, ratio=step / budget,
                               target=Target("<=", 3, "x (rtt + compute)") if n == 3 else "",
                               compute_ms=compute * 1e3, lost=s["lost"]))
            if n == 3:
                rows.append(result("run_to_first_step_N3", s["first_step_s"], "s",
                                   target=Target("<", 3, " s", on="value", holds_on=REFERENCE_MACHINE)))
        if not quick:
            # 100 UAV processes (plus router, recorder, fusion) on this machine, lockstep
            big = run_json("--uavs", "100", "--steps", "5", "--out", out,
                            "--run-id", "bench-100")
            members = len(big.get("members", []))
            rows.append(result("lockstep_100_uav_processes", members, "UAVs at the end",
                               baseline=100, ratio=members / 100,
                               target=Target(">=", 1, "x the 100 UAVs, complete, lost 0"),
                               also=bool(big["complete"] and big["lost"] == 0),
                               steps=big["steps"], lost=big["lost"],
                               messages=big["messages"], first_step_s=big["first_step_s"],
                               wall_s=big["wall_s"]))
    return rows


def rss_pss_mb(pid: int) -> tuple[float, float]:
    """(RSS, PSS) of a process in MB (PSS shares common pages fairly between processes)."""
    rss = pss = 0.0
    try:
        for line in open(f"/proc/{pid}/smaps_rollup"):
            if line.startswith("Rss:"):
                rss = int(line.split()[1]) / 1024
            elif line.startswith("Pss:"):
                pss = int(line.split()[1]) / 1024
    except OSError:
        pass
    return rss, pss


def run_processes(run_id: str) -> dict[int, str]:
    """{pid: role} of every process of run ``run_id`` on this machine: those with the run
    id on their command line (the role: the word after ``swarm.cli``; a UAV forked from the
    zygote carries the zygote's command line and is told by its name, "uav-J"), and the
    launcher's other children (the router's command line has no run id), found by the
    launcher's pid in their environment."""
    from swarm.runtime.launcher import PARENT_ENV

    out, launchers, rest = {}, set(), {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
            comm = open(f"/proc/{pid}/comm").read().strip()
        except OSError:
            continue
        text = b" ".join(cmd).decode(errors="replace")
        role = command_role(cmd)
        if run_id not in text:
            if role is not None:
                rest[int(pid)] = role
            continue
        if "swarm.commands.zygote" in text:
            out[int(pid)] = "uav" if comm.startswith("uav-") else "zygote"
        elif role is not None:
            out[int(pid)] = role
            if role == "run":
                launchers.add(pid)
    needles = {f"{PARENT_ENV}={pid}".encode() for pid in launchers}
    for pid, role in rest.items():
        try:
            env = set(open(f"/proc/{pid}/environ", "rb").read().split(b"\0"))
        except OSError:
            continue
        if env & needles:
            out[pid] = role
    return out


def command_role(cmd: list[bytes]) -> str | None:
    """The word after ``swarm.cli`` on a command line (``python -P -m swarm.cli router``:
    "router"; it was read at a fixed place, which ``-P`` moved: every role read "swarm.cli"),
    or None for a process that is not one of the tool's."""
    if b"swarm.cli" not in cmd:
        return None
    i = cmd.index(b"swarm.cli") + 1
    return cmd[i].decode(errors="replace") if i < len(cmd) and cmd[i] else "?"


@benchmark("memory")
def bench_memory(quick: bool):
    """Memory of every process of a paced 10-UAV run, sampled mid-run."""
    import subprocess
    import tempfile

    n = 10
    rows = []
    with tempfile.TemporaryDirectory() as out:
        run_id = f"bench-mem-{os.urandom(3).hex()}"
        p = subprocess.Popen([*swarm_command(), "run", "--uavs", str(n),
                              "--steps", "60", "--pace", "0.1", "--out", out, "--run-id", run_id,
                              "--quiet", "--no-report"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(5.0)
        roles: dict[str, list[tuple[float, float]]] = {}
        for pid, role in run_processes(run_id).items():
            roles.setdefault(role, []).append(rss_pss_mb(pid))
        p.wait(120)
    for role, vals in sorted(roles.items()):
        rss = max(v[0] for v in vals)
        pss = max(v[1] for v in vals)
        uav = role == "uav"
        rows.append(result(f"memory_{role}_rss", rss, "MB",
                           target=Target("<", 60, " MB", on="value") if uav else "",
                           pss_mb=pss, processes=len(vals)))
    return rows


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "echo":
        sys.exit(echo_main(*sys.argv[2:]))
    print("usage: python -m swarm.bench.runtime echo ENDPOINT KEY_IN KEY_OUT", file=sys.stderr)
    sys.exit(2)
