"""swarm bench --json runs and prints the contract's shape (quick mode: planner, Monte Carlo)."""

import json
import subprocess
import sys


def test_bench_json_shape(tmp_path):
    p = subprocess.run([sys.executable, "-m", "swarm.cli", "bench", "--quick", "--only",
                        "planner", "--only", "montecarlo", "--json", "--png",
                        str(tmp_path / "bench.png")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    out = json.loads(p.stdout)
    assert set(out) == {"machine", "results"}
    names = {r["name"] for r in out["results"]}
    assert "planner_fim_time_N100" in names and "planner_fim_vs_exhaustive_det_N3" in names
    for r in out["results"]:
        assert {"name", "value", "unit", "baseline", "ratio", "target", "met"} <= set(r)
    det = [r for r in out["results"] if r["name"] == "planner_fim_vs_exhaustive_det_N3"][0]
    assert det["value"] >= 0.999 and det["met"] is True
    mc = [r for r in out["results"] if r["name"] == "montecarlo_speedup_N3"][0]
    # the fast path's statistics equal the plain loop's on the same seeds (speed: the bench's)
    assert mc["same_statistics"] is True and mc["baseline"] > 0 and mc["ratio"] > 0
    assert (tmp_path / "bench.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_target_gives_a_row_its_text_and_its_verdict_from_the_same_numbers():
    from swarm.bench.core import Target, result

    t = Target("<=", 10, " ms (N=100)", on="value")
    assert str(t) == "<= 10 ms (N=100)"
    assert result("a", 9.5, "ms", target=t)["met"] is True
    assert result("a", 26.0, "ms", target=t)["met"] is False  # what the text says is tested
    assert result("b", 1.0, "x", ratio=1.05, target=Target("<=", 1.1, "x one fusion"),
                  also=False)["met"] is False  # e.g. data lost: not met, however fast
    assert result("c", float("nan"), "ms", target=t)["met"] is False  # not measured
    assert result("d", 1.0, "x", target="(a note)")["met"] is None


def test_the_recorder_and_replay_rows_are_ratios_to_bare_zenoh_measured_in_the_run():
    """The recorder against a bare subscriber process fed the same flood, replay against a
    bare publishing loop: both baselines measured for real, nothing lost (the figures are
    the bench's; the test checks they were measured)."""
    p = subprocess.run([sys.executable, "-m", "swarm.cli", "bench", "--quick", "--only",
                        "recorder", "--json", "--png", ""], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    rows = {r["name"]: r for r in json.loads(p.stdout)["results"]}
    rec, replay = rows["recorder_msgs_per_s"], rows["replay_max_msgs_per_s"]
    assert rec["lost"] == 0 and rec["baseline"] > 0 and rec["ratio"] > 0
    assert "bare subscriber" in rec["target"]
    assert replay["baseline"] > 0 and replay["ratio"] > 0 and "bare" in replay["target"]
