"""Estimator and planner plug-ins, defined outside the project, through sim, run and rerun,
by ``module:Name`` and by entry point."""

import json
import os
import subprocess
import uuid
from pathlib import Path

import pytest

from helpers import SWARM, wait_gone

PLUGINS = Path(__file__).resolve().parent / "plugins"


def env_with(*paths):
    extra = os.pathsep.join(str(p) for p in paths)
    old = os.environ.get("PYTHONPATH")
    return dict(os.environ, PYTHONPATH=extra + (os.pathsep + old if old else ""))


def cli(*args, env, timeout=300):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


def test_plugins_by_module_name_through_sim_run_and_rerun(tmp_path):
    env = env_with(PLUGINS)
    names = ["--planner", "demo_plugins:ZigZag", "--estimator", "demo_plugins:CoarseGrid"]
    sim = cli("sim", "--steps", "8", "--trace", "--json", "--quiet", *names, env=env)
    assert sim.returncode == 0, sim.stderr
    s = json.loads(sim.stdout)
    assert s["planner"] == "demo_plugins:ZigZag" and s["estimator"] == "demo_plugins:CoarseGrid"
    default = json.loads(cli("sim", "--steps", "8", "--trace", "--json", "--quiet",
                             env=env).stdout)
    assert s["trace"] != default["trace"]  # the plug-ins did run
    run_id = f"t-plug-{uuid.uuid4().hex[:8]}"
    try:
        run = cli("run", "--steps", "8", "--trace", "--json", "--quiet", "--no-report",
                  "--out", str(tmp_path), "--run-id", run_id, *names, env=env)
    finally:
        assert wait_gone(run_id) == []
    assert run.returncode == 0, run.stderr[-2000:]
    r = json.loads(run.stdout)
    assert r["trace"] == s["trace"]  # the fusion process loaded the same plug-ins
    again = cli("rerun", r["mcap"], "--json", env=env)
    assert again.returncode == 0, again.stdout + again.stderr
    res = json.loads(again.stdout)
    assert res["identical"] and res["rerun"]["planner"] == "demo_plugins:ZigZag"


def test_plugins_found_by_entry_point_and_a_function_planner(tmp_path):
    dist = tmp_path / "demo_plugins-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: demo-plugins\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[uav_swarm_rss.planners]\nzigzag = demo_plugins:ZigZag\nspiral = demo_plugins:spiral\n"
        "[uav_swarm_rss.estimators]\ncoarse = demo_plugins:CoarseGrid\n")
    env = env_with(PLUGINS, tmp_path)
    by_name = cli("sim", "--steps", "6", "--trace", "--json", "--quiet", "--planner",
                  "zigzag", "--estimator", "coarse", env=env)
    by_path = cli("sim", "--steps", "6", "--trace", "--json", "--quiet", "--planner",
                  "demo_plugins:ZigZag", "--estimator", "demo_plugins:CoarseGrid", env=env)
    assert by_name.returncode == 0, by_name.stderr
    assert json.loads(by_name.stdout)["trace"] == json.loads(by_path.stdout)["trace"]
    spiral = cli("sim", "--steps", "4", "--json", "--quiet", "--planner", "spiral", env=env)
    assert spiral.returncode == 0, spiral.stderr
    # the built-in ones are still there, found the same way
    assert cli("sim", "--steps", "2", "--quiet", "--planner", "circle", env=env).returncode == 0


@pytest.mark.parametrize("name,text", [("nope", "unknown planner 'nope'"),
                                       ("no_such_module:X", "cannot load"),
                                       ("demo_plugins:Missing", "cannot load"),
                                       ("demo_plugins:CoarseGrid", "neither a Planner")])
def test_bad_plugin_names_exit_2_with_one_line(name, text):
    p = cli("sim", "--steps", "2", "--quiet", "--planner", name, env=env_with(PLUGINS))
    assert p.returncode == 2
    assert text in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_swarm_plugins_lists_what_can_be_named_with_what_each_declares():
    import json
    import os
    import subprocess
    from pathlib import Path

    from helpers import SWARM

    here = Path(__file__).resolve().parent / "fault"
    env = {**os.environ, "SWARM_FAULT_KINDS": "toy_kinds",
           "PYTHONPATH": os.pathsep.join([str(here), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.run([*SWARM, "plugins", "--json"], capture_output=True, text=True,
                       timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    c = json.loads(p.stdout)
    est = {e["name"]: e for e in c["estimators"]}
    plan = {e["name"]: e for e in c["planners"]}
    kinds = {k["name"]: k for k in c["fault_kinds"]}
    assert {"grid", "ekf"} <= set(est) and "pt_dbm" in est["grid"]["estimates"]
    assert plan["exhaustive"]["max_uavs"] == 3 and plan["clairvoyant"]["uses_truth"]
    assert {"kill", "delay", "drop", "tag"} <= set(kinds)  # tag: the toy kind, from the env
    assert not kinds["loss"]["reproducible"] and kinds["drop"]["needs"] == "lockstep"
    assert [q["name"] for q in kinds["delay"]["params"]] == ["ms", "jitter_ms"]
    # each plug-in's parameters, with default, range and doc; batching a declared capability
    grid_params = {q["name"]: q for q in est["grid"]["params"]}
    assert grid_params["size"]["default"] == 64 and grid_params["size"]["range"] == "[8, 512]"
    assert grid_params["size"]["doc"] and est["ekf"]["params"] == []
    assert [q["name"] for q in plan["fim"]["params"]] == ["grid_count", "refine",
                                                          "lookahead_steps"]
    assert est["grid"]["batched"] and plan["fim"]["batched"] and not plan["clairvoyant"]["batched"]


def scenario_file(tmp_path, text: str) -> str:
    path = tmp_path / f"s{uuid.uuid4().hex[:6]}.toml"
    path.write_text(text)
    return str(path)


def test_plugin_parameters_from_the_scenario_are_used_and_checked(tmp_path):
    env = env_with(PLUGINS)
    base = ["sim", "--steps", "6", "--trace", "--json", "--quiet"]
    default = json.loads(cli(*base, env=env).stdout)["trace"]
    spelled = scenario_file(tmp_path, "[estimator.params]\nsize = 64\n"
                                      "[planner.params]\nrefine = 3\ngrid_count = 81\n")
    assert json.loads(cli(*base, "--scenario", spelled, env=env).stdout)["trace"] == default
    tuned = scenario_file(tmp_path, "[estimator.params]\nsize = 40\n[planner.params]\nrefine = 1\n")
    p = cli(*base, "--scenario", tuned, env=env)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["trace"] != default  # the parameters reached the plug-ins
    for text, words in (("[planner.params]\nrefine = 99\n", "planner.params.refine"),
                        ("[estimator.params]\nsizes = 4\n", "unknown field `sizes`"),
                        ("[estimator.params]\nsize = \"big\"\n", "estimator.params.size")):
        bad = scenario_file(tmp_path, text)
        cmds = [["sim", "--steps", "2", "--quiet"]]
        if "refine" in text:  # refused by run too, before any process starts
            cmds.append(["run", "--steps", "2", "--quiet", "--out", str(tmp_path)])
        for cmd in cmds:
            p = cli(*cmd, "--scenario", bad, env=env, timeout=120)
            assert p.returncode == 2, (cmd, p.stderr)
            assert words in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_a_plugin_missing_a_method_the_engine_calls_is_refused(tmp_path):
    p = cli("sim", "--steps", "2", "--quiet", "--estimator", "demo_plugins:HalfBuilt",
            env=env_with(PLUGINS))
    assert p.returncode == 2 and "abstract methods covariance, update" in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_batching_is_a_capability_the_plugin_class_declares():
    from swarm.kernel.scenario import from_dict
    from swarm.sim.batch import batch_supported
    import sys

    sys.path.insert(0, str(PLUGINS))
    try:
        sc = from_dict({})
        assert batch_supported(sc, "grid", "fim")
        assert not batch_supported(sc, "demo_plugins:CoarseGrid", "fim")  # inherits, not says
        assert not batch_supported(sc, "grid", "clairvoyant")
        assert not batch_supported(from_dict({"planner": {"params": {"refine": 2}}}),
                                   "grid", "fim")
    finally:
        sys.path.remove(str(PLUGINS))
