"""A checker with teeth: planted bugs it must catch (`swarm mutants`), and failing runs
shrunk to their cause (`swarm shrink`, `swarm chaos --shrink`), with real runs."""

import json
import subprocess
import sys
import uuid
from pathlib import Path

from helpers import SWARM

ROOT = Path(__file__).resolve().parents[2]
BUGGY = [sys.executable, str(ROOT / "tests" / "data" / "stdio_uav.py")]
FOUR = ('[[fault]]\nkind = "duplicate"\ntarget = "uav/1"\nstep = 3\nuntil_step = 5\n\n'
        '[[fault]]\nkind = "pause"\ntarget = "uav/3"\nstep = 4\nuntil_step = 7\n\n'
        '[[fault]]\nkind = "late"\ntarget = "uav/2"\nstep = 6\nuntil_step = 8\n\n'
        '[[fault]]\nkind = "pause"\ntarget = "uav/1"\nstep = 9\nuntil_step = 10\n')


def cli(*args, timeout=900, env=None):
    import os

    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **(env or {})))


def failed_run(tmp_path, faults: str, *opts, steps=12, env=None) -> list[str]:
    run_id = f"t-shr-{uuid.uuid4().hex[:6]}"
    f = tmp_path / f"{run_id}.faults.toml"
    f.write_text(faults)
    p = cli("run", "--run-id", run_id, "--out", str(tmp_path), "--steps", str(steps), "--pace",
            "0.05", "--faults", str(f), "--quiet", "--no-report", "--json", *opts, env=env)
    assert p.returncode == 1, p.stderr[-2000:]
    return json.loads(p.stdout)["pieces"]


def test_every_mutant_is_caught_naming_its_invariant(tmp_path):
    p = cli("mutants", "--json", "--seeds", "2", "--out", str(tmp_path), timeout=1500)
    assert p.returncode == 0, p.stderr[-3000:]
    report = json.loads(p.stdout)
    rows = report["mutants"]
    assert len(rows) >= 10 and report["score"] == 1.0, rows
    assert all(r["caught"] and r["by"] and r["seed"] and r["step"] is not None for r in rows)
    by = {r["name"]: r["by"] for r in rows}
    assert by["biased-sensor"] == "rss_plausible" and by["seq-reuse"] == "fused_once"
    assert by["turn-limit"] == by["speed"] == "commanded_feasible"
    assert by["non-member"] == "members_only" and by["after-end"] == "nothing_after_end"


def test_a_mutants_failing_run_shrinks_to_the_fault_it_needs(tmp_path):
    """hold-last fuses a silent member's last sample again: of four faults, one pause is
    what it needs; the window to one step, the mission cut after it."""
    pieces = failed_run(tmp_path, FOUR, "--mutant", "hold-last")
    out = tmp_path / "min.toml"
    p = cli("shrink", *pieces, "--json", "--out", str(out), "--work", str(tmp_path / "w"))
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads(p.stdout)
    assert r["invariant"] == "fused_once" and len(r["faults"]) == 1, r
    assert r["faults"][0]["kind"] == "pause" and r["runs"] <= 20
    assert r["faults"][0]["until_step"] == r["faults"][0]["step"] + 1
    assert r["steps"] < 12
    assert "[[fault]]" in out.read_text() and "shrink: 4 -> " in p.stderr
    # and the shrunk case fails as the original did
    again = failed_run(tmp_path, out.read_text(), "--mutant", "hold-last", steps=r["steps"])
    assert again


def test_a_bug_that_needs_no_fault_shrinks_to_none_even_in_a_foreign_program(tmp_path):
    pieces = failed_run(tmp_path, FOUR, "--uav-exec", f"2:{' '.join(BUGGY)}",
                        env={"STDIO_UAV_BUG": "bias"})
    p = cli("shrink", *pieces, "--json", "--work", str(tmp_path / "w"),
            env={"STDIO_UAV_BUG": "bias"})
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads(p.stdout)
    assert r["invariant"] == "rss_plausible" and r["faults"] == [] and r["needs_no_fault"]
    assert "the failure needs none" in p.stderr


def test_a_failure_that_does_not_reproduce_is_unknown_never_a_schedule(tmp_path):
    """A recording edited after the run (a sample moved 5 km): its re-runs pass, so shrink
    says it does not reproduce (exit 3) and prints no schedule."""
    from crafted import rewrite
    from logs.reader import read_recording

    run_id = f"t-shr-{uuid.uuid4().hex[:6]}"
    f = tmp_path / "one.toml"
    f.write_text('[[fault]]\nkind = "pause"\ntarget = "uav/2"\nstep = 3\nuntil_step = 4\n')
    p = cli("run", "--run-id", run_id, "--out", str(tmp_path), "--steps", "8", "--faults",
            str(f), "--quiet", "--no-report", "--json")
    assert p.returncode == 0, p.stderr[-2000:]
    rec = read_recording(tmp_path / f"{run_id}.mcap")

    def edit(m):
        if m.topic.endswith("/uav/1/rss") and json.loads(m.data)["step"] == 5:
            d = json.loads(m.data)
            d["position"] = [d["position"][0] + 5000.0, d["position"][1]]
            return json.dumps(d).encode()
        return m.data

    bad = rewrite(rec, tmp_path / "edited.mcap", edit=edit)
    s = cli("shrink", str(bad), "--json", "--work", str(tmp_path / "w"))
    assert s.returncode == 3, s.stderr[-2000:]
    assert s.stdout.strip() == "" and "does not reproduce" in s.stderr.strip().splitlines()[-1]
