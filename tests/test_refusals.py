"""Inputs that used to pass silently or end in a traceback: each is refused with one line
naming the cause, exit 2, before anything runs."""

import subprocess
from pathlib import Path

import pytest

from helpers import SWARM

PLUGINS = Path(__file__).resolve().parent / "plugins"


def cli(*args, cwd=None, env=None, timeout=120):
    return subprocess.run([*SWARM, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=env)


def one_line(p, text: str) -> None:
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and text in lines[0] and "Traceback" not in p.stderr, p.stderr


def test_an_empty_schedule_is_refused(tmp_path):
    f = tmp_path / "empty.toml"
    f.write_text("# nothing yet\n")
    one_line(cli("run", "--steps", "3", "--faults", str(f), "--out", str(tmp_path / "o")),
             "no [[fault]] entry")


def test_a_million_cell_sweep_is_refused_with_its_size(tmp_path):
    f = tmp_path / "huge.toml"
    values = ", ".join(str(1.0 + i / 1000) for i in range(100))
    f.write_text(f"[grid]\nuavs = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n"
                 f"\"channel.sigma_db\" = [{values}]\n\"channel.pl0_db\" = [{values}]\n"
                 f"\"channel.d0_m\" = [{values}]\n")
    one_line(cli("sweep", str(f), "--out", str(tmp_path / "o")), "has 10000000 cells")


def test_a_prior_that_excludes_the_truth_is_refused(tmp_path):
    f = tmp_path / "prior.toml"
    f.write_text('[estimator]\npt = "unknown"\npt_range_dbm = [40.0, 60.0]\n')
    one_line(cli("sim", "--scenario", str(f), "--steps", "3"),
             "estimator.pt_range_dbm [40, 60] dBm excludes the true pt_dbm 30 dBm")


def test_a_plugin_estimator_that_cannot_estimate_the_channel_is_refused(tmp_path):
    f = tmp_path / "unknown.toml"
    f.write_text('[estimator]\npt = "unknown"\n')
    env = {"PYTHONPATH": str(PLUGINS), "PATH": "/usr/bin:/bin"}
    one_line(cli("sim", "--scenario", str(f), "--steps", "3", "--estimator",
                 "demo_plugins:CoarseGrid", env=env), "cannot estimate an unknown pt_dbm")


@pytest.mark.parametrize("args,text", [
    (["--http", "198.51.100.7:8080", "--no-foxglove"], "is not an address of this machine"),
    (["--http", "127.0.0.1:18765", "--foxglove", "127.0.0.1:18765"], "the same port as --http"),
])
def test_viewer_addresses_are_named_for_what_is_wrong(args, text):
    one_line(cli("view", *args), text)


def test_a_nonsense_scheduler_is_bad_input(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[grid]\nuavs = [1, 2]\n[sweep]\nsteps = 3\nruns = 2\n")
    one_line(cli("sweep", str(f), "--scheduler", "nonsense", "--out", str(tmp_path / "o")),
             "--scheduler nonsense: cannot reach it")


def test_export_of_a_foreign_mcap_is_refused(tmp_path):
    from crafted import foreign_mcap

    f = foreign_mcap(tmp_path / "foreign.mcap")
    one_line(cli("export", str(f), "--out", str(tmp_path / "t")), "not a swarm recording")
    assert not (tmp_path / "t").exists() or not list((tmp_path / "t").iterdir())
