"""The benchmark suite of ``swarm bench``: the performance record, every figure a ratio measured in the same run.

Each benchmark returns result rows ``{"name", "value", "unit", "baseline", "ratio", "target",
"met"}``; ``--json`` prints ``{"machine": {...}, "results": [...]}``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from fusion.planners.builtin import FimPlanner

BENCHMARKS = {}


def benchmark(name):
    def register(fn):
        BENCHMARKS[name] = fn
        return fn

    return register


def _plain(v):
    """numpy scalars to Python ones, so that every row is JSON."""
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def result(name, value, unit, baseline=None, ratio=None, target="", met=None, **extra):
    row = {"name": name, "value": value, "unit": unit, "baseline": baseline, "ratio": ratio,
           "target": target, "met": met}
    row.update(extra)
    return {k: _plain(v) for k, v in row.items()}


def _timeit(fn, repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls (seconds)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


class RequestRecorder(FimPlanner):
    """The fim planner, keeping every request it was given after step 5 (a plug-in: the
    benchmark captures real mid-mission problems through the same door a user's planner
    comes in)."""

    captured: list = []

    def plan(self, request):
        if request.step > 5:
            RequestRecorder.captured.append(request)
        return super().plan(request)


def _planner_requests(n: int, count: int, seed: int = 0):
    """Planning problems as they occur mid-mission: the requests of a real ``sim`` run of N
    UAVs on the paper scenario (steps 6 to 6 + count), captured at the planner."""
    from swarm.kernel.scenario import Scenario, with_overrides
    from swarm.sim.mission import run_mission

    RequestRecorder.captured = []
    run_mission(with_overrides(Scenario(), uavs=n, steps=6 + count, seed=seed), "grid",
                f"{__name__}:RequestRecorder", keep_positions=False)
    return RequestRecorder.captured[:count]


@benchmark("planner")
def bench_planner(quick: bool):
    from fusion.planners.fim_planner import plan_fim, plan_fim_reference
    from fusion.planners.joint import plan_exhaustive
    from fusion.planners.objective import FimObjective

    rows = []
    count = 3 if quick else 10
    for n in (1, 3, 10, 30, 100):
        reqs = _planner_requests(n, count)
        t_fim = np.median([_timeit(lambda r=r: plan_fim(r), 1 if quick else 3) for r in reqs])
        if n <= 3:
            t_ex = np.median([_timeit(lambda r=r: plan_exhaustive(r), 1) for r in reqs])
            ratios = [FimObjective(r).det(plan_fim(r)) / FimObjective(r).det(plan_exhaustive(r))
                      for r in reqs]
            worst = float(min(ratios))
            rows.append(result(f"planner_fim_vs_exhaustive_det_N{n}", worst, "ratio (worst)",
                               baseline=1.0, ratio=worst, target=">= 0.999", met=worst >= 0.999))
            rows.append(result(f"planner_fim_speedup_vs_exhaustive_N{n}", float(t_ex / t_fim),
                               "x", baseline=float(t_ex * 1e3), ratio=float(t_ex / t_fim),
                               target=">= 1000x (N=3)" if n == 3 else "",
                               met=(t_ex / t_fim >= 1000) if n == 3 else None,
                               fim_ms=float(t_fim * 1e3), exhaustive_ms=float(t_ex * 1e3)))
        if n >= 10:
            t = time.perf_counter()
            refs = [plan_fim_reference(r, starts=2 if quick else 4) for r in reqs]
            t_ref = (time.perf_counter() - t) / len(reqs)
            ratios = [FimObjective(r).det(plan_fim(r)) / FimObjective(r).det(h)
                      for r, h in zip(reqs, refs)]
            worst = float(min(ratios))
            rows.append(result(f"planner_fim_vs_multistart_det_N{n}", worst, "ratio (worst)",
                               baseline=1.0, ratio=worst,
                               target=">= 0.995 (N=100)" if n == 100 else "",
                               met=(worst >= 0.995) if n == 100 else None,
                               median_ratio=float(np.median(ratios)),
                               reference_ms=t_ref * 1e3))
        if n == 3:
            # the batched planner with one run vs the single-run one: why both exist
            t_b1 = np.median([_timeit(lambda r=r: _plan_batch_of_one(r), 1 if quick else 3)
                              for r in reqs])
            rows.append(result("planner_batch_of_one_vs_single_N3", float(t_b1 / t_fim), "x",
                               baseline=float(t_fim * 1e3), ratio=float(t_b1 / t_fim),
                               target="(> 1: the live fusion keeps the single-run ascent)",
                               batch_ms=float(t_b1 * 1e3)))
        rows.append(result(f"planner_fim_time_N{n}", float(t_fim * 1e3), "ms/step",
                           target="~10 ms (N=100)" if n == 100 else "",
                           met=(t_fim * 1e3 <= 15.0) if n == 100 else None))
    return rows


def _plan_batch_of_one(r):
    from fusion.batch import BatchRequest, plan_fim_batch

    return plan_fim_batch(BatchRequest(r.positions[None], r.headings[None], r.estimate[None],
                                       r.prior_information[None], r.exponent, r.d0_m,
                                       r.sigma_db, r.limits))[0]


@benchmark("montecarlo")
def bench_montecarlo(quick: bool):
    """``swarm sim --runs R --steps 100`` (N = 3, grid + fim) against the plain loop, one
    mission after another in this process, on the same seeds; statistics compared."""
    from fusion.metrics import per_step_stats
    from swarm.kernel.scenario import Scenario, with_overrides
    from swarm.sim.mission import run_mission
    from swarm.sim.montecarlo import monte_carlo

    runs, loop_runs = (128, 4) if quick else (1000, 16)
    sc = with_overrides(Scenario(), uavs=3, steps=100, seed=0)

    def plain(seeds):
        t = time.perf_counter()
        out = [run_mission(sc, "grid", "fim", seed, keep_positions=False) for seed in seeds]
        return out, time.perf_counter() - t

    # the loop's runs half before and half after the fast run: a noisy machine's slow spell
    # does not land on one side only
    first, t_first = plain(range(loop_runs // 2))
    t = time.perf_counter()
    fast = monte_carlo(sc, "grid", "fim", runs)
    t_fast = (time.perf_counter() - t) / runs
    second, t_second = plain(range(loop_runs // 2, loop_runs))
    loop = first + second
    t_loop = (t_first + t_second) / loop_runs
    same = per_step_stats(fast[:loop_runs]) == per_step_stats(loop)
    ratio = t_loop / t_fast
    return [result("montecarlo_speedup_N3", float(t_fast * runs), "s", baseline=t_loop * runs,
                   ratio=float(ratio), target=">= 10x the plain loop, same statistics",
                   met=bool(ratio >= 10.0 and same), runs=runs, steps=100,
                   loop_ms_per_run=t_loop * 1e3, fast_ms_per_run=t_fast * 1e3,
                   same_statistics=bool(same), workers=os.cpu_count())]


def machine_info() -> dict:
    return {"python": platform.python_version(), "platform": platform.platform(),
            "cpus": os.cpu_count(), "numpy": np.__version__}


def bench_main(args) -> int:
    from swarm.kernel.errors import UsageError

    names = [n for n in BENCHMARKS if not args.only or any(n.startswith(o) for o in args.only)]
    if not names:
        raise UsageError(f"no benchmark matches {args.only} (have {', '.join(BENCHMARKS)})")
    rows = []
    for name in names:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        rows += BENCHMARKS[name](args.quick)
    out = {"machine": machine_info(), "results": rows}
    if args.json:
        print(json.dumps(out))
    _table(rows, sys.stderr if args.json else sys.stdout)
    if args.png:
        from swarm.commands.bench_plot import plot_bench

        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        if plot_bench(rows, out["machine"], args.png):
            print(f"plot: {args.png}", file=sys.stderr)
    return 0


def _table(rows, stream) -> None:
    from rich.table import Table

    from swarm.kernel.terminal import console

    t = Table(title="swarm bench")
    for col in ("name", "value", "unit", "baseline", "ratio", "target", "met"):
        t.add_column(col)

    def fmt(v):
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    for r in rows:
        t.add_row(*(fmt(r[c]) for c in ("name", "value", "unit", "baseline", "ratio", "target",
                                        "met")))
    console(stream, width=140).print(t)


# -- distributed benchmarks --------------------------------------------------------------------
def _swarm(*args, timeout=600, **kw):
    import subprocess

    return subprocess.run([sys.executable, "-m", "swarm.cli", *args], capture_output=True,
                          text=True, timeout=timeout, **kw)


class _Router:
    """A router process on a free loopback port, for the duration of a benchmark."""

    def __enter__(self):
        import subprocess

        from swarm.kernel.bus import free_port
        from swarm.runtime.launcher import Child, wait_port

        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--listen",
                                      self.endpoint], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wait_port("127.0.0.1", self.port, 15.0, Child("router", [], self.proc))
        return self

    def __exit__(self, *exc):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except Exception:
            self.proc.kill()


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
    echo = subprocess.Popen([sys.executable, "-m", "swarm.commands.benchmarks", "echo", endpoint, key_in,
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


def run_json(*args) -> dict:
    p = _swarm("run", *args, "--json", "--quiet", "--no-report")
    if p.returncode != 0:
        raise RuntimeError(f"swarm run {' '.join(args)} failed: {p.stderr[-500:]}")
    return json.loads(p.stdout)


def step_time_from_recording(path: str) -> float:
    from logs.reader import read_recording

    rec = read_recording(path)
    t = {}
    for m in rec.by_topic("/fusion/estimate"):
        d = json.loads(m.data)
        t[d["step"]] = m.log_time
    steps = sorted(k for k in t if k >= 1)
    return (t[steps[-1]] - t[steps[0]]) / 1e9 / (steps[-1] - steps[0])


@benchmark("lockstep")
def bench_lockstep(quick: bool):
    import tempfile

    from swarm.kernel.scenario import Scenario, with_overrides
    from swarm.sim.mission import run_mission

    rows = []
    with _Router() as router:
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
                               target="<= 3x (rtt + compute)" if n == 3 else "",
                               met=(step / budget <= 3.0) if n == 3 else None,
                               compute_ms=compute * 1e3, lost=s["lost"]))
            if n == 3:
                rows.append(result("run_to_first_step_N3", s["first_step_s"], "s",
                                   target="< 3 s", met=s["first_step_s"] < 3.0))
        if not quick:
            # 100 UAV processes (plus router, recorder, fusion) on this machine, lockstep
            big = run_json("--uavs", "100", "--steps", "5", "--out", out,
                            "--run-id", "bench-100")
            members = len(big.get("members", []))
            rows.append(result("lockstep_100_uav_processes", members, "UAVs at the end",
                               baseline=100, ratio=members / 100,
                               target="complete, lost 0", met=bool(
                                   big["complete"] and big["lost"] == 0 and members == 100),
                               steps=big["steps"], lost=big["lost"],
                               messages=big["messages"], first_step_s=big["first_step_s"],
                               wall_s=big["wall_s"]))
    return rows


def _rss_mb(pid: int) -> tuple[float, float]:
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


@benchmark("memory")
def bench_memory(quick: bool):
    """Memory of every process of a paced 10-UAV run, sampled mid-run."""
    import subprocess
    import tempfile

    n = 10
    rows = []
    with tempfile.TemporaryDirectory() as out:
        run_id = f"bench-mem-{os.urandom(3).hex()}"
        p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", "--uavs", str(n),
                              "--steps", "60", "--pace", "0.1", "--out", out, "--run-id", run_id,
                              "--quiet", "--no-report"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(5.0)
        roles: dict[str, list[tuple[float, float]]] = {}
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
            except OSError:
                continue
            text = b" ".join(cmd).decode(errors="replace")
            if run_id not in text or "swarm.cli" not in text:
                continue
            role = cmd[3].decode() if len(cmd) > 3 else "?"
            roles.setdefault(role, []).append(_rss_mb(int(pid)))
        p.wait(120)
    for role, vals in sorted(roles.items()):
        rss = max(v[0] for v in vals)
        pss = max(v[1] for v in vals)
        uav = role == "uav"
        rows.append(result(f"memory_{role}_rss", rss, "MB", target="< 60 MB" if uav else "",
                           met=(rss < 60.0) if uav else None, pss_mb=pss, processes=len(vals)))
    return rows


@benchmark("recorder")
def bench_recorder(quick: bool):
    """Recorder sustained rate with nothing lost, replay --max rate, bytes per message."""
    import subprocess
    import tempfile

    from swarm.kernel.bus import make_config, open_session, reliable_publisher

    count = 20000 if quick else 100000
    rows = []
    with tempfile.TemporaryDirectory() as out, _Router() as router:
        run_id = f"bench-rec-{os.urandom(3).hex()}"
        path = Path(out) / "flood.mcap"
        rec = subprocess.Popen([sys.executable, "-m", "swarm.cli", "record", "--run-id", run_id,
                                "--connect", router.endpoint, "--output", str(path),
                                "--no-foxglove"], stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        session = open_session(make_config("client", connect=[router.endpoint]))
        try:
            prefix = f"swarm/{run_id}"
            end = time.monotonic() + 20
            while time.monotonic() < end and not any(
                    r.ok is not None for r in session.liveliness().get(f"{prefix}/alive/recorder/*",
                                                                       timeout=1.0)):
                time.sleep(0.1)
            from swarm.kernel.messages import RssSample, encode

            pub = reliable_publisher(session, f"{prefix}/uav/1/rss")
            msgs = [encode(RssSample(run=run_id, sender="uav/1", step=i, seq=i, t_wall=0.0,
                                     uav_id=1, position=(1234.5678 + i, -987.654321),
                                     heading=0.123456789, rss_db=-71.23456789))
                    for i in range(1, count + 1)]
            t0 = time.perf_counter()
            for m in msgs:
                pub.put(m)
            t_pub = time.perf_counter() - t0
            got = 0
            end = time.monotonic() + 120
            from swarm.runtime.watch import recorder_status

            while time.monotonic() < end:
                st = recorder_status(session, f"{prefix}/recorder/status")
                got = st["messages"] if st else 0
                if got >= count:
                    break
                time.sleep(0.05)
            t_all = time.perf_counter() - t0
        finally:
            session.close()
            rec.send_signal(__import__("signal").SIGINT)
            rec.wait(60)
        from logs.reader import read_recording

        recd = read_recording(path)
        recorded = len(recd.by_topic("/rss"))
        rate = count / t_all
        rows.append(result("recorder_msgs_per_s", rate, "msg/s", baseline=count / t_pub,
                           ratio=rate / (count / t_pub), target=">= 50000, lost 0",
                           met=rate >= 50000 and recorded == count, lost=count - recorded,
                           publisher_msgs_per_s=count / t_pub))
        rows.append(result("recording_bytes_per_msg", path.stat().st_size / max(recorded, 1),
                           "B/msg", baseline=float(np.mean([len(m) for m in msgs])),
                           ratio=path.stat().st_size / max(recorded, 1) / np.mean(
                               [len(m) for m in msgs]), target="(zstd vs. raw JSON)"))
        # replay --max, to the same router (nobody subscribed: the publish path only)
        p = _swarm("replay", str(path), "--max", "--json", "--connect", router.endpoint,
                   "--warmup", "0")
        res = json.loads(p.stdout)
        # end to end: read the file, select, publish every message (no subscriber attached)
        e2e = res["published"] / (res["read_s"] + res["wall_s"])
        rows.append(result("replay_max_msgs_per_s", e2e, "msg/s",
                           baseline=res["messages_per_s"], ratio=e2e / res["messages_per_s"],
                           target=">= 100000 (read + publish)", met=e2e >= 100000,
                           publish_only_msgs_per_s=res["messages_per_s"]))
    return rows


class _Pages:
    """Two pages following a viewer over its WebSocket, in a thread: the latency from each
    frame's publication (the fusion's t_wall) to its arrival at the page."""

    def __init__(self, port: int, count: int = 2):
        import threading

        self.port, self.count = port, count
        self.latencies: list[float] = []
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import asyncio

        asyncio.run(self._all())

    async def _all(self):
        import asyncio

        await asyncio.gather(*(self._page() for _ in range(self.count)))

    async def _page(self):
        import asyncio

        import websockets

        end = time.monotonic() + 60
        while not self.stop and time.monotonic() < end:
            try:
                async with websockets.connect(f"ws://127.0.0.1:{self.port}/ws") as ws:
                    first = True
                    while not self.stop:
                        try:
                            msg = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
                        except asyncio.TimeoutError:
                            continue
                        now = time.time()
                        for item in msg.get("items", []):
                            if item.get("type") == "frame" and not first:
                                self.latencies.append(now - item["t_wall"])
                        first = False  # the first batch is history, not news
                return
            except websockets.ConnectionClosed:
                return  # the viewer stopped with the run
            except OSError:
                await asyncio.sleep(0.05)

    def close(self):
        self.stop = True
        self.thread.join(10)


@benchmark("viewer")
def bench_viewer(quick: bool):
    """Lockstep step time with a viewer and two open pages vs without (runs alternated), and
    bus -> page latency (p95)."""
    import tempfile

    from swarm.kernel.bus import free_port

    steps = 40 if quick else 150
    reps = 1 if quick else 3
    times = {"without": [], "with": []}
    pages_latency = []
    with tempfile.TemporaryDirectory() as out:
        for rep in range(reps):
            for mode in ("without", "with"):
                run_id = f"bench-view-{mode}-{rep}"
                extra, pages = [], None
                if mode == "with":
                    http, fox = free_port(), free_port()
                    extra = ["--view", "--view-http", f"127.0.0.1:{http}", "--view-foxglove",
                             f"127.0.0.1:{fox}"]
                    pages = _Pages(http)
                try:
                    s = run_json("--uavs", "3", "--steps", str(steps), "--out", out,
                                  "--run-id", run_id, *extra)
                finally:
                    if pages is not None:
                        pages.close()
                        pages_latency += pages.latencies
                times[mode].append(step_time_from_recording(s["mcap"]))
    t_without, t_with = float(np.median(times["without"])), float(np.median(times["with"]))
    p95 = float(np.percentile(pages_latency, 95)) * 1e3 if pages_latency else float("nan")
    return [result("viewer_step_time_ratio_N3", t_with / t_without, "x",
                   baseline=t_without * 1e3, ratio=t_with / t_without,
                   target="<= 1.1x (viewer + 2 pages vs none)", met=t_with / t_without <= 1.1,
                   with_ms=t_with * 1e3, without_ms=t_without * 1e3),
            result("viewer_latency_p95", p95, "ms", target="<= 100 ms (bus -> page)",
                   met=p95 <= 100.0, frames=len(pages_latency),
                   median_ms=float(np.median(pages_latency)) * 1e3 if pages_latency else None)]


@benchmark("sweep")
def bench_sweep(quick: bool):
    """A 4-cell x 100-run sweep on the local cluster vs the same four `swarm sim` commands one
    after another (each on every core), end to end from the command line."""
    import tempfile

    runs, steps = (20, 20) if quick else (100, 60)
    cells = [(n, p) for n in (1, 2) for p in ("fim", "straight")]
    with tempfile.TemporaryDirectory() as out:
        f = Path(out) / "sweep.toml"
        f.write_text(f"[sweep]\nruns = {runs}\nsteps = {steps}\nseed = 0\n[grid]\n"
                     f"uavs = [1, 2]\nplanner = [\"fim\", \"straight\"]\n")
        t = time.perf_counter()
        for n, planner in cells:
            p = _swarm("sim", "--runs", str(runs), "--steps", str(steps), "--uavs", str(n),
                       "--planner", planner, "--quiet", "--json")
            assert p.returncode == 0, p.stderr[-500:]
        t_sims = time.perf_counter() - t
        t = time.perf_counter()
        p = _swarm("sweep", str(f), "--out", str(Path(out) / "s"), "--quiet", "--json")
        t_sweep = time.perf_counter() - t
        ok = p.returncode == 0
    return [result("sweep_vs_sims_4x100", t_sweep, "s", baseline=t_sims,
                   ratio=t_sweep / t_sims, target="<= 1.1x (4 sims one after another)",
                   met=ok and t_sweep / t_sims <= 1.1, runs=runs, steps=steps, cells=4)]


@benchmark("chaos")
def bench_chaos(quick: bool):
    """Chaos runs per minute: `swarm chaos` (N = 3, 40 steps), each run real and checked;
    and with ``--replay-check`` over the reproducible kinds (every seed run twice and the
    two histories compared step by step), in the same bench run."""
    import tempfile

    runs, steps = (1, 20) if quick else (3, 40)
    reproducible = "kill,stop,pause,partition,inject,drop,duplicate,reorder,late"
    rows = []
    for label, extra in (("chaos_runs_per_minute", []),
                         ("chaos_replay_check_runs_per_minute",
                          ["--replay-check", "--kinds", reproducible])):
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            p = _swarm("chaos", "--seed", "0", "--runs", str(runs), "--steps", str(steps),
                       "--out", out, "--json", "--quiet", *extra, timeout=3600)
            wall = time.perf_counter() - t
            summary = json.loads(p.stdout) if p.stdout.strip() else {"ok": False, "runs": []}
        identical = sum(r.get("replay") == "identical" for r in summary["runs"])
        rows.append(result(label, 60.0 * runs / wall, "runs/min", target="(N=3, 40 steps)",
                           met=None if not extra else identical == runs,
                           passed=sum(r["ok"] for r in summary["runs"]), runs=runs,
                           steps=steps, kinds=summary.get("kinds"),
                           all_passed=bool(summary["ok"]),
                           **({"identical_pairs": identical} if extra else {})))
    return rows


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "echo":
        sys.exit(echo_main(*sys.argv[2:]))
    print("usage: python -m swarm.commands.benchmarks echo ENDPOINT KEY_IN KEY_OUT", file=sys.stderr)
    sys.exit(2)


@benchmark("emitters")
def bench_emitters(quick: bool):
    """The planner against its bound: fim's median steps until the error stays under 100 m,
    against ``clairvoyant`` (fim given the true source: it uses the truth, a bound, not a
    planner), N = 1..3, on the paper's channel and with Pt unknown (the prior's centre 6 dB
    off); 200 runs (quick: 40), seeds 0.., 60 steps."""
    from fusion.metrics import steps_to_converge
    from swarm.kernel.scenario import EstimatorModel, Scenario, with_overrides
    from swarm.sim.montecarlo import monte_carlo

    runs = 40 if quick else 200
    cases = {"paper": Scenario(),
             "pt_unknown": Scenario(estimator=EstimatorModel(pt="unknown",
                                                             pt_range_dbm=(4.0, 44.0)))}
    rows = []
    for label, base in cases.items():
        for n in (1, 2, 3):
            sc = with_overrides(base, uavs=n, steps=60, seed=0)
            steps = {}
            for planner in ("fim", "clairvoyant"):
                t = time.perf_counter()
                res = monte_carlo(sc, "grid", planner, runs)
                steps[planner] = (float(np.median([steps_to_converge(r.errors) for r in res])),
                                  time.perf_counter() - t)
            (fim, t_fim), (clair, t_clair) = steps["fim"], steps["clairvoyant"]
            rows.append(result(f"fim_vs_clairvoyant_steps_{label}_N{n}", fim, "steps",
                               baseline=clair, ratio=fim / clair,
                               target="<= 1.3x clairvoyant (which uses the truth)",
                               met=bool(fim / clair <= 1.3), runs=runs, fim_wall_s=t_fim,
                               clairvoyant_wall_s=t_clair))
    return rows
