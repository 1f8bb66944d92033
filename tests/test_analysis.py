"""Recordings as tables (swarm export, logs.load) and parameter sweeps on a real Dask cluster."""

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections import Counter
from pathlib import Path

import pandas as pd
import pytest
from mcap.reader import make_reader

from helpers import SWARM, swarm_json, wait_gone
from swarm.kernel.bus import free_port

INJECT = """
[[fault]]
step = 4
kind = "inject"
target = "uav/1"
input = "malformed"
count = 3

[[fault]]
step = 6
kind = "kill"
target = "uav/2"
until_step = 8
"""


def cli(*args, timeout=600, **kw):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("tables")
    (out / "faults.toml").write_text(INJECT)
    run_id = f"t-tab-{uuid.uuid4().hex[:8]}"
    s = swarm_json("run", "--steps", "12", "--out", str(out), "--run-id", run_id, "--faults",
                   str(out / "faults.toml"), "--quiet", "--no-report")
    assert wait_gone(run_id) == []
    return s


def mcap_messages(path):
    with open(path, "rb") as fh:
        return [(c.topic, m) for _s, c, m in make_reader(fh).iter_messages()]


def test_export_rows_are_exactly_the_recordings_messages(recording, tmp_path):
    p = cli("export", recording["mcap"], "--format", "parquet", "--out", str(tmp_path / "pq"),
            "--json")
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout)["rows"]
    msgs = mcap_messages(recording["mcap"])
    by_kind = Counter()
    for topic, _m in msgs:
        tail = topic.split("/", 2)[2] if topic.startswith("swarm/") else topic
        kind = ("rss" if tail.endswith("/rss") else "waypoints" if tail.endswith("/waypoint")
                else "ticks" if tail.endswith("/tick")
                else "estimates" if tail == "fusion/estimate" else "events" if tail == "event"
                else "truth" if tail == "truth" else None)
        if kind:
            by_kind[kind] += 1
    problems = pd.read_parquet(tmp_path / "pq" / "problems.parquet")
    assert len(problems) >= 3  # the three malformed forgeries, named
    bad = Counter("rss" if t.endswith("/rss") else t for t in problems["topic"])
    for kind in ("rss", "waypoints", "ticks", "estimates", "events", "truth"):
        assert rows[kind] + bad.get(kind, 0) == by_kind[kind], kind
    rss = pd.read_parquet(tmp_path / "pq" / "rss.parquet")
    assert str(rss["uav"].dtype) == "int32" and str(rss["x"].dtype) == "float64"
    assert str(rss["log_time"].dtype).startswith("datetime64[us")  # what engines compute on
    # the values, one by one, against the mcap library's own read of the file
    want = []
    for topic, m in msgs:
        if topic.endswith("/rss"):
            try:
                d = json.loads(m.data)
                want.append((d["uav_id"], d["seq"], d["position"][0], d["position"][1],
                             d["rss_db"], m.log_time // 1000))
            except (ValueError, KeyError):
                continue
    got = list(zip(rss["uav"], rss["seq"], rss["x"], rss["y"], rss["rss_db"],
                   rss["log_time"].astype("int64")))
    assert sorted(got) == sorted(want)
    # DuckDB, as its users write it: time arithmetic on the columns as they come
    import duckdb

    [(span, first_ms, n)] = duckdb.sql(
        f"select max(log_time) - min(log_time), epoch_ms(min(log_time)), count(*) "
        f"from '{tmp_path / 'pq' / 'rss.parquet'}'").fetchall()
    assert n == len(rss) and abs(first_ms - min(w[5] for w in want) / 1000) <= 1
    assert round(span.total_seconds() * 1e6) == max(w[5] for w in want) - min(w[5] for w in want)
    est = pd.read_parquet(tmp_path / "pq" / "estimates.parquet")
    assert est["step"].max() == 12 and est["error_m"].notna().all()
    assert list(est["members"].iloc[-1]) == [1, 2, 3]
    members = pd.read_parquet(tmp_path / "pq" / "membership.parquet")
    assert (members[members["id"] == "2"]["role"] == "uav").sum() == 2  # killed and back
    meta = pd.read_parquet(tmp_path / "pq" / "metadata.parquet")
    assert {"swarm.run", "swarm.scenario", "swarm.faults"} <= set(meta["name"])
    p = cli("export", recording["mcap"], "--format", "csv", "--out", str(tmp_path / "csv"))
    assert p.returncode == 0, p.stderr
    assert len(pd.read_csv(tmp_path / "csv" / "rss.csv")) == len(rss)
    again = cli("export", recording["mcap"], "--out", str(tmp_path / "pq"))
    assert again.returncode == 2 and "exists" in again.stderr


def test_load_is_lazy_and_reads_cut_and_multi_piece_recordings(recording, tmp_path):
    code = ("import sys; from logs import load; r = load(sys.argv[1]); "
            "print('pandas' in sys.modules); print(len(r.estimates)); "
            "print('pandas' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code, recording["mcap"]], capture_output=True,
                       text=True, timeout=120)
    before, n, after = p.stdout.split()
    assert (before, after) == ("False", "True") and int(n) >= 13, p.stdout + p.stderr
    from logs import load

    data = Path(recording["mcap"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    t = load(cut)
    assert not t.recording.complete
    assert len(t.rss) == sum(1 for m in t.recording.messages if m.topic.endswith("/rss")) - \
        sum(1 for x in t.problems["topic"] if x.endswith("/rss"))
    whole = load(recording["mcap"])
    both = load(recording["mcap"], cut)  # a second piece holding copies: kept once
    assert len(both.rss) == len(whole.rss) and len(both.estimates) == len(whole.estimates)


SWEEP = """
[sweep]
runs = 12
steps = 15
seed = 5
[grid]
uavs = [1, 2]
planner = ["fim", "straight"]
"""


def cell_of(out: Path, settings: dict) -> dict:
    for f in (out / "cells").glob("*.json"):
        d = json.loads(f.read_text())
        if d["settings"] == settings:
            return d["summary"]
    raise KeyError(settings)


def test_a_sweep_equals_swarm_sim_cell_by_cell_and_resumes(tmp_path):
    f = tmp_path / "sweep.toml"
    f.write_text(SWEEP)
    out = tmp_path / "out"
    p = cli("sweep", str(f), "--out", str(out), "--json", "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["computed"] == 4 and len(s["cells"]) == 4
    for uavs in (1, 2):
        for planner in ("fim", "straight"):
            sim = swarm_json("sim", "--runs", "12", "--steps", "15", "--seed", "5", "--uavs",
                             str(uavs), "--planner", planner, "--quiet")
            cell = cell_of(out, {"uavs": uavs, "planner": planner})
            assert cell["per_step"] == sim["per_step"] and cell["final"] == sim["final"]
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 4 * 15 and {"uavs", "planner", "step", "median_error_m",
                                  "frac_within_100m", "nees"} <= set(df.columns)
    for png in ("within_100m.png", "steps_to_100m.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    again = cli("sweep", str(f), "--out", str(out), "--json", "--quiet")
    assert again.returncode == 0 and json.loads(again.stdout)["computed"] == 0
    assert "4 already computed" in again.stderr


@pytest.mark.parametrize("text,key", [
    ("[grid]\nbogus = [1]\n", "grid.bogus"),
    ("[grid]\nuavs = []\n", "grid.uavs"),
    ("[grid]\nuavs = ['two']\n", "grid.uavs"),
    ("[grid]\n\"channel.sigma_db\" = ['x']\n", "grid.channel.sigma_db"),
    ("[sweep]\nruns = 'many'\n[grid]\nuavs = [1]\n", "sweep.runs"),
    ("[sweep]\nfoo = 1\n[grid]\nuavs = [1]\n", "sweep.foo"),
    ("[grid]\nplanner = ['nope']\n", "unknown planner 'nope'"),
])
def test_a_bad_sweep_file_exits_2_naming_the_key(tmp_path, text, key):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    p = cli("sweep", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], p.stderr


def _processing_on(addr: str, worker: str) -> int:
    from distributed import Client

    with Client(addr, timeout="10s") as c:
        return len(c.processing().get(worker, ()))


def test_a_worker_killed_mid_sweep_costs_only_its_tasks(tmp_path):
    """A real scheduler and two real worker processes (the `dask` CLIs); one is SIGKILLed
    while it computes: Dask retries its tasks and the cells equal an undisturbed sweep's."""
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                              start_new_session=True)]
    f = tmp_path / "sweep.toml"
    f.write_text("[sweep]\nruns = 16\nsteps = 25\nseed = 1\n[grid]\nuavs = [4]\n"
                 "planner = [\"fim\", \"straight\"]\n")
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                           addr, "--nworkers", "1", "--nthreads", "1",
                                           "--no-dashboard", "--name", f"w{len(procs)}"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          env=env, start_new_session=True))
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
            victim = next(w for w, info in c.scheduler_info()["workers"].items()
                          if info.get("name") == "w2")
        sweep = subprocess.Popen([*SWARM, "sweep", str(f), "--scheduler", addr, "--out",
                                  str(tmp_path / "hurt"), "--json", "--quiet"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + 120
        while time.monotonic() < end and _processing_on(addr, victim) == 0:
            time.sleep(0.1)
        assert _processing_on(addr, victim) > 0, "the victim never got a task"
        os.killpg(procs[2].pid, signal.SIGKILL)
        out, err = sweep.communicate(timeout=600)
        assert sweep.returncode == 0, err[-3000:]
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(10)
    p = cli("sweep", str(f), "--out", str(tmp_path / "calm"), "--workers", "1", "--quiet",
            "--json")
    assert p.returncode == 0, p.stderr
    for planner in ("fim", "straight"):
        hurt = cell_of(tmp_path / "hurt", {"uavs": 4, "planner": planner})
        calm = cell_of(tmp_path / "calm", {"uavs": 4, "planner": planner})
        assert hurt["per_step"] == calm["per_step"] and hurt["final"] == calm["final"]
