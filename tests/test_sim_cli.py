import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fusion.metrics import per_step_stats, steps_to_converge
from swarm.sim.mission import run_mission
from swarm.sim.montecarlo import monte_carlo
from swarm.kernel.scenario import Scenario, ScenarioError, from_dict, load, with_overrides


def run_cli(*args, input=None):
    return subprocess.run([sys.executable, "-m", "swarm.cli", *args], capture_output=True,
                          text=True, timeout=300, input=input)


def test_same_seed_same_trace_bit_for_bit():
    sc = with_overrides(Scenario(), uavs=3, steps=15, seed=11)
    a = run_mission(sc, "grid", "fim").trace()
    b = run_mission(sc, "grid", "fim").trace()
    assert json.dumps(a) == json.dumps(b)
    c = run_mission(with_overrides(sc, seed=12), "grid", "fim").trace()
    assert json.dumps(a) != json.dumps(c)


def test_cli_trace_round_trips_floats_exactly():
    p = run_cli("sim", "--steps", "5", "--seed", "3", "--json", "--trace", "--quiet")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    direct = run_mission(with_overrides(Scenario(), steps=5, seed=3), "grid", "fim").trace()
    assert out["trace"] == direct  # repr round-trip: equal floats, not approximately
    for key in ("uavs", "runs", "steps", "seed", "estimator", "planner", "per_step", "final",
                "wall_s"):
        assert key in out
    for key in ("step", "median_error_m", "p95_error_m", "rmse_true_m", "sqrt_trace_p_m",
                "pcrlb_m", "nees", "frac_within_100m"):
        assert key in out["per_step"][0]
    assert [s["step"] for s in out["per_step"]] == [1, 2, 3, 4, 5]


def test_monte_carlo_parallel_equals_serial_and_run_r_is_seed_plus_r():
    sc = with_overrides(Scenario(), uavs=2, steps=8, seed=40)
    par = monte_carlo(sc, "grid", "fim", 4, workers=2)
    ser = monte_carlo(sc, "grid", "fim", 4, workers=1)
    assert per_step_stats(par) == per_step_stats(ser)
    alone = run_mission(with_overrides(sc, seed=42), "grid", "fim")
    np.testing.assert_array_equal(par[2].estimates, alone.estimates)


@pytest.mark.parametrize("n", [1, 2])
def test_default_estimator_localises_paper_scenario(n):
    sc = with_overrides(Scenario(), uavs=n, seed=5)
    errs = [run_mission(sc, "grid", "fim", seed).errors[-1] for seed in range(5, 9)]
    assert max(errs) < 100.0


def test_steps_to_converge():
    assert steps_to_converge(np.array([500, 50, 200, 80, 20.0])) == 4.0
    assert steps_to_converge(np.array([500, 50, 200.0])) == float("inf")
    assert steps_to_converge(np.array([5.0, 5.0])) == 1.0


@pytest.mark.parametrize("toml,field", [
    ("[channel]\nsigma_db = 0\n", "sigma_db"),
    ("[channel]\nsigma_db = 'x'\n", "channel.sigma_db"),
    ("[uavs]\ncount = 0\n", "count"),
    ("[uavs]\nr_min_m = 500.0\nr_max_m = 100.0\n", "r_min_m"),
    ("[uavs]\nbogus = 1\n", "bogus"),
    ("[nope]\n", "nope"),
    ("[area]\nradius_m = -1\n", "radius_m"),
    ("[run]\nsteps = 1.5\n", "run.steps"),
    ("[channel\n", "not valid TOML"),
])
def test_bad_scenario_exits_2_with_one_line_naming_the_field(tmp_path, toml, field):
    f = tmp_path / "s.toml"
    f.write_text(toml)
    p = run_cli("sim", "--scenario", str(f), "--quiet")
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert field in lines[0]
    with pytest.raises(ScenarioError):
        load(f)


@pytest.mark.parametrize("args", [["--uavs", "0"], ["--steps", "x"], ["--seed", "-1"],
                                  ["--planner", "nope"], ["--runs", "2", "--trace"],
                                  ["--scenario", "/nonexistent.toml"]])
def test_bad_arguments_exit_2(args):
    p = run_cli("sim", "--quiet", *args)
    assert p.returncode == 2
    assert "error" in p.stderr and "Traceback" not in p.stderr


def test_scenario_overrides_and_more_uav_rule():
    sc = with_overrides(Scenario(), uavs=25)
    starts = sc.start_positions()
    assert starts[1] == (2000.0, 3000.0) and starts[3] == (1000.0, 2000.0)
    pts = np.array(list(starts.values()))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)[np.triu_indices(25, 1)]
    assert d.min() >= sc.uavs.r_min_m and d.max() <= sc.uavs.r_max_m
    assert from_dict({"uavs": {"count": 1}}).uavs.count == 1


def pair_distances(sc) -> np.ndarray:
    pts = np.array(list(sc.start_positions().values()))
    a, b = np.triu_indices(len(pts), 1)
    return np.linalg.norm(pts[a] - pts[b], axis=-1)


@pytest.mark.parametrize("n,r_max_m", [(4, None), (10, None), (100, None), (1000, 60000.0),
                                       (3000, 100000.0), (1000, 48000.0)])
def test_uavs_past_the_listed_starts_start_where_every_limit_holds(n, r_max_m):
    """Every pair at least r_min + 2 v T + 100 m apart and the swarm at most r_max - (2 v T
    + 100 m) across: no heading breaks a limit in the first step (the paper's limits up to
    100 UAVs; r_max as large as the swarm needs past that, 48 km just above what the
    refusal of 1000 on the paper's limits asks for)."""
    base = Scenario() if r_max_m is None else from_dict({"uavs": {"r_max_m": r_max_m}})
    sc = with_overrides(base, uavs=n)
    u = sc.uavs
    margin = 2 * u.step_m + 100.0
    d = pair_distances(sc)
    assert d.min() >= u.r_min_m + margin - 1e-6
    assert d.max() <= u.r_max_m - margin
    assert [sc.start_positions()[j] for j in (1, 2, 3)] == list(u.starts_m)


def test_the_lattice_keeps_set_columns_and_centres_without_listed_starts():
    sc = from_dict({"uavs": {"count": 12, "lattice_columns": 3, "starts_m": []},
                    "area": {"center_m": [500.0, -200.0]}})
    pts = np.array(list(sc.start_positions().values()))
    assert len(set(pts[:, 0])) == 3 and len(set(pts[:, 1])) == 4  # 3 to a row, 4 rows
    assert np.allclose(pts.mean(axis=0), [500.0, -200.0])
    spacing = max(1000.0, sc.uavs.r_min_m + 2 * sc.uavs.step_m + 100.0)
    assert np.isclose(pair_distances(sc).min(), spacing)


def test_at_most_the_listed_starts_nothing_changes():
    """N <= 3 starts where it always did, whatever r_max (no lattice, no refusal)."""
    sc = from_dict({"uavs": {"count": 3, "r_max_m": 1500.0}})
    assert list(sc.start_positions().values()) == list(sc.uavs.starts_m)


@pytest.mark.parametrize("toml,field,fix", [
    ("[uavs]\nr_max_m = 2000.0\n", "r_max_m", "set r_max_m to at least 46300"),
    ("[uavs]\nr_max_m = 60000.0\nlattice_columns = 1\n", "lattice_columns",
     "leave lattice_columns out"),
])
def test_a_swarm_no_lattice_fits_is_refused_in_one_line(tmp_path, toml, field, fix):
    f = tmp_path / "s.toml"
    f.write_text(toml)
    p = run_cli("sim", "--uavs", "1000", "--scenario", str(f), "--steps", "1", "--quiet")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f"uavs: {field} = " in lines[0] and fix in lines[0], lines
    need = float(lines[0].rsplit("at least ", 1)[1].split()[0])
    if field == "r_max_m":  # the value it asks for is enough
        assert pair_distances(with_overrides(from_dict({"uavs": {"r_max_m": need}}),
                                             uavs=1000)).max() <= need


@pytest.mark.parametrize("args", [["uav", "--id", "0"], ["fusion", "--expect", "-1"],
                                  ["run", "--pace", "-1"], ["run", "--speed", "0"],
                                  ["run", "--deadline", "nan"], ["run", "--restarts", "-2"],
                                  ["run", "--run-id", "a/b"], ["uav", "--id", "1", "--run-id", "x y"],
                                  ["run", "--out", "/proc/no/such/dir"],
                                  ["replay", "/nonexistent.mcap"], ["rerun", "/nonexistent.mcap"],
                                  ["run", "--scenario", "/nonexistent.toml"]])
def test_bad_service_arguments_exit_2_with_one_line(args):
    p = run_cli(*args)
    assert p.returncode == 2, (args, p.stderr)
    lines = [line for line in p.stderr.strip().splitlines() if "error" in line]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        if d.name.isdigit() and int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.append(int(d.name))
    return out


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.parametrize("whole_group", [False, True])
def test_sim_interrupted_exits_130_and_leaves_no_worker(whole_group):
    """Ctrl-C (the terminal signals the whole group) or SIGINT to the command alone, while
    one mission at a time runs on worker processes (the straight planner)."""
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "sim", "--runs", "2000",
                          "--steps", "100", "--planner", "straight"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, start_new_session=True)
    try:
        end = time.monotonic() + 60
        while len(_children(p.pid)) < 2 and time.monotonic() < end:
            time.sleep(0.1)
        workers = _children(p.pid)
        assert workers, "the Monte Carlo started no worker processes"
        time.sleep(1.0)
        if whole_group:
            os.killpg(p.pid, signal.SIGINT)
        else:
            p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130
    assert err.decode().strip().splitlines()[-1] == "swarm sim: interrupted"
    end = time.monotonic() + 10
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.monotonic() < end:
        time.sleep(0.1)
    assert not [w for w in workers if Path(f"/proc/{w}").exists()]


def test_batched_sim_interrupted_exits_130_at_once():
    """The batched Monte Carlo runs on threads: Ctrl-C ends the batches under way at their
    next step, not when they would have finished."""
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "sim", "--runs", "2000",
                          "--steps", "100"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True)
    try:
        end = time.monotonic() + 60
        while _cpu_seconds(p.pid) < 4.0 and time.monotonic() < end:  # batches under way
            time.sleep(0.1)
        t = time.monotonic()
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=30)
        took = time.monotonic() - t
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130
    assert err.decode().strip().splitlines()[-1] == "swarm sim: interrupted"
    assert took < 5.0, f"{took:.1f} s from Ctrl-C to exit (a 256-run batch takes seconds)"
