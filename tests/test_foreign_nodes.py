"""Other people's UAVs and fusions on the bench: programs of another language behind the stdio
protocol v1 (Node.js examples, standard library only; a Python one with planted bugs), and a
native UAV that joins the bus itself (Python, zenoh + json only). Each flies in real missions,
under a pause and a kill, passes `swarm conform`; a planted bug is refused by the run or
failed by the checker, naming the invariant."""

import json
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from helpers import SWARM, wait_gone

ROOT = Path(__file__).resolve().parents[1]
UAV_JS = ["node", str(ROOT / "examples" / "uav.js")]
FUSION_JS = ["node", str(ROOT / "examples" / "fusion.js")]
NATIVE = [sys.executable, str(ROOT / "examples" / "native_uav.py")]  # its own tick
NATIVE_V1 = [sys.executable, str(ROOT / "examples" / "native_uav_v1.py")]  # the estimate's
BUGGY = [sys.executable, str(ROOT / "tests" / "data" / "stdio_uav.py")]
FAULTS = ('[[fault]]\nkind = "pause"\ntarget = "uav/2"\nstep = 3\nuntil_step = 5\n\n'
          '[[fault]]\nkind = "kill"\ntarget = "uav/3"\nstep = 6\nuntil_step = 8\n')


def cmdline(argv) -> str:
    import shlex

    return shlex.join(argv)


def run(tmp_path, *args, steps=10, env=None, faults=None):
    run_id = f"t-foreign-{uuid.uuid4().hex[:6]}"
    extra = []
    if faults:
        f = tmp_path / f"faults-{run_id}.toml"
        f.write_text(faults)
        extra = ["--faults", str(f), "--pace", "0.05"]
    import os

    p = subprocess.run([*SWARM, "run", "--run-id", run_id, "--out", str(tmp_path), "--steps",
                        str(steps), "--quiet", "--no-report", "--json", *extra, *args],
                       capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, **(env or {})))
    assert wait_gone(run_id) == []  # nothing of it, the programs included, outlives it
    return p, (json.loads(p.stdout) if p.stdout.strip() else None)


def violations(summary) -> set[str]:
    return {v["check"] for v in summary["check"]["violations"]}


def test_node_uavs_and_fusion_fly_a_mission_under_a_pause_and_a_kill(tmp_path):
    assert shutil.which("node"), "node is missing (bash tests/run installs it)"
    p, s = run(tmp_path, "--uav-exec", cmdline(UAV_JS), "--fusion-exec", cmdline(FUSION_JS),
               faults=FAULTS)
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["check"]["status"] == "ok", s["check"]
    assert s["lost"] == 0 and s["complete"] and s["members"] == [1, 2, 3]
    c = subprocess.run([*SWARM, "check", *s["pieces"]], capture_output=True, text=True,
                       timeout=120)
    assert c.returncode == 0, c.stdout[-2000:]
    assert "not applicable: the fusion is a program of another language" in c.stdout


@pytest.mark.parametrize("program", [NATIVE, NATIVE_V1], ids=["own-tick", "v1-estimate"])
def test_a_native_uav_joins_the_bus_itself_under_a_pause_and_a_kill(tmp_path, program):
    p, s = run(tmp_path, "--uav-exec", "native:" + cmdline(program), faults=FAULTS)
    assert p.returncode == 0, p.stderr[-2000:]
    assert s["check"]["status"] == "ok", s["check"]
    assert s["lost"] == 0 and s["members"] == [1, 2, 3]


@pytest.mark.parametrize("bug, caught", [
    ("ignore-waypoints", "flew_waypoint"),
    ("bias", "rss_plausible"),
    ("far", "speed_turn"),
])
def test_a_planted_bug_in_a_program_is_failed_by_the_checker_naming_it(tmp_path, bug, caught):
    p, s = run(tmp_path, "--uav-exec", f"2:{cmdline(BUGGY)}", env={"STDIO_UAV_BUG": bug})
    assert p.returncode == 1, p.stderr[-2000:]
    assert caught in violations(s), s["check"]
    assert p.stderr.strip().splitlines()[-1].startswith(
        "swarm run: error: the checker refutes the run:")


@pytest.mark.parametrize("bug, why", [
    ("twice", "a line nobody asked for"),
    ("hello", "not one JSON object"),
])
def test_a_program_that_breaks_the_protocol_stops_the_run_naming_it(tmp_path, bug, why):
    p, _ = run(tmp_path, "--uav-exec", f"2:{cmdline(BUGGY)}", env={"STDIO_UAV_BUG": bug})
    assert p.returncode != 0
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("swarm run: error: uav-2: protocol violation: uav 2 program at "
                           "step"), last
    assert why in last, last


def test_conform_passes_the_example_uav_and_fusion_and_fails_a_biased_one(tmp_path):
    for role, program in (("uav", UAV_JS), ("fusion", FUSION_JS)):
        out = tmp_path / role
        p = subprocess.run([*SWARM, "conform", role, "--out", str(out), "--json", "--",
                            *program], capture_output=True, text=True, timeout=900)
        assert p.returncode == 0, p.stderr[-3000:]
        report = json.loads(p.stdout)
        assert report["ok"] and report["must_failed"] == 0, report
        assert {r["case"] for r in report["rows"]} >= {"clean", "pause", "kill-restart",
                                                       "silent-partition", "forged-input"}
        page = (out / "conform.html").read_text()
        assert "conforms" in page and "does not conform" not in page
    out = tmp_path / "biased"
    import os

    p = subprocess.run([*SWARM, "conform", "uav", "--cases", "clean", "--out", str(out),
                        "--json", "--", *BUGGY], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, STDIO_UAV_BUG="bias"))
    assert p.returncode == 1, p.stderr[-2000:]
    rows = {r["requirement"]: r for r in json.loads(p.stdout)["rows"]}
    assert rows["measures"]["status"] == "fail" and "biased sensor" in rows["measures"][
        "evidence"]
    assert rows["runs"]["status"] == "pass"  # it ran; what it measured is the finding
